"""The network's inputs: demos samples into batches (collate), the fused clouds into RVT's five
virtual views (render_batch), RVT's SE(3) augmentation and image noise (prepare_batch), and the
proprioception as the network takes it (model_proprio)."""

from __future__ import annotations

import numpy as np
import torch

from mvpdata import contract
from mvpdata.configs.train import PolicyParams
from mvpdata.core.seeds import seed_for
from mvpdata.models.language import text_encoder
from mvpdata.ops import actions


def instruction_embedder(params: PolicyParams):
    """The instruction embedder params name: a list of B str -> (B, 77, 512) float32 tensor."""
    return text_encoder(params.text, params.clip_weights, params.clip_vocab)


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
    from mvpdata.ops.render import render_views

    n = max(1, max(len(x) for x in xyz))
    px = np.zeros((len(xyz), n, 3), np.float32)
    pc = np.zeros((len(xyz), n, 3), np.uint8)
    for i, (x, c) in enumerate(zip(xyz, rgb)):
        px[i, :len(x)], pc[i, :len(c)] = x, c
    lengths = torch.tensor([len(x) for x in xyz])
    dev = torch.device(device)
    return render_views(torch.from_numpy(px).to(dev), torch.from_numpy(pc).to(dev), image_size=image_size,
                        lengths=lengths, xyz_mode="composite")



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
        img = augment_views(img, params.img_aug, generator=torch.Generator().manual_seed(seed_for("img-aug", seed, step)),
                            sample_seeds=[seed_for("img-noise", seed, step, first + i) for i in range(len(xyz))])
    lang = instruction_embedder(params)(batch["instruction"]).to(device)
    return img, model_proprio(batch["proprio"], params.time_input).to(device), lang, torch.from_numpy(np.stack(acts))


def augment_views(views: torch.Tensor, img_aug: float = 0.1, *, generator: torch.Generator | None = None,
                  sample_seeds: list[int] | None = None) -> torch.Tensor:
    """RVT's training-time image noise (rvt/mvt/mvt.py `render`) on a batch (B, V, 10, H, W):
    stdv = img_aug x U(0, 1) drawn once for the batch, noise uniform in [-stdv, stdv] on channels
    0-6 of every view, those channels then clamped to [-1, 1]; the pixel-location channels untouched.
    Random numbers are drawn on the CPU from generator (the same on any device); with
    sample_seeds, each sample's noise from its own seed (a batch split over processes then gets
    the noise it gets whole)."""
    if img_aug == 0:
        return views
    stdv = img_aug * torch.rand(1, generator=generator)
    feat = views[:, :, : contract.CH_DEPTH + 1]
    if sample_seeds is None:
        unit = torch.rand(feat.shape, generator=generator)
    else:
        unit = torch.stack([torch.rand(feat.shape[1:], generator=torch.Generator().manual_seed(int(s)))
                            for s in sample_seeds])
    noise = stdv * (2 * unit - 1)
    out = views.clone()
    out[:, :, : contract.CH_DEPTH + 1] = torch.clamp(feat + noise.to(views.device), -1, 1)
    return out
