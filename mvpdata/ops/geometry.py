"""Meshes to coloured, normalised point clouds: arrays in, arrays out, no file I/O.

The colour of a surface point follows glTF 2.0: ``baseColorTexture x baseColorFactor x COLOR_0``,
multiplied in linear light, with the texture decoded from sRGB. Stored colours are sRGB-encoded
uint8, like an image. For OBJ/MTL the texture (``map_Kd``) is used where there is one, else ``Kd``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mvpdata import contract

# sRGB <-> linear transfer functions (IEC 61966-2-1).
_SRGB_LUT = np.array(
    [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in np.arange(256) / 255.0],
    dtype=np.float32,
)


def srgb_to_linear_u8(c: np.ndarray) -> np.ndarray:
    """uint8 sRGB values (any shape) to float32 linear values in [0, 1]."""
    return _SRGB_LUT[np.asarray(c, dtype=np.uint8)]


def _encode(c: np.ndarray) -> np.ndarray:
    s = np.where(c <= 0.0031308, c * 12.92, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)
    return np.clip(np.rint(s * 255.0), 0, 255).astype(np.uint8)


_LUT_STEPS = 1 << 16
_ENCODE_LUT = _encode(np.arange(_LUT_STEPS, dtype=np.float64) / (_LUT_STEPS - 1))


def linear_to_srgb_u8(c: np.ndarray) -> np.ndarray:
    """Float linear values in [0, 1] (any shape) to uint8 sRGB values (16-bit lookup table)."""
    c = np.clip(np.asarray(c, dtype=np.float32), 0.0, 1.0)
    return _ENCODE_LUT[np.rint(c * (_LUT_STEPS - 1)).astype(np.int32)]


class GeometryError(ValueError):
    """An object that cannot become a point cloud; the message is the one-line reason."""


@dataclass
class SubMesh:
    """One triangle mesh in the object's frame, with what its colour is made of.

    vertices: (n, 3) float64; faces: (f, 3) int64; uv: (n, 2) float or None (origin lower-left);
    texture: (h, w, 3) uint8 sRGB or None; factor: (3,) float linear RGB multiplier;
    vertex_colors: (n, 3) float32 linear RGB or None; face_colors: (f, 3) float32 linear or None;
    wrap: the texture's wrap mode along u and v ("repeat", "clamp" or "mirror", glTF's samplers);
    alpha_cutoff: None for an opaque surface, else no point is kept where the alpha (alpha x
    alpha_texture (h, w) uint8 x vertex_alpha (n,) float32) is below it (glTF's MASK and BLEND).
    """

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None
    factor: np.ndarray = field(default_factory=lambda: np.ones(3, dtype=np.float32))
    vertex_colors: np.ndarray | None = None
    face_colors: np.ndarray | None = None
    wrap: tuple[str, str] = ("repeat", "repeat")
    alpha: float = 1.0
    alpha_cutoff: float | None = None
    alpha_texture: np.ndarray | None = None
    vertex_alpha: np.ndarray | None = None

    @property
    def textured(self) -> bool:
        return self.texture is not None and self.uv is not None


@dataclass
class PointCloud:
    """xyz (N, 3) float32 metres, rgb (N, 3) uint8 sRGB, normals (N, 3) float32 unit vectors."""

    xyz: np.ndarray
    rgb: np.ndarray
    normals: np.ndarray

    def __len__(self) -> int:
        return len(self.xyz)


# --------------------------------------------------------------------------- trimesh -> SubMesh
def _image_array(image) -> np.ndarray | None:
    if image is None:
        return None
    arr = np.asarray(image.convert("RGB") if hasattr(image, "convert") else image)
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    return np.ascontiguousarray(arr[:, :, :3], dtype=np.uint8)


def _rgba_to_linear(c, *, linear: bool) -> np.ndarray:
    """A colour (..., 3 or 4) as uint8 or float in [0, 1] to linear float32 RGB."""
    c = np.asarray(c)
    if c.dtype.kind in "ui":
        if linear:
            return (c[..., :3].astype(np.float32) / np.iinfo(c.dtype).max).astype(np.float32)
        return srgb_to_linear_u8(c[..., :3].astype(np.uint8))
    c = c[..., :3].astype(np.float32)
    return c if linear else srgb_to_linear_u8(np.rint(np.clip(c, 0, 1) * 255))


def submeshes_from_trimesh(obj, *, gltf: bool = False, default_rgb=(0.8, 0.8, 0.8)) -> list[SubMesh]:
    """Flatten a trimesh Scene (or Trimesh) into SubMeshes, every node transform applied.

    gltf: colours follow glTF (factor and COLOR_0 are linear); otherwise vertex colours and
    material colours are read as sRGB display values. default_rgb (sRGB floats) colours meshes
    with no material or colours at all."""
    import trimesh

    if isinstance(obj, trimesh.Trimesh):
        items = [(np.eye(4), obj)]
    elif isinstance(obj, trimesh.Scene):
        items = []
        for node in obj.graph.nodes_geometry:
            transform, name = obj.graph[node]
            items.append((transform, obj.geometry[name]))
    else:
        raise GeometryError(f"unsupported geometry type {type(obj).__name__}")
    default = _rgba_to_linear(np.asarray(default_rgb, dtype=np.float32), linear=False)
    out = []
    for transform, mesh in items:
        if not isinstance(mesh, trimesh.Trimesh):
            continue  # point clouds, paths: no surface
        faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
        if len(faces) == 0:
            continue
        verts = np.asarray(mesh.vertices, dtype=np.float64)
        verts = verts @ np.asarray(transform[:3, :3]).T + np.asarray(transform[:3, 3])
        sub = SubMesh(vertices=verts, faces=faces, factor=default.copy())
        vis = mesh.visual
        kind = getattr(vis, "kind", None)
        if kind == "texture":
            mat = vis.material
            uv = None if vis.uv is None else np.asarray(vis.uv, dtype=np.float64)
            if uv is not None and len(uv) != len(verts):
                uv = None
            if hasattr(mat, "baseColorFactor") or hasattr(mat, "baseColorTexture"):  # PBR
                tex = _image_array(getattr(mat, "baseColorTexture", None))
                fac = getattr(mat, "baseColorFactor", None)
                sub.factor = np.ones(3, np.float32) if fac is None else _rgba_to_linear(fac, linear=True)
            else:  # SimpleMaterial (OBJ/MTL): map_Kd, else Kd
                tex = _image_array(getattr(mat, "image", None))
                dif = getattr(mat, "diffuse", None)
                if tex is not None or dif is None:
                    sub.factor = np.ones(3, np.float32)
                else:
                    sub.factor = _rgba_to_linear(dif, linear=False)
            sub.uv, sub.texture = uv, tex
            vc = getattr(vis, "vertex_attributes", {}).get("color") if hasattr(vis, "vertex_attributes") else None
            if vc is not None and len(vc) == len(verts):
                sub.vertex_colors = _rgba_to_linear(np.asarray(vc), linear=gltf)
        elif kind == "vertex":
            sub.vertex_colors = _rgba_to_linear(np.asarray(vis.vertex_colors), linear=gltf)
            sub.factor = np.ones(3, np.float32)
        elif kind == "face":
            sub.face_colors = _rgba_to_linear(np.asarray(vis.face_colors), linear=gltf)
            sub.factor = np.ones(3, np.float32)
        out.append(sub)
    return out


# --------------------------------------------------------------------------- quality
def check_quality(
    subs: list[SubMesh], *, min_faces: int = 2, max_faces: int = 2_000_000, require_texture: bool = False
) -> None:
    """Raise GeometryError with a one-line reason if the object should not be used."""
    if not subs:
        raise GeometryError("empty: no triangle geometry (empty scene, or points/lines only)")
    for s in subs:
        if not np.isfinite(s.vertices).all():
            raise GeometryError("non-finite (NaN or inf) vertex coordinates")
        if len(s.faces) and (s.faces.min() < 0 or s.faces.max() >= len(s.vertices)):
            raise GeometryError("face indices out of range")
    n_faces = sum(len(s.faces) for s in subs)
    if n_faces < min_faces:
        raise GeometryError(f"too few faces: {n_faces} < {min_faces}")
    if n_faces > max_faces:
        raise GeometryError(f"too many faces: {n_faces} > face limit {max_faces}")
    if require_texture and not any(s.textured for s in subs):
        raise GeometryError("untextured (a texture was required)")


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Areas (f,) of triangles faces (f, 3) over vertices (n, 3)."""
    tri = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


# --------------------------------------------------------------------------- sampling
def _wrap_index(i: np.ndarray, n: int, mode: str) -> np.ndarray:
    """Texel indices i (any integers) wrapped into [0, n) by a glTF sampler's mode."""
    if mode == "clamp":
        return np.clip(i, 0, n - 1)
    if mode == "mirror":
        i = i % (2 * n)
        return np.where(i >= n, 2 * n - 1 - i, i)
    return i % n


def _texel_grid(shape, uv: np.ndarray, wrap: tuple[str, str]):
    """The four texel indices and the weights of a bilinear lookup at uv (origin lower-left)."""
    h, w = shape[:2]
    if wrap == ("repeat", "repeat"):  # the arithmetic every earlier build used: its bytes stay
        x = (uv[:, 0] % 1.0) * w - 0.5
        y = (1.0 - (uv[:, 1] % 1.0)) * h - 0.5
    else:
        x = uv[:, 0] * w - 0.5
        y = (1.0 - uv[:, 1]) * h - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0).astype(np.float32)[:, None]
    fy = (y - y0).astype(np.float32)[:, None]
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    x1 = _wrap_index(x0 + 1, w, wrap[0])
    y1 = _wrap_index(y0 + 1, h, wrap[1])
    return _wrap_index(x0, w, wrap[0]), _wrap_index(y0, h, wrap[1]), x1, y1, fx, fy


