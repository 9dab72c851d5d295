"""train mae: the masked autoencoder's masking, the encoder's attention structure, and the training
run (loss falls, resume gives the uninterrupted run's weights, workers change nothing)."""

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from mvpdata.cli import main
from mvpdata.configs.models import arch_config
from mvpdata.configs.stages import PointParams, ViewParams
from mvpdata.configs.train import MaeConfig, MaeParams, TrainConfig
from mvpdata.core.errors import StageError
from mvpdata.core.manifest import read_manifest
from mvpdata.core.outputs import CLOCK_FILE
from mvpdata.core.verify import verify
from mvpdata.models.mae import MVTMAE, patchify, random_masking, unpatchify
from mvpdata.models.rvt import RVTEncoder
from mvpdata.policies.rvt.files import load_encoder
from mvpdata.stages.build_points import build_points
from mvpdata.stages.render_views import render_views_stage
from mvpdata.train.loop import StepBatches
from mvpdata.train.mae import split_by_uid, train_mae
from mvpdata.train.optim import lr_at

S = 44  # views at 44 px: a 4 x 4 grid of 11 px patches per view (RVT's patch)
NARROW = dict(attn_dim=64, attn_heads=4, attn_dim_head=16, im_channels=16, final_dim=16)
TINY = arch_config("small", img_size=S, **NARROW)
DEC = dict(decoder_dim=64, decoder_heads=4, decoder_depth=1)


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    pts = tmp_path_factory.mktemp("p") / "points.zarr"
    build_points("builtin:pybullet", pts, params=PointParams(points=3000, objects_per_shard=4),
                 uids=["duck", "mug", "lego", "teddy", "random_urdfs/001", "random_urdfs/002"], progress=False)
    out = tmp_path_factory.mktemp("v") / "views.zarr"
    render_views_stage(pts, out, params=ViewParams(image_size=S, renders=2, samples_per_shard=4), progress=False)
    return out


def _views(b=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, 5, 10, S, S, generator=g) * 2 - 1


def test_patchify_orders_patches_as_the_encoder_orders_its_tokens():
    x = _views()
    assert torch.equal(unpatchify(patchify(x, 11), 11, 10), x)
    # token t of a view is the patch at grid row t // 4, column t % 4 (row-major, as RVT's tokens)
    p = patchify(x, 11)
    assert torch.equal(p[1, 3, 6].view(11, 11, 10).permute(2, 0, 1), x[1, 3, :, 11:22, 22:33])


def test_masking_keeps_the_same_share_of_every_view():
    keep, mask = random_masking(3, 5, 16, 0.75, generator=torch.Generator().manual_seed(0))
    assert keep.shape == (3, 5, 4)
    assert (mask.sum(-1) == 12).all()
    assert (~mask).gather(-1, keep).all()
    k2, m2 = random_masking(3, 5, 16, 0.75, generator=torch.Generator().manual_seed(0))
    assert torch.equal(m2, mask) and not torch.equal(random_masking(3, 5, 16, 0.75, generator=torch.Generator().manual_seed(1))[1], mask)


def _perturb_masked(x, mask, channels):
    """x with the given channels of every masked patch replaced by other values."""
    hidden = mask.view(*mask.shape[:2], 1, 4, 1, 4, 1).expand(-1, -1, len(channels), -1, 11, -1, 11).reshape(*mask.shape[:2], len(channels), S, S)
    y = x.clone()
    y[:, :, channels] = torch.where(hidden, -x[:, :, channels] + 0.3, x[:, :, channels])
    return y


@pytest.mark.parametrize("masking", ["rgb", "all"])
def test_the_prediction_never_sees_what_is_masked(masking):
    torch.manual_seed(0)
    net = MVTMAE(TINY, MaeConfig(masking=masking, **DEC)).eval()
    x = _views()
    out = net(x, generator=torch.Generator().manual_seed(5))
    hidden_channels = [3, 4, 5] if masking == "rgb" else list(range(10))
    y = _perturb_masked(x, out["mask"], hidden_channels)
    out2 = net(y, generator=torch.Generator().manual_seed(5))
    assert torch.allclose(out2["pred"], out["pred"], atol=1e-5)
    assert not torch.allclose(out2["target"], out["target"])  # the targets did change
    if masking == "rgb":  # depth of masked patches stays visible, and is used
        z = _perturb_masked(x, out["mask"], [6])
        assert not torch.allclose(net(z, generator=torch.Generator().manual_seed(5))["pred"], out["pred"], atol=1e-4)
    # the loss is the squared error over the masked patches of the reconstructed channels
    err = ((out["pred"] - out["target"]) ** 2).mean(-1)
    assert out["loss"].item() == pytest.approx(err[out["mask"]].mean().item(), rel=1e-5)
    assert out["pred"].shape[-1] == 121 * (3 if masking == "rgb" else 7)


