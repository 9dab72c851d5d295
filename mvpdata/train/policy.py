"""`train policy`: finetune an RVT-style policy (the MVT encoder, optionally from train mae's
encoder.pt, plus a light action decoder) on a demos store, rendering its views on the fly.

A sample is a camera frame of a successful demonstration paired with the next keyframe's action
(mvpdata.store.demos). Its four cameras are fused into one cloud inside the scene bounds, moved
with the action by RVT's SE(3) augmentation (drawn from (seed, step, position in the batch)),
and rendered into the five virtual views by render_views in "depth" mode, the form views stores
keep, so that a pretrained encoder sees what it was pretrained on. Loss: cross-entropy of the
heatmaps against Gaussians around the projected target (per view, over pixels), of the 3 x 72
rotation bins, of gripper open and of ignore collisions (RVT).

Out, in the run folder: policy.pt (what eval loads), ckpt.pt, log.jsonl, curve.png,
heatmaps.png (a training sample's predicted heatmaps with the target marked) and manifest.json.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from mvpdata import actions, contract
from mvpdata.manifest import file_record, new_manifest, read_manifest
from mvpdata.models.mvt import MVTConfig, model_config
from mvpdata.models.policy import PolicyConfig, RVTPolicy, tokenize
from mvpdata.parallel import StageError, finish_output, prepare_output
from mvpdata.train.loop import TrainConfig, fit, read_model_file, save_checkpoint, seed_for, with_epochs

POLICY_NAME = "policy.pt"
HEATMAPS_NAME = "heatmaps.png"


@dataclass(frozen=True)
class PolicyParams:
    """What train policy takes beyond the optimiser settings."""

    model: str = "small"  # encoder size when not starting from an encoder
    image_size: int = contract.IMAGE_SIZE
    decoder: PolicyConfig = PolicyConfig()
    augment: bool = True


def _far() -> float:
    from mvpdata.sim.cameras import FAR

    return FAR


def _collate(items: list[dict]) -> dict:
    """Keep the clouds as lists (their sizes differ); stack the rest."""
    far = _far()
    out = {"xyz": [], "rgb": []}
    for it in items:
        xyz, rgb = actions.observation_cloud(it["rgb"].numpy(), it["points"].numpy(), it["depth"].numpy(), far)
        out["xyz"].append(xyz)
        out["rgb"].append(rgb)
    out["action"] = torch.stack([it["action"] for it in items])
    out["proprio"] = torch.stack([it["proprio"] for it in items])
    out["instruction"] = [it["instruction"] for it in items]
    return out


def render_batch(xyz: list[np.ndarray], rgb: list[np.ndarray], image_size: int, device) -> torch.Tensor:
    """(B, 5, 10, S, S) views of clouds of different sizes (padded, rendered together)."""
    from mvpdata.render import render_views

    n = max(1, max(len(x) for x in xyz))
    px = np.zeros((len(xyz), n, 3), np.float32)
    pc = np.zeros((len(xyz), n, 3), np.uint8)
    for i, (x, c) in enumerate(zip(xyz, rgb)):
        px[i, :len(x)], pc[i, :len(c)] = x, c
    lengths = torch.tensor([len(x) for x in xyz])
    dev = torch.device(device)
    return render_views(torch.from_numpy(px).to(dev), torch.from_numpy(pc).to(dev), image_size=image_size,
                        lengths=lengths, xyz_mode="depth")


def targets(action: torch.Tensor, image_size: int) -> dict:
    """Training targets of (B, 9) actions: heatmaps (B, V, S, S), rot (B, 3), grip (B,), collide (B,)."""
    a = action.cpu().numpy()
    pix = torch.from_numpy(actions.project(a[:, :3], image_size=image_size)).float()
    return {"heatmap": actions.gaussian_heatmaps(pix, image_size), "rot": torch.from_numpy(actions.quat_to_bins(a[:, 3:7])),
            "grip": torch.from_numpy((a[:, 7] > 0.5).astype(np.int64)),
            "collide": torch.from_numpy((a[:, 8] > 0.5).astype(np.int64))}


def policy_loss(out: dict, tgt: dict) -> tuple[torch.Tensor, dict]:
    """RVT's losses, summed; also returns each term."""
    b, v = out["heatmap"].shape[:2]
    logp = torch.log_softmax(out["heatmap"].reshape(b, v, -1), dim=-1)
    trans = -(tgt["heatmap"].reshape(b, v, -1) * logp).sum(-1).mean()
    rot = F.cross_entropy(out["rot"].reshape(-1, out["rot"].shape[-1]), tgt["rot"].reshape(-1))
    grip = F.cross_entropy(out["grip"], tgt["grip"])
    collide = F.cross_entropy(out["collide"], tgt["collide"])
    return trans + rot + grip + collide, {"trans": trans.item(), "rot": rot.item(), "grip": grip.item(),
                                          "collide": collide.item()}