def bilinear(texture: np.ndarray, uv: np.ndarray, wrap: tuple[str, str] = ("repeat", "repeat")) -> np.ndarray:
    """Bilinear lookup of texture (h, w, 3) uint8 at uv (n, 2), origin lower-left, each axis
    wrapped by its mode ("repeat", "clamp" to edge or "mirror"ed repeat, as glTF's samplers).

    Returns (n, 3) float32 linear colours (texels decoded from sRGB before filtering)."""
    x0, y0, x1, y1, fx, fy = _texel_grid(texture.shape, uv, wrap)
    lin = srgb_to_linear_u8
    c00, c01 = lin(texture[y0, x0]), lin(texture[y0, x1])
    c10, c11 = lin(texture[y1, x0]), lin(texture[y1, x1])
    return (c00 * (1 - fx) + c01 * fx) * (1 - fy) + (c10 * (1 - fx) + c11 * fx) * fy


def bilinear_alpha(alpha: np.ndarray, uv: np.ndarray, wrap: tuple[str, str] = ("repeat", "repeat")) -> np.ndarray:
    """Bilinear lookup (n,) float32 in [0, 1] of an alpha channel (h, w) uint8 (linear, not sRGB)."""
    x0, y0, x1, y1, fx, fy = _texel_grid(alpha.shape, uv, wrap)
    fx, fy = fx[:, 0], fy[:, 0]

    def at(yy, xx):
        return alpha[yy, xx].astype(np.float32) / 255.0

    return (at(y0, x0) * (1 - fx) + at(y0, x1) * fx) * (1 - fy) + (at(y1, x0) * (1 - fx) + at(y1, x1) * fx) * fy


