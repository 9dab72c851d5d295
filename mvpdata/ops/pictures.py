"""Pictures of views, arrays in and a PIL image out (the callers write them: core.files.write_image):
a view's depth as grey, a grid of each view's RGB and depth, a grid of labelled rows of images."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mvpdata import contract

if TYPE_CHECKING:
    from PIL import Image


def depth_grey(d: np.ndarray) -> np.ndarray:
    """A view's depth channel (H, W), EMPTY_DEPTH where nothing was hit, as grey (H, W) uint8: the
    nearest hit 255, the farthest 55, nothing 0 (stretched over the hits' own range)."""
    filled = d > contract.EMPTY_DEPTH
    dep = np.zeros(d.shape, np.uint8)
    if filled.any():
        lo, hi = d[filled].min(), d[filled].max()
        dep[filled] = (255 - 200 * (d[filled] - lo) / max(hi - lo, 1e-6)).astype(np.uint8)
    return dep

def views_grid(views: np.ndarray, names: tuple[str, ...], *, title: str = "", scale: int = 1) -> Image.Image:
    """(V, 10, H, W) views -> a PIL image: row 1 the RGB of each view, row 2 its depth (near is bright)."""
    from PIL import Image, ImageDraw

    v, _, h, w = views.shape
    pad, top = 4, 16
    cell_w, cell_h = w * scale, h * scale
    img = Image.new("RGB", (v * (cell_w + pad) + pad, top + 2 * (cell_h + top) + pad), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    if title:
        draw.text((pad, 2), title, fill=(0, 0, 0))
    for i in range(v):
        rgb = np.clip(views[i, contract.CH_RGB].transpose(1, 2, 0) * 255, 0, 255).astype(np.uint8)
        dep = depth_grey(views[i, contract.CH_DEPTH])
        x = pad + i * (cell_w + pad)
        for row, arr in enumerate([rgb, np.repeat(dep[:, :, None], 3, axis=2)]):
            tile = Image.fromarray(arr).resize((cell_w, cell_h), Image.NEAREST)
            y = top + row * (cell_h + top) + top
            img.paste(tile, (x, y))
            draw.rectangle([x - 1, y - 1, x + cell_w, y + cell_h], outline=(180, 180, 180))
            draw.text((x, y - 13), f"{names[i]} {'rgb' if row == 0 else 'depth'}", fill=(0, 0, 0))
    return img


def rows_grid(rows: list[tuple[str, np.ndarray]], names, *, title: str = "", scale: int = 1) -> Image.Image:
    """A grid picture: one row per (label, (V, H, W, 3) uint8 images), one column per view name."""
    from PIL import Image, ImageDraw

    v, h, w = rows[0][1].shape[:3]
    pad, top = 4, 16
    cw, ch = w * scale, h * scale
    img = Image.new("RGB", (v * (cw + pad) + pad, top + len(rows) * (ch + top) + pad), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    if title:
        draw.text((pad, 2), title, fill=(0, 0, 0))
    for r, (label, arr) in enumerate(rows):
        for i in range(v):
            x, y = pad + i * (cw + pad), top + r * (ch + top) + top
            img.paste(Image.fromarray(arr[i]).resize((cw, ch), Image.NEAREST), (x, y))
            draw.rectangle([x - 1, y - 1, x + cw, y + ch], outline=(180, 180, 180))
            draw.text((x, y - 13), f"{names[i]}: {label}", fill=(0, 0, 0))
    return img