def test_within_view_layers_keep_views_apart_and_later_layers_join_them():
    torch.manual_seed(0)
    x = _views(1)
    y = x.clone()
    y[:, 1] = torch.rand_like(y[:, 1])
    # RVT's split: the encoder is its within-view layers; the paper's sizes (3dmvp) add cross-view
    # layers before language enters
    apart = RVTEncoder(arch_config("small", img_size=S, depth=4, **NARROW)).eval()
    joined = RVTEncoder(arch_config("small", img_size=S, depth=4, within_layers=1, lang_layer=2, **NARROW)).eval()
    a, b = apart(x).view(1, 5, 16, -1), apart(y).view(1, 5, 16, -1)
    assert torch.allclose(a[:, 0], b[:, 0], atol=1e-6) and not torch.allclose(a[:, 1], b[:, 1])
    assert not torch.allclose(joined(x).view(1, 5, 16, -1)[:, 0], joined(y).view(1, 5, 16, -1)[:, 0])
    assert a.shape == (1, 5, 16, 64)


def test_split_holds_out_whole_objects_whatever_the_order():
    uids = [f"obj{i // 3}" for i in range(60)]  # 20 objects, 3 renders each
    tr, va = split_by_uid(uids, 0.1)
    held = {uids[i] for i in va}
    assert len(held) == 2 and len(va) == 6 and not held & {uids[i] for i in tr}
    rev = uids[::-1]
    assert {rev[i] for i in split_by_uid(rev, 0.1)[1]} == held
    assert len(split_by_uid(["a", "a"], 0.5)[1]) == 0  # one object: nothing to hold out


def test_step_batches_resume_where_they_stopped():
    idx = np.arange(10, 17)
    full = list(StepBatches(idx, 3, seed=4, start=0, stop=9))
    assert list(StepBatches(idx, 3, seed=4, start=5, stop=9)) == full[5:]
    flat = [i for b in full for i in b]
    assert sorted(flat[:7]) == list(idx) and sorted(flat[7:14]) == list(idx)  # each epoch visits each once
    assert flat[:7] != flat[7:14]


def test_schedule_warms_up_then_decays_to_min_lr():
    cfg = TrainConfig(steps=100, warmup=10, lr=1e-3, min_lr=1e-5)
    lrs = [lr_at(s, cfg) for s in range(100)]
    assert lrs[0] == pytest.approx(1e-4) and lrs[9] == pytest.approx(1e-3)
    assert all(a >= b for a, b in zip(lrs[9:], lrs[10:])) and lrs[-1] == pytest.approx(1e-5, rel=0.05)


@pytest.mark.parametrize("optimizer", ["adamw", "lamb"])
def test_pretrained_parameters_get_their_own_rate(optimizer):
    from mvpdata.train.optim import make_optimizer

    model = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Linear(4, 2))
    cfg = TrainConfig(optimizer=optimizer, lr=1e-3, pretrained_lr_scale=0.25)
    opt = make_optimizer(model, cfg, pretrained=["0.weight", "0.bias"])
    scales = {id(p): g.get("lr_scale", 1.0) for g in opt.param_groups for p in g["params"]}
    assert scales == {id(model[0].weight): 0.25, id(model[0].bias): 0.25,
                      id(model[1].weight): 1.0, id(model[1].bias): 1.0}
    # the default: one rate for all, and the groups as before the setting existed
    assert len(make_optimizer(model, TrainConfig(optimizer=optimizer), pretrained=["0.weight"]).param_groups) == \
        len(make_optimizer(model, TrainConfig(optimizer=optimizer)).param_groups)
    assert "pretrained_lr_scale" not in TrainConfig().to_dict()
    with pytest.raises(ValueError, match="lacks"):
        make_optimizer(model, cfg, pretrained=["2.weight"])
    with pytest.raises(ValueError, match="--encoder-lr-scale must be above 0"):
        TrainConfig(pretrained_lr_scale=0)


def _params(masking="rgb"):
    return MaeParams(arch="small", mae=MaeConfig(masking=masking, **DEC), val_fraction=0.2)


def _cfg(**kw):
    base = dict(steps=8, batch_size=2, lr=1e-3, warmup=2, eval_every=4, ckpt_every=2, log_every=2, seed=3)
    return TrainConfig(**{**base, **kw})


def _small_model(monkeypatch):
    # the run's encoder: the "small" size narrowed further, so that the tests take seconds
    import mvpdata.configs.models as rvt
    monkeypatch.setitem(rvt.ARCHS, "small", arch_config("small", **NARROW))