#: A masked surface is sampled in rounds until n points are kept; past this many draws per point
#: asked for, the visible surface is taken as none (a cut-out of under 1/64 of its area).
MASK_DRAWS = 64


def sample_surface(subs: list[SubMesh], n_points: int, rng: np.random.Generator) -> PointCloud:
    """Area-weighted sampling of exactly n_points surface points over all sub-meshes.

    Where a sub-mesh has an alpha cutoff (glTF's MASK, BLEND), a point whose alpha is below it is
    drawn again: the points are area-weighted over the visible surface only. Returns positions in
    the object's frame, sRGB colours and the sampled faces' unit normals."""
    areas = [face_areas(s.vertices, s.faces) for s in subs]
    all_areas = np.concatenate(areas)
    total = float(all_areas.sum())
    if not np.isfinite(total) or total <= 0.0:
        raise GeometryError("zero surface area")
    probs = all_areas / total
    if all(s.alpha_cutoff is None for s in subs):  # opaque: one round, the draws every earlier build made
        xyz, rgb_lin, normals, _ = _sample_round(subs, n_points, probs, rng)
        return PointCloud(xyz=xyz, rgb=linear_to_srgb_u8(rgb_lin), normals=normals)
    parts, kept, drawn = [], 0, 0
    while kept < n_points:
        if drawn >= MASK_DRAWS * n_points:
            raise GeometryError(f"alpha cut-out: under 1 in {MASK_DRAWS} surface points is visible "
                                "(alphaMode MASK/BLEND removes the rest)")
        m = max(n_points - kept, 1024) * 2
        xyz, rgb_lin, normals, keep = _sample_round(subs, m, probs, rng)
        drawn += m
        parts.append((xyz[keep], rgb_lin[keep], normals[keep]))
        kept += int(keep.sum())
    # The draws come out grouped by face: a uniform subset of the kept ones, not the first n
    pick = np.sort(rng.choice(kept, n_points, replace=False))
    xyz, rgb_lin, normals = (np.concatenate([p[i] for p in parts])[pick] for i in range(3))
    return PointCloud(xyz=xyz, rgb=linear_to_srgb_u8(rgb_lin), normals=normals)


