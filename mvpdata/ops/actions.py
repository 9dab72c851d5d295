"""Keyframe actions as RVT learns and predicts them (arrays in, arrays out).

An action is (9,) float32: gripper position (world metres), quaternion xyzw, gripper open,
ignore collisions (mvpdata.store.demos). Each rule below is RVT's (NVlabs/RVT; file named):

* translation target: per view, a Gaussian (sigma 1.5 px) around the point's image location,
  values under exp(-4.5) (3 sigma) set to 0, normalised by (sum + 1e-6) (mvt/utils.py
  generate_hm_from_pt). The image location is RVT's: PyTorch3D's screen coordinate minus 1/S
  (mvt/renderer.py get_pt_loc_on_img), which is the contract's pixel-centre coordinate plus
  0.5 - 1/S (heatmap_pixels);
* translation prediction: over the S^3 lattice of cube points at the pixel centres
  (linspace(-1 + 1/S, 1 - 1/S, S) per axis), each view's softmax heatmap read at the point's image
  location by inverse-distance weighting of the 4 neighbouring pixels (0 outside the image),
  averaged over views; the best point wins (renderer.py get_max_3d_frm_hm_cube);
* rotation: xyz Euler angles in degrees, with the gimbal fix near y = +-90 degrees, shifted by 180,
  divided by 5 and *rounded*, bin 72 folded onto 0; decoded as bin * 5 - 180 (mvt/aug_utils.py);
* gripper open and ignore collisions: two classes each;
* SE(3) augmentation (mvt/augmentation.py apply_se3_aug_con, ver 2): a translation of up to
  0.125 of the bounds' extent per axis, clamped so that the gripper stays in the bounds, and a yaw
  of up to +-45 degrees about the vertical through the gripper's position; the cloud moves with it.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from mvpdata import contract

ROT_BINS = 72
HEATMAP_SIGMA = 1.5


def project(xyz: np.ndarray, views=contract.VIEWS, image_size: int = contract.IMAGE_SIZE) -> np.ndarray:
    """Pixel (column, row) of world points (..., 3) in each view, pixel centres at integers
    (the contract's convention, where the renderer puts the point): (..., V, 2) float."""
    cube = contract.world_to_cube(np.asarray(xyz, np.float64).reshape(-1, 3))
    out = np.stack([np.stack(contract.cube_to_pixel(cube, v, image_size)[:2], axis=-1) for v in views], axis=1)
    return out.reshape(*np.shape(xyz)[:-1], len(views), 2)


def rvt_offset(image_size: int) -> float:
    """RVT's image location minus the contract's pixel coordinate: 0.5 - 1/S pixels."""
    return 0.5 - 1.0 / image_size


def heatmap_pixels(xyz: np.ndarray, views=contract.VIEWS, image_size: int = contract.IMAGE_SIZE) -> np.ndarray:
    """RVT's image location (x = column, y = row) of world points (..., 3) in each view, where its
    target heatmaps are centred and its decoder reads: (..., V, 2) float."""
    return project(xyz, views, image_size) + rvt_offset(image_size)


def gaussian_heatmaps(pix: torch.Tensor, image_size: int, sigma: float = HEATMAP_SIGMA) -> torch.Tensor:
    """(..., V, 2) image locations (x, y) -> (..., V, S, S) target heatmaps, RVT's
    generate_hm_from_pt: a Gaussian cut at 3 sigma, divided by its sum + 1e-6."""
    r = torch.arange(image_size, dtype=torch.float32, device=pix.device)
    dc = (r - pix[..., 0:1]) ** 2  # (..., V, S) over columns
    dr = (r - pix[..., 1:2]) ** 2  # over rows
    g = torch.exp(-(dr[..., :, None] + dc[..., None, :]) / (2 * sigma ** 2))
    g = torch.where(g < float(np.exp(-4.5)), torch.zeros((), device=g.device), g)
    return g / (g.sum(dim=(-2, -1), keepdim=True) + 1e-6)


def _view_tables(prob: torch.Tensor, views) -> list[torch.Tensor]:
    """Per view, (S, S) table T[i_a, i_b] of the heatmap read at the image location of the lattice
    points whose index along the view's a axis is i_a and along its b axis i_b.

    Every lattice point projects to (k + f, k' + f) with integer k, k' and f = 0.5 - 1/S, so RVT's
    4-neighbour inverse-distance weights are the same four numbers everywhere; a point whose
    location exceeds S - 1 along either axis reads 0 (RVT zeroes its weight)."""
    s = prob.shape[-1]
    f = rvt_offset(s)
    d = torch.tensor([[f, f], [f, 1 - f], [1 - f, f], [1 - f, 1 - f]], dtype=torch.float64)
    w = 1.0 / (d.square().sum(-1).sqrt() + 1e-10)
    w = (w / w.sum()).to(prob.dtype)  # weights of (floor, floor), (floor, ceil), (ceil, floor), (ceil, ceil)
    pad = torch.nn.functional.pad(prob, (0, 1, 0, 1))  # (.., S + 1, S + 1): index S is never weighted
    # read[r, c] = value at location (x = c + f, y = r + f)
    read = (w[0] * pad[..., :-1, :-1] + w[1] * pad[..., 1:, :-1] + w[2] * pad[..., :-1, 1:] + w[3] * pad[..., 1:, 1:])
    read[..., s - 1, :] = 0
    read[..., :, s - 1] = 0
    out = []
    for vi, name in enumerate(views):
        (ax, asg), (bx, bsg), _ = contract.VIEW_AXES[name]
        # column k of lattice index i along a: k = i if the image's right is +axis, else S - 1 - i;
        # row k' of index j along b: k' = S - 1 - j (b, upwards, is + in every view)
        t = read[..., vi, :, :]  # [row, col]
        t = t.flip(-2)  # [j, col]
        if asg < 0:
            t = t.flip(-1)
        out.append(t.transpose(-1, -2))  # [i_a, j_b]
    return out


def heatmaps_to_point(logits: torch.Tensor, views=contract.VIEWS) -> torch.Tensor:
    """(..., V, S, S) heatmap logits -> (..., 3) world point: RVT's decoder (module docstring).
    The S^3 scores are sums of per-view (S, S) tables, so no S^3 x V gather is needed."""
    lead = logits.shape[:-3]
    v, s = logits.shape[-3], logits.shape[-1]
    prob = torch.softmax(logits.reshape(-1, v, s * s).float(), dim=-1).view(-1, v, s, s)
    tables = _view_tables(prob, views)
    score = torch.zeros(prob.shape[0], s, s, s, dtype=prob.dtype, device=prob.device)  # [x, y, z]
    shape_of = {(0, 1): (slice(None), slice(None), None), (0, 2): (slice(None), None, slice(None)),
                (1, 2): (None, slice(None), slice(None))}
    for t, name in zip(tables, views):
        (ax, _), (bx, _), _ = contract.VIEW_AXES[name]
        if ax > bx:
            t, key = t.transpose(-1, -2), (bx, ax)
        else:
            key = (ax, bx)
        score += t[(slice(None),) + shape_of[key]]
    idx = (score / v).reshape(prob.shape[0], -1).argmax(dim=1)
    i, j, k = idx // (s * s), (idx // s) % s, idx % s
    lin = torch.linspace(-1 + 1 / s, 1 - 1 / s, s, device=logits.device, dtype=torch.float64)
    cube = torch.stack([lin[i], lin[j], lin[k]], dim=-1)
    world = cube / contract.CUBE_SCALE + torch.as_tensor(contract.SCENE_CENTER, device=cube.device)
    return world.float().reshape(*lead, 3)


def gimbal_fix(euler: np.ndarray) -> np.ndarray:
    """RVT's sensitive_gimble_fix: (..., 3) xyz Euler degrees with y within 1 degree of +-90 set to
    +-90 and the angles recomputed (scipy then puts the whole turn in x, z = 0)."""
    eul = np.array(euler, np.float64, copy=True).reshape(-1, 3)
    sel1 = (89 < eul[:, 1]) & (eul[:, 1] < 91)
    sel2 = (-91 < eul[:, 1]) & (eul[:, 1] < -89)
    eul[sel1, 1] = 90
    eul[sel2, 1] = -90
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's gimbal-lock warning: the fix is meant
        eul = Rotation.from_euler("xyz", eul, degrees=True).as_euler("xyz", degrees=True)
    return eul.reshape(np.shape(euler))


def quat_to_bins(quat: np.ndarray, bins: int = ROT_BINS) -> np.ndarray:
    """(..., 4) xyzw -> (..., 3) int64 bins: RVT's quaternion_to_discrete_euler (gimbal fix, then
    round((euler + 180) / (360 / bins)), bin `bins` folded onto 0)."""
    q = np.asarray(quat, np.float64).reshape(-1, 4)
    eul = gimbal_fix(Rotation.from_quat(q).as_euler("xyz", degrees=True)) + 180.0
    idx = np.around(eul / (360.0 / bins)).astype(np.int64)
    idx[idx == bins] = 0
    return idx.reshape(*np.shape(quat)[:-1], 3)


def bins_to_quat(idx: np.ndarray, bins: int = ROT_BINS) -> np.ndarray:
    """(..., 3) bins -> (..., 4) xyzw quaternions of Euler angles bin * (360 / bins) - 180 (RVT's
    discrete_euler_to_quaternion)."""
    lead = np.shape(idx)[:-1]
    eul = np.asarray(idx, np.float64).reshape(-1, 3) * (360.0 / bins) - 180.0
    return Rotation.from_euler("xyz", eul, degrees=True).as_quat().reshape(*lead, 4).astype(np.float32)


def augment_se3(xyz: np.ndarray, action: np.ndarray, rng: np.random.Generator, *,
                translation: float | np.ndarray = 0.125, yaw_deg: float = 45.0) -> tuple[np.ndarray, np.ndarray, dict]:
    """RVT's SE(3) augmentation of cloud (N, 3) and action (9,) together (module docstring).
    translation: the largest shift as a share of the bounds' extent, one for every axis or (3,)
    per axis (RVT's transform_augmentation_xyz).

    Returns (xyz, action, {"translation": [...] metres, "yaw": degrees}). The action's quaternion
    comes out normalised with w >= 0, as RVT's agent leaves it."""
    a = np.asarray(action, np.float64)
    pos = a[:3]
    extent = contract.BOUNDS_MAX - contract.BOUNDS_MIN
    t = extent * translation * rng.uniform(-1.0, 1.0, size=3)
    t = np.clip(t, contract.BOUNDS_MIN - pos, contract.BOUNDS_MAX - pos)
    yaw = yaw_deg * rng.uniform(-1.0, 1.0)
    rs = Rotation.from_euler("z", yaw, degrees=True).as_matrix()
    rot = Rotation.from_euler("xyz", gimbal_fix(Rotation.from_quat(a[3:7]).as_euler("xyz", degrees=True)),
                              degrees=True).as_matrix()
    q = Rotation.from_matrix(rs.T @ rot).as_quat()
    q = q / np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    out = a.astype(np.float32).copy()
    out[:3] = pos + t
    out[3:7] = q
    moved = ((np.asarray(xyz, np.float64) - pos) @ rs + pos + t).astype(np.float32)  # rs^T (p - pos), row-wise
    return moved, out, {"translation": t.tolist(), "yaw": float(yaw)}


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
