"""RVT, exactly: the network's parameter table, the encoder split, RVT's action rules (rotation
bins with rounding and gimbal fix, the grid decoder, SE(3) augmentation, image noise), LAMB and
its schedule (the policy room's targets, losses and files: tests/policies/)."""

from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from mvpdata import contract
from mvpdata.configs.models import ARCHS, arch_config
from mvpdata.configs.train import TrainConfig
from mvpdata.models.rvt import RVTMVT, RVTEncoder, count_parameters, model_flops, upsample_conv
from mvpdata.ops import actions
from mvpdata.policies.rvt.heads import targets
from mvpdata.policies.rvt.inputs import augment_views
from mvpdata.train.optim import Lamb, lr_at

TABLE = Path(__file__).parents[1] / "data" / "rvt1_state_dict.txt"
SMALL = arch_config("small", img_size=44)


def rvt_table() -> dict:
    rows = [line.split() for line in TABLE.read_text().splitlines() if line and not line.startswith("#")]
    return {k: tuple(int(x) for x in shape.split("x")) for k, shape in rows}


def test_rvt1_has_every_name_and_shape_of_rvts_own_network():
    model = RVTMVT(ARCHS["rvt"])
    ours = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    table = rvt_table()
    assert list(ours) == list(table)  # same keys, registered in the same order
    assert ours == table
    assert len(ours) == 129 and count_parameters(model) == 36_348_093