def _sample_round(subs: list[SubMesh], n_points: int, probs: np.ndarray, rng: np.random.Generator):
    """One round of area-weighted draws: xyz, linear colours, normals and the visible mask."""
    # How many points each face gets (multinomial in the face areas): O(F + N), faces in order.
    counts = rng.multinomial(n_points, probs)
    face_global = np.repeat(np.arange(len(probs)), counts)
    r = rng.random((n_points, 2), dtype=np.float32)

    from mvpdata.ops import kernels

    xyz = np.empty((n_points, 3), np.float32)
    normals = np.empty((n_points, 3), np.float32)
    bary = np.empty((n_points, 3), np.float32)
    rgb_lin = np.empty((n_points, 3), np.float32)
    keep = np.ones(n_points, bool)
    bounds = np.concatenate([[0], np.cumsum(counts.reshape(-1))])
    face_starts = np.concatenate([[0], np.cumsum([len(s.faces) for s in subs])])
    for k, s in enumerate(subs):
        lo, hi = bounds[face_starts[k]], bounds[face_starts[k + 1]]  # points of sub-mesh k
        if hi == lo:
            continue
        fidx = face_global[lo:hi] - face_starts[k]
        verts = np.ascontiguousarray(s.vertices, dtype=np.float64)
        faces = np.ascontiguousarray(s.faces, dtype=np.int64)
        b = bary[lo:hi]
        kernels.sample_triangles(verts, faces, fidx, r[lo:hi], xyz[lo:hi], normals[lo:hi], b)
        col = np.empty((hi - lo, 3), np.float32)
        col[:] = s.factor.astype(np.float32)
        alpha = None if s.alpha_cutoff is None else np.full(hi - lo, s.alpha, np.float32)
        if s.textured:
            uv = np.empty((hi - lo, 2), np.float64)
            kernels.interpolate(np.ascontiguousarray(s.uv, dtype=np.float64), faces, fidx, b, uv)
            col *= bilinear(s.texture, uv, s.wrap)
            if alpha is not None and s.alpha_texture is not None:
                alpha *= bilinear_alpha(s.alpha_texture, uv, s.wrap)
        if s.vertex_colors is not None:
            vc = np.empty((hi - lo, 3), np.float32)
            kernels.interpolate(np.ascontiguousarray(s.vertex_colors, dtype=np.float32), faces, fidx, b, vc)
            col *= vc
        if alpha is not None and s.vertex_alpha is not None:
            va = np.empty((hi - lo, 1), np.float32)
            kernels.interpolate(np.ascontiguousarray(s.vertex_alpha.reshape(-1, 1), dtype=np.float32), faces, fidx, b, va)
            alpha *= va[:, 0]
        if s.face_colors is not None:
            col *= s.face_colors[fidx]
        rgb_lin[lo:hi] = col
        if alpha is not None:
            keep[lo:hi] = alpha >= s.alpha_cutoff
    return xyz, rgb_lin, normals, keep