def test_training_lowers_the_loss_and_writes_a_run(views, tmp_path, monkeypatch):
    _small_model(monkeypatch)
    out = tmp_path / "run"
    man = train_mae(views, out, params=_params(), train=_cfg(steps=40, ckpt_every=20, eval_every=20), workers=0, progress=False)
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    losses = [r["loss"] for r in rows if "loss" in r]
    assert losses[-1] < 0.5 * losses[0]
    assert man["summary"]["val_objects"] == 1 and man["summary"]["val_samples"] == 2
    assert man["summary"]["final_val_loss"] is not None
    for name in ("curve.png", "recon.png", "encoder.pt", "ckpt.pt", "manifest.json"):
        assert (out / name).stat().st_size > 0
    # the encoder alone reloads with the trained weights
    enc = load_encoder(out)
    x = _views(1)
    ck = torch.load(out / "ckpt.pt", weights_only=False)["model"]
    ref = MVTMAE(enc.cfg, _params().mae)
    ref.load_state_dict(ck)
    assert torch.equal(enc.eval()(x), ref.encoder.eval()(x))
    # a damaged encoder is caught by manifest verify
    assert verify(out) == []
    raw = bytearray((out / "encoder.pt").read_bytes())
    raw[-100] ^= 1
    (out / "encoder.pt").write_bytes(bytes(raw))
    assert verify(out) == ["encoder.pt: sha256 differs from the manifest"]
    (out / "encoder.pt").write_bytes(bytes(raw[:-100]) + bytes([raw[-100] ^ 1]) + bytes(raw[-99:]))
    assert verify(out) == []
    # a finished run is left alone; other settings are refused
    mtime = (out / "encoder.pt").stat().st_mtime_ns
    assert train_mae(views, out, params=_params(), train=_cfg(steps=40, ckpt_every=20, eval_every=20), progress=False) == man
    assert (out / "encoder.pt").stat().st_mtime_ns == mtime
    with pytest.raises(StageError, match="other settings"):
        train_mae(views, out, params=_params("all"), train=_cfg(steps=40), progress=False)


def test_a_stopped_run_resumes_to_the_weights_of_an_uninterrupted_one_for_any_workers(views, tmp_path, monkeypatch):
    _small_model(monkeypatch)
    whole = tmp_path / "whole"
    train_mae(views, whole, params=_params("all"), train=_cfg(), workers=0, progress=False)
    part = tmp_path / "part"
    assert train_mae(views, part, params=_params("all"), train=_cfg(), workers=2, progress=False, stop_after=3) is None
    assert torch.load(part / "ckpt.pt", weights_only=False)["step"] == 2  # the third step was lost with the "kill"
    kept = json.loads((part / CLOCK_FILE).read_text())["kept_s"]  # the time up to that checkpoint
    train_mae(views, part, params=_params("all"), train=_cfg(), workers=2, progress=False)
    # the resumed run's manifest counts the stopped one's time; one run counts nothing earlier
    assert kept > 0 and read_manifest(part)["earlier_seconds"] == kept and read_manifest(whole)["earlier_seconds"] == 0
    assert not (part / CLOCK_FILE).exists()
    res = CliRunner().invoke(main, ["manifest", "show", str(part)])
    assert res.exit_code == 0 and "s in killed runs before" in res.output, res.output
    # the same encoder, byte for byte (the manifests' output hashes agree), and each verifies
    assert read_manifest(whole)["outputs"] == read_manifest(part)["outputs"]
    assert verify(whole) == [] and verify(part) == []
    a = torch.load(whole / "ckpt.pt", weights_only=False)["model"]
    b = torch.load(part / "ckpt.pt", weights_only=False)["model"]
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    steps = [r["step"] for r in map(json.loads, (part / "log.jsonl").read_text().splitlines()) if "loss" in r]
    assert steps == [2, 4, 6, 8]  # the log holds each step once