def prepare_batch(batch: dict, step: int, seed: int, image_size: int, augment: bool, device) -> tuple:
    """Augment (drawn from (seed, step, i)), render, tokenise: (views, proprio, words, action)."""
    xyz, acts = [], []
    for i, (x, a) in enumerate(zip(batch["xyz"], batch["action"].numpy())):
        if augment:
            x, a, _ = actions.augment_se3(x, a, np.random.default_rng(seed_for("aug", seed, step, i)))
        xyz.append(x)
        acts.append(a)
    views = render_batch(xyz, batch["rgb"], image_size, device)
    return (views, batch["proprio"].to(device), tokenize(batch["instruction"]).to(device),
            torch.from_numpy(np.stack(acts)))


def build_policy(enc_cfg: MVTConfig, decoder: PolicyConfig, encoder_state: dict | None = None, *, seed: int = 0) -> RVTPolicy:
    """A fresh policy (initial weights drawn from seed) whose encoder takes encoder_state if given."""
    torch.manual_seed(seed_for("init", seed))
    model = RVTPolicy(enc_cfg, decoder)
    if encoder_state is not None:
        model.encoder.load_state_dict(encoder_state)
    return model


def save_policy(path: Path, model: RVTPolicy, info: dict) -> None:
    save_checkpoint(path, {"format": contract.POLICY_FORMAT, "version": contract.POLICY_FORMAT_VERSION,
                           "encoder_config": model.encoder.cfg.to_dict(), "policy_config": model.cfg.to_dict(),
                           "state_dict": model.state_dict(), "info": info})


def load_policy(path: str | Path, map_location="cpu") -> tuple[RVTPolicy, dict]:
    """(policy in eval mode, info) from a policy.pt written by train policy (or its run folder)."""
    ck = read_model_file(path, POLICY_NAME, contract.POLICY_FORMAT, contract.POLICY_FORMAT_VERSION, "train policy",
                         map_location)
    model = RVTPolicy(MVTConfig(**ck["encoder_config"]), PolicyConfig(**ck["policy_config"]))
    model.load_state_dict(ck["state_dict"])
    return model.eval(), ck["info"]


