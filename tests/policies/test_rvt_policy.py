"""The RVT policy room (mvpdata.policies.rvt), exactly RVT: its heatmap targets and losses, its
checkpoints both ways (RVT's mvt1.* names), and model files that cannot run code."""

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from mvpdata import contract
from mvpdata.cli import main
from mvpdata.configs.models import arch_config
from mvpdata.core.checkpoint import read_model_file
from mvpdata.models.rvt import RVTMVT, RVTEncoder, split_feat
from mvpdata.ops import actions
from mvpdata.policies.rvt.heads import policy_loss, targets
from mvpdata.policies.rvt.rvt_io import infer_config, read_rvt_checkpoint
from mvpdata.stages.export_rvt import export_rvt

SMALL = arch_config("small", img_size=44)


def test_targets_are_rvts_gaussians_at_rvts_image_location():
    s = 44
    pos = contract.cube_to_world(np.array([[0.1, -0.3, 0.5]]))
    pix = actions.heatmap_pixels(pos, image_size=s)[0]
    assert np.allclose(pix, actions.project(pos, image_size=s)[0] + 0.5 - 1 / s)
    hm = actions.gaussian_heatmaps(torch.tensor(pix[None], dtype=torch.float32), s)[0]
    assert torch.allclose(hm.sum((-2, -1)), torch.full((5,), 1.0), atol=1e-5)
    assert (hm > 0).sum((-2, -1)).max() <= 69  # cut at 3 sigma: a disc of radius 4.5 px (pi 4.5^2 = 64)
    r, c = np.unravel_index(hm[0].argmax().item(), (s, s))
    assert abs(c - pix[0, 0]) <= 0.5 and abs(r - pix[0, 1]) <= 0.5


def test_the_loss_is_rvts_sum_with_every_rotation_axis_at_full_weight():
    torch.manual_seed(1)
    b, s = 3, 44
    out = {"trans": torch.randn(b, 5, s, s), "feat": torch.randn(b, 220)}
    act = torch.tensor(np.array([np.r_[contract.cube_to_world(np.random.default_rng(i).uniform(-0.5, 0.5, (1, 3)))[0],
                                       Rotation.random(random_state=i).as_quat(), i % 2, 0] for i in range(b)]),
                       dtype=torch.float32)
    tgt = targets(act, s)
    total, terms = policy_loss(out, tgt)
    f = split_feat(out["feat"])
    ce = torch.nn.functional.cross_entropy
    rot = sum(ce(f["rot"][:, i], tgt["rot"][:, i]) for i in range(3))
    trans = torch.stack([torch.stack([-(tgt["trans"][i, v] * torch.log_softmax(out["trans"][i, v].flatten(), 0)
                                       .view(s, s)).sum() for v in range(5)]).mean() for i in range(b)]).mean()
    expect = trans + rot + ce(f["grip"], tgt["grip"]) + ce(f["collide"], tgt["collide"])
    assert torch.allclose(total, expect, atol=1e-4)
    assert set(terms) == {"trans", "rot_x", "rot_y", "rot_z", "grip", "collide"}
    assert np.isclose(sum(terms.values()), total.item(), atol=1e-4)


def test_rvt_checkpoints_round_trip_and_an_encoder_exports_with_its_missing_keys(tmp_path):
    from mvpdata.policies.rvt.files import load_policy, save_encoder, save_policy

    torch.manual_seed(3)
    model = RVTMVT(SMALL).eval()
    save_policy(tmp_path / "policy.pt", model, {"image_size": 44})
    path, missing = export_rvt(tmp_path / "policy.pt", tmp_path / "rvt.pth")
    assert missing == []
    raw = torch.load(path, weights_only=True)
    assert set(raw) == {"epoch", "model_state", "mvpdata_config"} and all(k.startswith("mvt1.") for k in raw["model_state"])
    state, cfg = read_rvt_checkpoint(path)
    assert infer_config(state).attn_heads == 2  # without the file's config: RVT's 64 per head assumed
    assert (cfg.img_size, cfg.img_patch_size, cfg.depth, cfg.attn_dim, cfg.im_channels) == (44, 11, 4, 128, 32)
    back = RVTMVT(cfg).eval()
    back.load_state_dict(state, strict=True)
    img, prop, lang = torch.rand(1, 5, 10, 44, 44), torch.rand(1, 4), torch.randn(1, 77, 512)
    a, b = model(img, prop, lang), back(img, prop, lang)
    assert torch.equal(a["trans"], b["trans"]) and torch.equal(a["feat"], b["feat"])
    loaded, _ = load_policy(tmp_path / "policy.pt")
    assert torch.equal(loaded(img, prop, lang)["trans"], a["trans"])

    enc = RVTEncoder(SMALL)
    save_encoder(tmp_path / "encoder.pt", enc, {})
    _, missing = export_rvt(tmp_path / "encoder.pt", tmp_path / "enc.pth")
    assert set(missing) == {"mvt1." + k for k in model.state_dict() if k not in enc.state_dict()}
    r = CliRunner().invoke(main, ["export", "rvt", str(tmp_path / "encoder.pt"), "--out", str(tmp_path / "e2.pth")])
    assert r.exit_code == 0 and "strict=False" in r.output and "mvt1.feat_fc.0.weight" in r.output


