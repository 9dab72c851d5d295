"""The network's outputs: RVT's training targets of an action (targets), RVT's loss
(policy_loss), and the action RVT's agent decodes from the heads (decode_action)."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from mvpdata.models.rvt import split_feat
from mvpdata.ops import actions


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


def decode_action(out: dict) -> np.ndarray:
    """The network's outputs (trans (B, V, S, S) heatmap logits, feat (B, 3 x 72 + 4) logits) ->
    (B, 9) float32 actions as RVT's agent decodes them: the heatmaps' best cube point, the rotation
    bins' angles, argmax of the two classes."""
    f = split_feat(out["feat"].float(), actions.ROT_BINS)
    pos = actions.heatmaps_to_point(out["trans"]).cpu().numpy()
    quat = actions.bins_to_quat(f["rot"].argmax(-1).cpu().numpy())
    grip = f["grip"].argmax(-1).cpu().numpy()[:, None]
    collide = f["collide"].argmax(-1).cpu().numpy()[:, None]
    return np.concatenate([pos, quat, grip, collide], axis=1).astype(np.float32)