def train_policy(demos: str | Path, out: str | Path, *, params: PolicyParams = PolicyParams(),
                 encoder: str | Path | None = None, train: TrainConfig = TrainConfig(), epochs: float | None = None,
                 workers: int = 2,
                 device: str = "cpu", overwrite: bool = False, progress: bool = True,
                 stop_after: int | None = None) -> dict | None:
    """Train (or resume, or find finished) a policy run; returns its manifest, None if stopped early."""
    from mvpdata.store.demos import open_demos
    from mvpdata.train.mae import load_encoder

    demos, out = Path(demos), Path(out)
    ds = open_demos(demos)
    if len(ds) == 0:
        raise StageError(f"{demos}: no samples (no successful episode with a keyframe after a camera frame)")
    train = with_epochs(train, epochs, len(ds))
    enc_state = None
    if encoder is not None:
        enc = load_encoder(encoder)
        enc_cfg = enc.cfg
        if enc_cfg.image_size != params.image_size:
            raise StageError(f"{encoder}: the encoder takes {enc_cfg.image_size} px views, not {params.image_size}")
        enc_state = enc.state_dict()
        enc_hash = file_record(Path(encoder) if Path(encoder).is_file() else Path(encoder) / "encoder.pt")["sha256"]
    else:
        enc_cfg = model_config(params.model, image_size=params.image_size)
        enc_hash = None
    if params.decoder.heads == 0:  # as many heads as the encoder
        params = replace(params, decoder=replace(params.decoder, heads=enc_cfg.heads))
    src_man = read_manifest(demos)
    identity = {"encoder_config": enc_cfg.to_dict(), "decoder": params.decoder.to_dict(), "augment": params.augment,
                "image_size": params.image_size, "encoder": enc_hash, "train": train.to_dict(), "demos": str(demos.resolve()),
                "demos_hashes": hashlib.sha256(json.dumps(src_man["outputs"], sort_keys=True).encode()).hexdigest()}
    done = prepare_output(out, identity, overwrite=overwrite, create=lambda: out.mkdir(parents=True))
    if done is not None:
        return done
    model = build_policy(enc_cfg, params.decoder, enc_state, seed=train.seed)
    terms: list[dict] = []

    def loss_fn(m, batch, step):
        views, prop, words, act = prepare_batch(batch, step, train.seed, params.image_size, params.augment, device)
        loss, parts = policy_loss(m(views, prop, words), {k: v.to(device) for k, v in targets(act, params.image_size).items()})
        terms.append(parts)
        return loss

    res = fit(model, ds, np.arange(len(ds)), loss_fn, train, out, workers=workers, device=device, collate=_collate,
              progress=progress, stop_after=stop_after,
              title=f"train policy: {demos.name}" + (f", encoder {Path(encoder).name}" if encoder else ", from scratch"))
    if res.step < train.steps:
        return None
    tasks = sorted({e["task"] for e in ds.episodes if e.get("success")})
    info = {"demos": str(demos.resolve()), "tasks": tasks, "image_size": params.image_size, "encoder": enc_hash,
            "camera_size": int(ds.attrs.get("image_size", 128)),  # eval renders its cameras at this size
            "steps": res.step, "seed": train.seed}
    save_policy(out / POLICY_NAME, model, info)
    save_heatmaps(model, ds, out / HEATMAPS_NAME, params.image_size, device)
    man = new_manifest("train-policy", {**identity, "workers": workers, "device": str(device)}, seed=train.seed,
                       source={"kind": "demos", "path": str(demos.resolve())})
    man["identity"] = identity
    man["inputs"] = [{"path": str(demos / contract.MANIFEST_NAME), "outputs": src_man["outputs"]}]
    last = terms[-1] if terms else {}
    man["summary"] = {"steps": res.step, "samples": len(ds), "tasks": tasks, "final_loss": res.last_loss,
                      "final_terms": last, "parameters": sum(p.numel() for p in model.parameters()),
                      "train_samples_per_s": res.train_samples_per_s, "data_wait_fraction": res.data_wait_fraction,
                      "resumed_from": res.resumed_from}
    man["outputs"] = {POLICY_NAME: file_record(out / POLICY_NAME)}
    return finish_output(out, man)


def save_heatmaps(model: RVTPolicy, ds, path: Path, image_size: int, device="cpu") -> Path:
    """PNG of sample 0: per view, the rendered RGB with the target pixel marked, and the predicted heatmap."""
    from mvpdata.preview import save_rows_png

    batch = _collate([ds[0]])
    views, prop, words, act = prepare_batch(batch, 0, 0, image_size, False, device)
    model.eval()
    with torch.no_grad():
        heat = torch.softmax(model(views, prop, words)["heatmap"][0].flatten(1), -1).view(-1, image_size, image_size).cpu()
    rgb = (views[0, :, contract.CH_RGB].clamp(0, 1).permute(0, 2, 3, 1).cpu().numpy() * 255).astype(np.uint8)
    pix = np.rint(actions.project(act[0, :3].numpy()[None], image_size=image_size)[0]).astype(int)
    for v, (c, r) in enumerate(pix):
        r0, r1, c0, c1 = max(r - 2, 0), min(r + 3, image_size), max(c - 2, 0), min(c + 3, image_size)
        rgb[v, r0:r1, c0:c1] = (255, 255, 0)
    h = (heat / heat.amax(dim=(1, 2), keepdim=True).clamp_min(1e-12)).numpy()
    hm = np.stack([255 * h, 80 * h, 255 * (1 - h)], axis=-1).astype(np.uint8)
    return save_rows_png([("views, target in yellow", rgb), ("predicted heatmap", hm)], contract.VIEWS, path,
                         title=f"{batch['instruction'][0]}", scale=max(1, 160 // image_size))