def test_an_exported_encoder_starts_rvt_where_train_policy_starts_with_fresh_proprio_columns(tmp_path):
    from mvpdata.policies.rvt.files import build_policy, save_encoder

    torch.manual_seed(5)
    enc = RVTEncoder(SMALL)
    with torch.no_grad():  # "pretrained": every weight moved off its fresh draw
        for p in enc.parameters():
            p.add_(torch.randn_like(p))
    save_encoder(tmp_path / "encoder.pt", enc, {})
    pre = enc.state_dict()
    im = SMALL.im_channels
    for seed in (0, 2):
        r = CliRunner().invoke(main, ["export", "rvt", str(tmp_path / "encoder.pt"), "--out", str(tmp_path / f"e{seed}.pth"),
                                      "--seed", str(seed)])
        assert r.exit_code == 0, r.output
        state, _ = read_rvt_checkpoint(tmp_path / f"e{seed}.pth")
        assert set(state) == set(pre)
        start = build_policy(SMALL, pre, seed=seed).state_dict()  # what train policy --encoder --seed starts from
        assert all(torch.equal(state[k], start[k]) for k in state)
        w, w_pre = state["fc_bef_attn.linear.weight"], pre["fc_bef_attn.linear.weight"]
        assert torch.equal(w[:, :im], w_pre[:, :im]) and not torch.equal(w[:, im:], w_pre[:, im:])
        assert all(torch.equal(state[k], pre[k]) for k in state if k != "fc_bef_attn.linear.weight")
    a, _ = read_rvt_checkpoint(tmp_path / "e0.pth")
    b, _ = read_rvt_checkpoint(tmp_path / "e2.pth")
    assert not torch.equal(a["fc_bef_attn.linear.weight"], b["fc_bef_attn.linear.weight"])

    r = CliRunner().invoke(main, ["export", "rvt", str(tmp_path / "encoder.pt"), "--out", str(tmp_path / "p.pth"),
                                  "--pretrained-proprio"])
    assert r.exit_code == 0, r.output
    state, _ = read_rvt_checkpoint(tmp_path / "p.pth")
    assert all(torch.equal(state[k], pre[k]) for k in pre)

    from mvpdata.policies.rvt.files import save_policy
    save_policy(tmp_path / "policy.pt", RVTMVT(SMALL), {"image_size": 44})
    r = CliRunner().invoke(main, ["export", "rvt", str(tmp_path / "policy.pt"), "--out", str(tmp_path / "q.pth"),
                                  "--pretrained-proprio"])
    assert r.exit_code != 0 and "policy.pt" in r.output and "encoder" in r.output


class _Payload:
    def __reduce__(self):
        return (Path.touch, (Path(_Payload.marker),))


def test_a_crafted_model_file_runs_nothing_and_the_error_names_it(tmp_path):
    from mvpdata import contract as c
    from mvpdata.policies.rvt.files import ENCODER_NAME, load_encoder, load_policy

    _Payload.marker = str(tmp_path / "pwned")
    bad = tmp_path / "bad"
    bad.mkdir()
    for name in ("policy.pt", ENCODER_NAME, "rvt.pth", "ckpt.pt"):
        torch.save({"format": c.POLICY_FORMAT, "version": 2, "state_dict": _Payload(), "model_state": _Payload()},
                   bad / name, pickle_protocol=2)
    for load in (lambda: load_policy(bad / "policy.pt"), lambda: load_encoder(bad / ENCODER_NAME),
                 lambda: read_rvt_checkpoint(bad / "rvt.pth"),
                 lambda: read_model_file(bad / "ckpt.pt", "ckpt.pt", "x", 1, "train")):
        with pytest.raises(ValueError, match=str(bad)):
            load()
    assert not (tmp_path / "pwned").exists()
    pickle.dumps(_Payload())  # the payload itself is a valid pickle: the loaders refused it