def voxel_downsample(pc: PointCloud, voxel_size: float) -> PointCloud:
    """Open3D voxel down-sampling (voxel_size in the cloud's units) for an even density."""
    import open3d as o3d  # slow import: only where used

    cloud = o3d.geometry.PointCloud()
    cloud.points = o3d.utility.Vector3dVector(pc.xyz.astype(np.float64))
    cloud.colors = o3d.utility.Vector3dVector(pc.rgb.astype(np.float64) / 255.0)
    cloud.normals = o3d.utility.Vector3dVector(pc.normals.astype(np.float64))
    down = cloud.voxel_down_sample(voxel_size)
    nrm = np.asarray(down.normals)
    nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-30)
    return PointCloud(
        xyz=np.asarray(down.points, dtype=np.float32),
        rgb=np.clip(np.rint(np.asarray(down.colors) * 255), 0, 255).astype(np.uint8),
        normals=nrm.astype(np.float32),
    )


# --------------------------------------------------------------------------- normalisation
def yaw_matrix(angle: float) -> np.ndarray:
    """(3, 3) rotation about +z by angle radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


#: glTF and Objaverse are y-up; the workspace is z-up: +90 degrees about x maps +y to +z.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def normalise_into_workspace(
    pc: PointCloud, *, fill: float = 0.8, rotation: np.ndarray | None = None, scale_factor: float = 1.0
) -> tuple[PointCloud, dict]:
    """Rotate, centre and scale a cloud so that it sits in the middle of the scene bounds.

    After the optional rotation (3, 3), the axis-aligned bounding box is centred on
    contract.SCENE_CENTER and its longest side scaled to fill * SCENE_SIZE * scale_factor metres.
    Returns the cloud in world metres and the transform applied (rotation, scale, translation)."""
    rot = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
    xyz = pc.xyz.astype(np.float64) @ rot.T
    cols = np.ascontiguousarray(xyz.T)  # per-axis reductions are much faster on rows
    lo, hi = cols.min(axis=1), cols.max(axis=1)
    extent = float((hi - lo).max())
    if not np.isfinite(extent) or extent <= 0:
        raise GeometryError("degenerate extent (all points coincide)")
    scale = fill * contract.SCENE_SIZE * scale_factor / extent
    translation = contract.SCENE_CENTER - scale * (lo + hi) / 2.0
    world = xyz * scale + translation
    normals = pc.normals.astype(np.float64) @ rot.T
    out = PointCloud(xyz=world.astype(np.float32), rgb=pc.rgb, normals=normals.astype(np.float32))
    return out, {"rotation": rot.tolist(), "scale": scale, "translation": translation.tolist()}


def unproject(depth: np.ndarray, k: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """World points (H, W, 3) float32 of a pinhole depth image (H, W) in metres along the optical
    axis, with intrinsics k (3, 3) and camera-to-world pose (4, 4) (x right, y down, z forward)."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    x = (u - k[0, 2]) / k[0, 0] * depth
    y = (v - k[1, 2]) / k[1, 1] * depth
    cam = np.stack([x, y, depth], axis=-1)
    return (cam @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32)
