"""Keyframe actions as an RVT-style policy learns and predicts them (arrays in, arrays out).

An action is (9,) float32: gripper position (world metres), quaternion xyzw, gripper open,
ignore collisions (mvpdata.store.demos). The policy's targets are:
  * translation: per view, a Gaussian heatmap (sigma 1.5 px) around the position's projection;
    prediction: the cube point whose projections score highest averaged over the views;
  * rotation: Euler angles (xyz, degrees) in 72 bins of 5 degrees per axis;
  * gripper open and ignore collisions: two classes each.
SE(3) augmentation (RVT): the cloud and the action together, translated by up to +-0.125 m per
axis and turned about the vertical through the scene centre by up to +-45 degrees, redrawn until
the action stays inside the scene bounds.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from mvpdata import contract

ROT_BINS = 72
HEATMAP_SIGMA = 1.5


def project(xyz: np.ndarray, views=contract.VIEWS, image_size: int = contract.IMAGE_SIZE) -> np.ndarray:
    """Pixel (column, row) of world points (..., 3) in each view: (..., V, 2) float."""
    cube = contract.world_to_cube(np.asarray(xyz, np.float64).reshape(-1, 3))
    out = np.stack([np.stack(contract.cube_to_pixel(cube, v, image_size)[:2], axis=-1) for v in views], axis=1)
    return out.reshape(*np.shape(xyz)[:-1], len(views), 2)


def gaussian_heatmaps(pix: torch.Tensor, image_size: int, sigma: float = HEATMAP_SIGMA) -> torch.Tensor:
    """(..., V, 2) pixel (column, row) -> (..., V, S, S) Gaussians normalised to sum 1 per view."""
    r = torch.arange(image_size, dtype=torch.float32, device=pix.device)
    dc = (r - pix[..., 0:1]) ** 2  # (..., V, S) over columns
    dr = (r - pix[..., 1:2]) ** 2  # over rows
    g = torch.exp(-(dr[..., :, None] + dc[..., None, :]) / (2 * sigma ** 2))
    return g / g.sum(dim=(-2, -1), keepdim=True).clamp_min(1e-12)


def quat_to_bins(quat: np.ndarray, bins: int = ROT_BINS) -> np.ndarray:
    """(..., 4) xyzw -> (..., 3) int64 bin indices of the xyz Euler angles in [-180, 180)."""
    q = np.asarray(quat, np.float64).reshape(-1, 4)
    eul = Rotation.from_quat(q).as_euler("xyz", degrees=True)
    width = 360.0 / bins
    idx = np.floor((eul + 180.0) / width).astype(np.int64) % bins
    return idx.reshape(*np.shape(quat)[:-1], 3)


def bins_to_quat(idx: np.ndarray, bins: int = ROT_BINS) -> np.ndarray:
    """(..., 3) bin indices -> (..., 4) xyzw quaternions at the bins' centres."""
    lead = np.shape(idx)[:-1]
    eul = (np.asarray(idx).reshape(-1, 3) + 0.5) * (360.0 / bins) - 180.0
    return Rotation.from_euler("xyz", eul, degrees=True).as_quat().reshape(*lead, 4).astype(np.float32)


def heatmaps_to_point(logits: torch.Tensor, views=contract.VIEWS, grid: int = 64) -> torch.Tensor:
    """(..., V, S, S) heatmap logits -> (..., 3) world point: over a grid^3 lattice of the cube,
    the point whose projections have the highest log-probability summed over views, refined once
    on a finer lattice around it."""
    lead = logits.shape[:-3]
    v, s = logits.shape[-3], logits.shape[-1]
    logp = torch.log_softmax(logits.reshape(-1, v, s * s).float(), dim=-1)  # (B, V, S S)
    b = logp.shape[0]

    def score(points: torch.Tensor) -> torch.Tensor:  # points (B, P, 3) cube -> (B, P)
        total = torch.zeros(points.shape[:2], device=points.device)
        for vi, name in enumerate(views):
            (ax, asg), (bx, bsg), _ = contract.VIEW_AXES[name]
            col = ((1 + asg * points[..., ax]) * s / 2 - 0.5).round().clamp(0, s - 1).long()
            row = ((1 - bsg * points[..., bx]) * s / 2 - 0.5).round().clamp(0, s - 1).long()
            total += logp[:, vi].gather(1, row * s + col)
        return total

    lin = (torch.arange(grid, device=logits.device, dtype=torch.float32) + 0.5) / grid * 2 - 1
    lattice = torch.stack(torch.meshgrid(lin, lin, lin, indexing="ij"), dim=-1).reshape(1, -1, 3).expand(b, -1, -1)
    best = lattice[torch.arange(b), score(lattice).argmax(dim=1)]  # (B, 3)
    step = 2.0 / grid
    fine = (torch.arange(9, device=logits.device, dtype=torch.float32) - 4) / 8 * step
    local = torch.stack(torch.meshgrid(fine, fine, fine, indexing="ij"), dim=-1).reshape(1, -1, 3)
    cand = (best[:, None] + local).clamp(-1, 1)
    best = cand[torch.arange(b), score(cand).argmax(dim=1)]
    world = best.double() / contract.CUBE_SCALE + torch.as_tensor(contract.SCENE_CENTER, device=best.device)
    return world.float().reshape(*lead, 3)


def augment_se3(xyz: np.ndarray, action: np.ndarray, rng: np.random.Generator, *, translation: float = 0.125,
                yaw_deg: float = 45.0, tries: int = 10) -> tuple[np.ndarray, np.ndarray, dict]:
    """Move cloud (N, 3) and action (9,) together by one draw (see the module docstring).
    Returns (xyz, action, {"translation": [...], "yaw": degrees}); the identity if no draw in
    `tries` keeps the action's position inside the bounds."""
    c = contract.SCENE_CENTER
    for _ in range(tries):
        t = rng.uniform(-translation, translation, size=3)
        yaw = rng.uniform(-yaw_deg, yaw_deg)
        rot = Rotation.from_euler("z", yaw, degrees=True)
        pos = rot.apply(action[:3] - c) + c + t
        if contract.in_bounds(pos[None])[0]:
            out = action.astype(np.float32).copy()
            out[:3] = pos
            out[3:7] = (rot * Rotation.from_quat(action[3:7])).as_quat()
            moved = (rot.apply(np.asarray(xyz, np.float64) - c) + c + t).astype(np.float32)
            return moved, out, {"translation": t.tolist(), "yaw": float(yaw)}
    return np.asarray(xyz, np.float32), action.astype(np.float32), {"translation": [0.0, 0.0, 0.0], "yaw": 0.0}


def observation_cloud(rgb: np.ndarray, points: np.ndarray, depth: np.ndarray | None = None,
                      far: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fuse cameras (C, H, W, 3) uint8 and world points (C, H, W, 3) into one cloud inside the scene
    bounds: (xyz (N, 3) float32, rgb (N, 3) uint8). depth/far drop pixels at the far plane (no hit)."""
    xyz = points.reshape(-1, 3)
    col = rgb.reshape(-1, 3)
    keep = contract.in_bounds(xyz)
    if depth is not None and far is not None:
        keep &= depth.reshape(-1) < far * 0.99
    return xyz[keep].astype(np.float32), col[keep]
