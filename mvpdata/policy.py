"""What train, eval and export share about a policy: its settings (PolicyParams), building,
saving and loading RVT's network (policy.pt), turning demos samples into batches (collate), the
fused clouds into RVT's virtual views (render_batch), RVT's augmentation and image noise
(prepare_batch), the proprioception as the network takes it, the training targets and RVT's
loss. The trainer (mvpdata.train.policy) adds the optimisation; eval adds the simulator.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from mvpdata import actions, contract
from mvpdata.checkpoint import read_model_file, save_checkpoint
from mvpdata.config import IMG_AUG, PolicyParams
from mvpdata.models.rvt import RVTConfig, RVTMVT, split_feat
from mvpdata.runtime import seed_for

#: the settings live in mvpdata.config (torch-free, read by the CLI); here for the policy's users
__all__ = ["IMG_AUG", "POLICY_NAME", "PolicyParams", "policy_params", "model_proprio", "collate", "render_batch",
           "targets", "policy_loss", "prepare_batch", "build_policy", "save_policy", "load_policy"]

POLICY_NAME = "policy.pt"


def policy_params(info: dict) -> PolicyParams:
    """The PolicyParams a trained policy's inputs need (its policy.pt's info): view size, text
    encoder, time input."""
    files = info.get("text_files") or {}
    return PolicyParams(image_size=info["image_size"], text=info.get("text", "hashed"),
                        clip_weights=files.get("clip_weights", {}).get("path"),
                        clip_vocab=files.get("clip_vocab", {}).get("path"), time_input=info.get("time_input", True))


def model_proprio(prop: torch.Tensor, time_input: bool = True) -> torch.Tensor:
    """(B, 4) proprioception as the network takes it: as is, or (time_input False) with the time
    held at 0, so that the keyframe index cannot be read."""
    if time_input:
        return prop
    out = prop.clone()
    out[..., contract.PROPRIO_TIME] = 0.0
    return out


def collate(items: list[dict]) -> dict:
    """A DataLoader collate_fn for demos samples: each sample's cameras fused into one cloud (kept
    as lists: their sizes differ); actions, proprioception and instructions stacked or listed."""
    far = contract.CAMERA_FAR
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
    """(B, 5, 10, S, S) views of clouds of different sizes (padded, rendered together), as RVT
    renders them (channels 0-2 the composited cube xyz)."""
    from mvpdata.render import render_views

    n = max(1, max(len(x) for x in xyz))
    px = np.zeros((len(xyz), n, 3), np.float32)
    pc = np.zeros((len(xyz), n, 3), np.uint8)
    for i, (x, c) in enumerate(zip(xyz, rgb)):
        px[i, :len(x)], pc[i, :len(c)] = x, c
    lengths = torch.tensor([len(x) for x in xyz])
    dev = torch.device(device)
    return render_views(torch.from_numpy(px).to(dev), torch.from_numpy(pc).to(dev), image_size=image_size,
                        lengths=lengths, xyz_mode="composite")


def targets(action: torch.Tensor, image_size: int) -> dict:
    """RVT's training targets of (B, 9) actions: trans (B, V, S, S) heatmaps, rot (B, 3) bins,
    grip (B,), collide (B,) classes."""
    a = action.cpu().numpy()
    pix = torch.from_numpy(actions.heatmap_pixels(a[:, :3], image_size=image_size)).float()
    return {"trans": actions.gaussian_heatmaps(pix, image_size), "rot": torch.from_numpy(actions.quat_to_bins(a[:, 3:7])),
            "grip": torch.from_numpy((a[:, 7] > 0.5).astype(np.int64)),
            "collide": torch.from_numpy((a[:, 8] > 0.5).astype(np.int64))}


def policy_loss(out: dict, tgt: dict) -> tuple[torch.Tensor, dict]:
    """RVT's loss: trans + rot_x + rot_y + rot_z + grip + collision, each a mean over the batch
    (trans over views too); also returns each term."""
    b, v = out["trans"].shape[:2]
    logp = torch.log_softmax(out["trans"].reshape(b, v, -1).float(), dim=-1)
    terms = {"trans": -(tgt["trans"].reshape(b, v, -1) * logp).sum(-1).mean()}
    f = split_feat(out["feat"].float(), actions.ROT_BINS)
    for i, axis in enumerate("xyz"):
        terms[f"rot_{axis}"] = F.cross_entropy(f["rot"][:, i], tgt["rot"][:, i])
    terms["grip"] = F.cross_entropy(f["grip"], tgt["grip"])
    terms["collide"] = F.cross_entropy(f["collide"], tgt["collide"])
    return sum(terms.values()), {k: t.item() for k, t in terms.items()}


def prepare_batch(batch: dict, step: int, seed: int, params: PolicyParams, device, *, training: bool = True,
                  first: int = 0) -> tuple:
    """Augment (drawn from (seed, step, first + i): sample i's position in the step's batch),
    render, add image noise, embed the instructions: (img (B, V, 10, S, S), proprio (B, 4),
    lang_emb (B, 77, 512), actions (B, 9))."""
    xyz, acts = [], []
    for i, (x, a) in enumerate(zip(batch["xyz"], batch["action"].numpy())):
        if training and params.augment:
            x, a, _ = actions.augment_se3(x, a, np.random.default_rng(seed_for("aug", seed, step, first + i)),
                                          translation=np.asarray(params.aug_translation, np.float64),
                                          yaw_deg=params.aug_yaw)
        xyz.append(x)
        acts.append(a)
    img = render_batch(xyz, batch["rgb"], params.image_size, device)
    if training:
        from mvpdata.render import augment_views

        img = augment_views(img, params.img_aug, generator=torch.Generator().manual_seed(seed_for("img-aug", seed, step)),
                            sample_seeds=[seed_for("img-noise", seed, step, first + i) for i in range(len(xyz))])
    lang = params.embed()(batch["instruction"]).to(device)
    return img, model_proprio(batch["proprio"], params.time_input).to(device), lang, torch.from_numpy(np.stack(acts))


def build_policy(cfg: RVTConfig, encoder_state: dict | None = None, *, init_state: dict | None = None,
                 seed: int = 0, pretrained_proprio: bool = False) -> RVTMVT:
    """A fresh network (initial weights drawn from seed); encoder_state (train mae's encoder) or
    init_state (a whole network's, e.g. from an RVT checkpoint) replace its weights if given.

    With encoder_state, fc_bef_attn's proprio-half input columns keep their fresh values (as from
    scratch): pretraining has no proprioception and feeds zeros there, so those columns learnt to
    read only the position encoding's proprio half, and a policy that starts from them reads the
    proprioception less (docs/policy.md, docs/log/2026-12-20-15-fresh-proprio-columns.md).
    pretrained_proprio: load them too (mvpdata's behaviour before that measurement)."""
    torch.manual_seed(seed_for("init", seed))
    model = RVTMVT(cfg)
    if pretrained_proprio and encoder_state is None:
        raise ValueError("pretrained_proprio loads part of a pretrained encoder: give encoder_state")
    if encoder_state is not None:
        w = model.fc_bef_attn.linear.weight
        kept = w.detach()[:, cfg.im_channels:].clone()
        model.load_encoder(encoder_state)
        if not pretrained_proprio:
            with torch.no_grad():
                w[:, cfg.im_channels:] = kept
    if init_state is not None:
        model.load_state_dict(init_state, strict=True)
    return model


def save_policy(path: Path, model: RVTMVT, info: dict) -> None:
    save_checkpoint(path, {"format": contract.POLICY_FORMAT, "version": contract.POLICY_FORMAT_VERSION,
                           "config": model.cfg.to_dict(), "state_dict": model.state_dict(), "info": info})


def load_policy(path: str | Path, map_location="cpu") -> tuple[RVTMVT, dict]:
    """(network in eval mode, info) from a policy.pt written by train policy (or its run folder)."""
    ck = read_model_file(path, POLICY_NAME, contract.POLICY_FORMAT, contract.POLICY_FORMAT_VERSION, "train policy",
                         map_location, min_version=2)
    model = RVTMVT(RVTConfig(**ck["config"]))
    model.load_state_dict(ck["state_dict"])
    return model.eval(), ck["info"]
