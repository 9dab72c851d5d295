"""PNG pictures of views: a grid of each view's RGB and depth, labelled."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mvpdata import contract


def views_grid(views: np.ndarray, names: tuple[str, ...], *, title: str = "", scale: int = 1) -> "Image.Image":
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
        d = views[i, contract.CH_DEPTH]
        filled = d > contract.EMPTY_DEPTH
        dep = np.zeros((h, w), np.uint8)
        if filled.any():
            lo, hi = d[filled].min(), d[filled].max()
            dep[filled] = (255 - 200 * (d[filled] - lo) / max(hi - lo, 1e-6)).astype(np.uint8)
        x = pad + i * (cell_w + pad)
        for row, arr in enumerate([rgb, np.repeat(dep[:, :, None], 3, axis=2)]):
            tile = Image.fromarray(arr).resize((cell_w, cell_h), Image.NEAREST)
            y = top + row * (cell_h + top) + top
            img.paste(tile, (x, y))
            draw.rectangle([x - 1, y - 1, x + cell_w, y + cell_h], outline=(180, 180, 180))
            draw.text((x, y - 13), f"{names[i]} {'rgb' if row == 0 else 'depth'}", fill=(0, 0, 0))
    return img


def save_views_png(views, names, out: str | Path, *, title: str = "", scale: int = 1) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    arr = views.numpy() if hasattr(views, "numpy") else np.asarray(views)
    views_grid(arr, tuple(names), title=title, scale=scale).save(out)
    return out