def test_cli_trains_and_rejects_a_model_that_does_not_fit_the_views(views, tmp_path, monkeypatch):
    _small_model(monkeypatch)
    r = CliRunner().invoke(main, ["train", "mae", "--views", str(views), "--out", str(tmp_path / "r"), "--steps", "2",
                                  "--batch-size", "2", "--decoder-dim", "64", "--decoder-depth", "1", "--workers", "0",
                                  "--quiet"])
    assert r.exit_code == 0, r.output
    assert "2 steps" in r.output and (tmp_path / "r" / "encoder.pt").is_file()
    # --epochs: passes over the training samples (10 here: 12 samples, one object of 2 held out)
    r = CliRunner().invoke(main, ["train", "mae", "--views", str(views), "--out", str(tmp_path / "e"), "--epochs", "1",
                                  "--batch-size", "2", "--decoder-dim", "64", "--decoder-depth", "1", "--workers", "0",
                                  "--val-fraction", "0.2", "--quiet"])
    assert r.exit_code == 0 and "5 steps" in r.output, r.output
    r = CliRunner().invoke(main, ["manifest", "show", str(tmp_path / "r")])
    assert r.exit_code == 0 and "encoder.pt file" in r.output and "train-mae" in r.output
    r = CliRunner().invoke(main, ["manifest", "verify", str(tmp_path / "r")])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["train", "mae", "--views", str(views), "--out", str(tmp_path / "r2"), "--arch", "3dmvp",
                                  "--steps", "2", "--quiet"])
    assert r.exit_code == 1 and "not a multiple of the patch size 10" in r.output


def test_training_reads_a_store_that_keeps_composited_xyz(tmp_path, monkeypatch):
    _small_model(monkeypatch)
    pts = tmp_path / "p.zarr"
    build_points("builtin:pybullet", pts, params=PointParams(points=2000), uids=["duck", "mug"], progress=False)
    render_views_stage(pts, tmp_path / "v.zarr", params=ViewParams(image_size=S, renders=1, xyz_mode="composite"),
                       progress=False)
    man = train_mae(tmp_path / "v.zarr", tmp_path / "run", params=_params("all"), train=_cfg(steps=2), workers=0,
                    progress=False)
    assert man["summary"]["steps"] == 2 and np.isfinite(man["summary"]["final_loss"])


def test_bf16_training_learns_too(views, tmp_path, monkeypatch):
    _small_model(monkeypatch)
    out = tmp_path / "bf16"
    man = train_mae(views, out, params=_params(), train=_cfg(steps=30, ckpt_every=30, eval_every=30, precision="bf16"),
                    workers=0, progress=False)
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    losses = [r["loss"] for r in rows if "loss" in r]
    assert losses[-1] < 0.6 * losses[0] and np.isfinite(man["summary"]["final_val_loss"])
    with pytest.raises(ValueError, match="--precision 'fp16': choose fp32, bf16, auto"):
        TrainConfig(precision="fp16")


def test_the_peak_is_measured_in_about_a_second_even_where_bf16_is_emulated():
    import time

    from mvpdata.train.flops import peak_flops

    for precision in ("fp32", "bf16"):
        t = time.perf_counter()
        peak = peak_flops(precision)
        assert peak > 1e8 and time.perf_counter() - t < 10, precision  # a 2048^3 bf16 product alone took minutes


def test_precision_auto_records_what_it_measured_faster(views, tmp_path, monkeypatch):
    from mvpdata.train.flops import peak_flops, resolve_precision

    _small_model(monkeypatch)
    assert resolve_precision("bf16") == "bf16" and resolve_precision("fp32") == "fp32"
    before = peak_flops("bf16") / peak_flops("fp32")
    r = CliRunner().invoke(main, ["train", "mae", "--views", str(views), "--out", str(tmp_path / "run"), "--steps", "2",
                                  "--precision", "auto", "--workers", "0", "--quiet"])
    assert r.exit_code == 0, r.output
    chosen = read_manifest(tmp_path / "run")["params"]["train"]["precision"]
    after = peak_flops("bf16") / peak_flops("fp32")
    # only where the machine is clear about it before and after the run: another process taking
    # the cores during one measurement moved a reading by 7x once (an AVX512-BF16 EPYC under load)
    if min(before, after) > 1.6 or max(before, after) < 1.0:
        assert chosen == ("bf16" if before > 1.6 else "fp32"), (chosen, before, after)
    monkeypatch.setenv("WORLD_SIZE", "2")
    with pytest.raises(ValueError, match="torchrun"):
        resolve_precision("auto")


def test_a_diverging_run_ends_with_one_line_and_exit_1(views, tmp_path):
    """--lr 1e6 makes the weights inf after one step: the validation loss is NaN. The run stops
    with its one-line reason and a non-zero exit, not 'done' with a NaN in its log."""
    r = CliRunner().invoke(main, ["train", "mae", "--views", str(views), "--out", str(tmp_path / "r"), "--steps", "2",
                                  "--batch-size", "2", "--decoder-dim", "64", "--decoder-depth", "1", "--workers", "0",
                                  "--lr", "1e6", "--warmup", "0", "--eval-every", "1", "--quiet"])
    assert r.exit_code == 1, r.output
    assert r.output.strip().splitlines()[-1].startswith("mvpdata: error:") and "lower --lr" in r.output
    assert "Traceback" not in r.output