@pytest.mark.parametrize("size_in, size_out, kernel", [(4, 44, 11), (6, 66, 11), (3, 30, 11), (5, 20, 5)])
def test_the_fused_upsampling_convolution_is_rvts_two_steps(size_in, size_out, kernel):
    # RVT's up0: bilinear upsampling (align_corners=False), then a conv with replicate padding;
    # the fused path must give its outputs and gradients, borders included
    g = torch.Generator().manual_seed(size_in)
    x = torch.randn(3, 4, size_in, size_in, generator=g, dtype=torch.float64, requires_grad=True)
    w = torch.randn(5, 4, kernel, kernel, generator=g, dtype=torch.float64, requires_grad=True)
    b = torch.randn(5, generator=g, dtype=torch.float64, requires_grad=True)
    up = torch.nn.functional.interpolate(x, size=size_out, mode="bilinear", align_corners=False)
    ref = torch.nn.functional.conv2d(torch.nn.functional.pad(up, (kernel // 2,) * 4, mode="replicate"), w, b)
    out = upsample_conv(x, w, b, size_out)
    assert out.shape == ref.shape == (3, 5, size_out, size_out)
    assert torch.allclose(out, ref, rtol=1e-10, atol=1e-10)
    gy = torch.randn(ref.shape, generator=g, dtype=torch.float64)
    for a, c in zip(torch.autograd.grad(ref, (x, w, b), gy), torch.autograd.grad(out, (x, w, b), gy)):
        assert torch.allclose(a, c, rtol=1e-9, atol=1e-9)


def test_the_network_runs_up0_fused_with_rvts_weights_and_outputs():
    model = RVTMVT(SMALL).eval()
    assert [k for k in model.state_dict() if k.startswith("up0.")] == [
        "up0.conv_up.0.conv2d.weight", "up0.conv_up.0.conv2d.bias", "up0.conv_up.2.conv2d.weight",
        "up0.conv_up.2.conv2d.bias"]
    img, prop, lang = torch.rand(2, 5, 10, 44, 44) * 2 - 1, torch.rand(2, 4), torch.randn(2, 77, 512)
    with torch.no_grad():
        fused = model(img, prop, lang)
        model.up0.fused = False
        plain = model(img, prop, lang)
    assert torch.allclose(fused["trans"], plain["trans"], atol=1e-4)
    assert torch.allclose(fused["feat"], plain["feat"], atol=1e-5)
    # the FLOPs a run reports are the ones it does: far fewer than up0 as written
    assert model_flops(SMALL) < 0.5 * model_flops(SMALL, fused=False)


def test_up0_keeps_its_weights_fold_in_eval_only_while_the_weights_stay():
    """In eval mode without a gradient up0 keeps the weight's fold between forwards: the same bits
    as folding anew; a changed weight (an optimiser's step, a loaded state) is folded again, and
    training folds inside the graph, so the weight still gets its gradient."""
    torch.manual_seed(0)
    model = RVTMVT(SMALL).eval()
    img, prop, lang = torch.rand(2, 5, 10, 44, 44) * 2 - 1, torch.rand(2, 4), torch.randn(2, 77, 512)
    with torch.no_grad():
        first = model(img, prop, lang)["trans"]
        assert model.up0._fold is not None
        again = model(img, prop, lang)["trans"]
        w = model.up0.conv_up[2].conv2d.weight
        w.mul_(0.5)  # in place: the version counter moves
        halved = model(img, prop, lang)["trans"]
        model.up0._fold = None
        fresh = model(img, prop, lang)["trans"]
    assert torch.equal(first, again) and torch.equal(halved, fresh) and not torch.equal(first, halved)
    model.train()
    model(img, prop, lang)["trans"].sum().backward()
    assert model.up0._fold is None and w.grad is not None and w.grad.abs().sum() > 0


def test_the_encoder_is_the_network_before_language_and_loads_into_it():
    model = RVTMVT(SMALL)
    enc = RVTEncoder(SMALL)
    assert sorted(enc.state_dict()) == sorted(model.encoder_keys())
    assert not any(k.startswith(("lang_", "proprio_", "layers.2.", "up0", "feat_fc")) for k in enc.state_dict())
    model.load_encoder(enc.state_dict())
    assert all(torch.equal(model.state_dict()[k], v) for k, v in enc.state_dict().items())
    # the network's image tokens after its encoder layers are the encoder's output when the
    # proprio half is zero, which it is in pretraining
    img = torch.rand(2, 5, 10, 44, 44) * 2 - 1
    model.eval(), enc.eval()
    _, patches = model.stem(img)
    x = model.run_layers(model.fc_bef_attn(model.tokens(patches, None)), 0, SMALL.lang_at, 0)
    assert torch.allclose(x, enc.encode(img), atol=1e-6)
    with pytest.raises(ValueError, match="lack"):
        model.load_encoder({k: v for k, v in enc.state_dict().items() if k != "pos_encoding"})


def test_within_view_layers_keep_views_apart_and_language_reaches_every_view():
    model = RVTMVT(SMALL).eval()
    img = torch.rand(1, 5, 10, 44, 44)
    enc = model.encode(img).view(1, 5, -1, SMALL.attn_dim)
    img2 = img.clone()
    img2[:, 1] = torch.rand(1, 10, 44, 44)
    enc2 = model.encode(img2).view(1, 5, -1, SMALL.attn_dim)
    assert torch.equal(enc[:, 0], enc2[:, 0]) and not torch.allclose(enc[:, 1], enc2[:, 1])
    prop, lang = torch.rand(1, 4), torch.randn(1, 77, 512)
    a = model(img, prop, lang)["trans"]
    b = model(img, prop, lang + torch.randn_like(lang))["trans"]
    assert all(not torch.allclose(a[:, v], b[:, v]) for v in range(5))


@pytest.mark.parametrize("deg", [-180.0, -90.0, -45.0, 0.0, 45.0, 90.0, 135.0, 180.0])
def test_axis_aligned_angles_sit_in_the_middle_of_their_bin(deg):
    for axis in (0, 2):  # x and z; y = +-90 is the gimbal case below
        eul = np.zeros(3)
        eul[axis] = deg
        for eps in (-1e-3, 0.0, 1e-3):
            e = eul.copy()
            e[axis] += eps
            b = actions.quat_to_bins(Rotation.from_euler("xyz", e, degrees=True).as_quat())
            expect = int(round((deg + 180) / 5)) % 72
            assert b[axis] == expect
        back = actions.bins_to_quat(actions.quat_to_bins(Rotation.from_euler("xyz", eul, degrees=True).as_quat()))
        angle = (Rotation.from_quat(back) * Rotation.from_euler("xyz", eul, degrees=True).inv()).magnitude()
        assert np.degrees(angle) < 1e-4  # decoded exactly: no half-bin offset


def test_rotation_bins_round_and_fold_and_apply_the_gimbal_fix():
    q = Rotation.from_euler("xyz", [0, 0, 2.4], degrees=True).as_quat()
    assert actions.quat_to_bins(q)[2] == 36  # rounds to 0 degrees, where flooring gave 36 too
    q = Rotation.from_euler("xyz", [0, 0, 2.6], degrees=True).as_quat()
    assert actions.quat_to_bins(q)[2] == 37
    q = Rotation.from_euler("xyz", [0, 0, 178.0], degrees=True).as_quat()
    assert actions.quat_to_bins(q)[2] == 0  # bin 72 (180 degrees) folds onto bin 0 (-180)
    # near y = 90 the x/z split is ambiguous; RVT moves the whole turn into x, z = 0
    q = Rotation.from_euler("xyz", [30, 89.5, 20], degrees=True).as_quat()
    b = actions.quat_to_bins(q)
    assert b[1] == 54 and b[2] == 36
    rand = Rotation.random(200, random_state=2).as_quat()
    err = (Rotation.from_quat(actions.bins_to_quat(actions.quat_to_bins(rand))) * Rotation.from_quat(rand).inv()).magnitude()
    # each Euler angle within half a bin; composed, the rotation within a few degrees
    assert np.degrees(err).max() < 5.0 and np.degrees(err).mean() < 2.5


def _brute_force_decode(logits: torch.Tensor) -> np.ndarray:
    """RVT's get_max_3d_frm_hm_cube written out point by point (small S only)."""
    v, s = logits.shape[0], logits.shape[-1]
    prob = torch.softmax(logits.reshape(v, -1).double(), -1).view(v, s, s).numpy()
    lin = np.linspace(-1 + 1 / s, 1 - 1 / s, s)
    pts = np.stack(np.meshgrid(lin, lin, lin, indexing="ij"), -1).reshape(-1, 3)
    score = np.zeros(len(pts))
    for vi, name in enumerate(contract.VIEWS):
        col, row, _ = contract.cube_to_pixel(pts, name, s)
        x, y = col + 0.5 - 1 / s, row + 0.5 - 1 / s
        val = np.zeros(len(pts))
        for fx, fy in ((np.floor, np.floor), (np.floor, np.ceil), (np.ceil, np.floor), (np.ceil, np.ceil)):
            cx, cy = fx(x), fy(y)
            w = 1 / (np.hypot(x - cx, y - cy) + 1e-10)
            ok = (x >= 0) & (y >= 0) & (x <= s - 1) & (y <= s - 1)
            val += np.where(ok, w * prob[vi, np.clip(cy, 0, s - 1).astype(int), np.clip(cx, 0, s - 1).astype(int)], 0)
        wsum = sum(1 / (np.hypot(x - fx(x), y - fy(y)) + 1e-10)
                   for fx, fy in ((np.floor, np.floor), (np.floor, np.ceil), (np.ceil, np.floor), (np.ceil, np.ceil)))
        score += val / wsum
    return contract.cube_to_world(pts[np.argmax(score / v)])


def test_the_grid_decoder_is_rvts_and_finds_the_centre_of_gaussians():
    torch.manual_seed(0)
    s = 12
    for _ in range(5):
        logits = torch.randn(5, s, s) * 3
        assert np.allclose(actions.heatmaps_to_point(logits).numpy(), _brute_force_decode(logits), atol=1e-6)
    s = 44
    rng = np.random.default_rng(1)
    lin = np.linspace(-1 + 1 / s, 1 - 1 / s, s)
    for _ in range(5):
        cube = lin[rng.integers(2, s - 2, size=3)]  # a lattice point: decoded exactly
        pos = contract.cube_to_world(cube[None])
        hm = targets(torch.tensor(np.r_[pos[0], 0, 0, 0, 1, 1, 0][None], dtype=torch.float32), s)["trans"]
        back = actions.heatmaps_to_point(torch.log(hm[0] + 1e-12)).numpy()
        assert np.allclose(back, pos[0], atol=1e-5)


def test_se3_augmentation_keeps_cloud_and_action_consistent_and_in_bounds():
    rng = np.random.default_rng(3)
    xyz = contract.cube_to_world(rng.uniform(-0.9, 0.9, size=(200, 3))).astype(np.float32)
    quat = Rotation.from_euler("xyz", [180, 0, 30], degrees=True).as_quat()
    for k in range(20):
        a = np.r_[xyz[k], quat, 1, 0].astype(np.float32)
        moved, b, draw = actions.augment_se3(xyz, a, np.random.default_rng(k))
        # the cloud seen from the gripper is unchanged: R_b^T (p' - b) == R_a^T (p - a)
        ra, rb = Rotation.from_quat(a[3:7]).as_matrix(), Rotation.from_quat(b[3:7]).as_matrix()
        assert np.allclose((moved - b[:3]) @ rb, (xyz - a[:3]) @ ra, atol=1e-4)
        assert contract.in_bounds(b[None, :3])[0] and abs(draw["yaw"]) <= 45 and b[6] >= 0
        assert np.all(np.abs(draw["translation"]) <= 0.125 + 1e-9)
        assert b[7] == 1 and b[8] == 0
    # a gripper at the bounds' corner: the translation is clamped, never redrawn
    a = np.r_[contract.BOUNDS_MAX - 1e-3, quat, 0, 0].astype(np.float32)
    _, b, _ = actions.augment_se3(xyz, a, np.random.default_rng(0))
    assert contract.in_bounds(b[None, :3])[0]


def test_se3_augmentation_takes_a_shift_per_axis():
    rng = np.random.default_rng(4)
    xyz = contract.cube_to_world(rng.uniform(-0.9, 0.9, size=(50, 3))).astype(np.float32)
    a = np.r_[xyz[0], Rotation.from_euler("xyz", [180, 0, 30], degrees=True).as_quat(), 1, 0].astype(np.float32)
    shifts = []
    for k in range(20):  # x and y move by up to 0.125 of the extent, z not at all (RVT's [0.125, 0.125, 0])
        moved, b, draw = actions.augment_se3(xyz, a, np.random.default_rng(k), translation=np.array([0.125, 0.125, 0.0]),
                                             yaw_deg=0.0)
        assert draw["translation"][2] == 0.0 and b[2] == a[2] and np.array_equal(moved[:, 2], xyz[:, 2])
        shifts.append(draw["translation"][:2])
    assert 0.05 < np.abs(shifts).max() <= 0.125
    # one share for every axis gives the same bytes as a float or as a 0-d array
    one = actions.augment_se3(xyz, a, np.random.default_rng(7), translation=0.125)
    arr = actions.augment_se3(xyz, a, np.random.default_rng(7), translation=np.asarray(0.125))
    assert np.array_equal(one[0], arr[0]) and np.array_equal(one[1], arr[1])


def test_image_noise_touches_channels_0_to_6_only_and_is_bounded():
    img = torch.rand(2, 5, 10, 8, 8) * 2 - 1
    noisy = augment_views(img, 0.1, generator=torch.Generator().manual_seed(0))
    assert torch.equal(noisy[:, :, 7:], img[:, :, 7:])
    assert (noisy[:, :, :7] - img[:, :, :7]).abs().max() <= 0.1 + 1e-6 and noisy.abs().max() <= 1
    assert not torch.equal(noisy, img) and torch.equal(augment_views(img, 0.0), img)


def test_lamb_takes_rvts_step():
    torch.manual_seed(0)
    w = torch.nn.Parameter(torch.randn(4, 3))
    g = torch.randn(4, 3)
    w0 = w.detach().clone()
    opt = Lamb([w], lr=0.01, betas=(0.9, 0.999), weight_decay=0.1)
    w.grad = g.clone()
    opt.step()
    m, v = 0.1 * g, 0.001 * g * g  # no bias correction
    upd = m / (v.sqrt() + 1e-6) + 0.1 * w0
    trust = w0.norm().clamp(0, 10) / upd.norm()
    assert torch.allclose(w.detach(), w0 - 0.01 * trust * upd, atol=1e-6)


def test_schedule_is_rvts_per_sample_warm_up_then_a_cosine_over_every_step():
    cfg = TrainConfig(steps=100, batch_size=3, lr=1e-4, min_lr=1e-6, warmup=10, lr_scale="per_sample",
                      cosine_span="total")
    base = 3e-4
    assert np.isclose(lr_at(0, cfg), base / 10) and np.isclose(lr_at(9, cfg), base)
    assert np.isclose(lr_at(10, cfg), base)
    k = 50 - 10
    assert np.isclose(lr_at(50, cfg), 3e-6 + 0.5 * (base - 3e-6) * (1 + np.cos(np.pi * k / 100)))
    assert lr_at(99, cfg) > 3e-6 * 1.5  # RVT's T_max is every step: the last step is short of eta_min
