"""PNG pictures of views: a grid of each view's RGB and depth, labelled."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mvpdata.core.files import write_image
from mvpdata.ops.pictures import views_grid

if TYPE_CHECKING:
    pass



def save_views_png(views, names, out: str | Path, *, title: str = "", scale: int = 1) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    arr = views.numpy() if hasattr(views, "numpy") else np.asarray(views)
    write_image(views_grid(arr, tuple(names), title=title, scale=scale), out)
    return out


def _episode_slices(store, episode: int):
    """(root, meta, camera-frame slice, keyframe slice) of one demos-store episode."""
    import json

    import zarr

    from mvpdata.store.common import read_strings

    root = zarr.open_group(str(store), mode="r")
    metas = [json.loads(m) for m in read_strings(root["episodes"])]
    if not 0 <= episode < len(metas):
        raise IndexError(f"episode {episode} out of range for {len(metas)} episodes")
    c0 = int(root["cam_ends"][episode - 1]) if episode else 0
    k0 = int(root["keyframe_ends"][episode - 1]) if episode else 0
    return root, metas[episode], slice(c0, int(root["cam_ends"][episode])), slice(k0, int(root["keyframe_ends"][episode]))


def save_episode_png(store: str | Path, episode: int, out: str | Path) -> Path:
    """A demos-store episode: a row per keyframe of the four cameras, and the keyframe path drawn
    over the front camera of the first row."""
    from PIL import Image, ImageDraw

    root, meta, cams, kfs = _episode_slices(store, episode)
    c0 = cams.start
    cam_frame = root["cam_frame"][cams]
    kf = root["keyframe"][kfs]
    actions = root["action"][kfs]
    rows = [int(np.searchsorted(cam_frame, f)) for f in kf if f in set(cam_frame.tolist())]
    names = root.attrs["cameras"]
    s = int(root.attrs["image_size"])
    pad, top = 4, 16
    img = Image.new("RGB", (len(names) * (s + pad) + pad, top + max(1, len(rows)) * (s + top) + pad), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    draw.text((pad, 2), f"{meta['task']} #{meta['index']}: {meta['instruction']} ({'success' if meta['success'] else 'failed'})",
              fill=(0, 0, 0))
    for r, row in enumerate(rows):
        rgb = root["rgb"][c0 + row]
        y = top + r * (s + top) + top
        for v, name in enumerate(names):
            x = pad + v * (s + pad)
            img.paste(Image.fromarray(rgb[v]), (x, y))
            draw.text((x, y - 13), f"{name} kf {r}", fill=(0, 0, 0))
    if rows:  # the keyframe path over the first front view
        intr = root["intrinsics"][c0 + rows[0]][0]
        extr = root["extrinsics"][c0 + rows[0]][0]
        world_to_cam = np.linalg.inv(extr)
        pts = actions[:, :3] @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
        uv = pts[:, :2] / pts[:, 2:3] * [intr[0, 0], intr[1, 1]] + [intr[0, 2], intr[1, 2]]
        xy = [(pad + u, top + top + v) for u, v in uv]
        if len(xy) > 1:
            draw.line(xy, fill=(255, 0, 255), width=2)
        for p in xy:
            draw.ellipse([p[0] - 2, p[1] - 2, p[0] + 2, p[1] + 2], fill=(255, 0, 255))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_image(img, out)
    return out


def save_episode_gif(store: str | Path, episode: int, out: str | Path, *, fps: int = 10) -> Path:
    """An animated GIF of a demos-store episode: every recorded camera frame, the four cameras side
    by side, keyframes marked with a magenta border."""
    from PIL import Image, ImageDraw

    root, meta, cams, kfs = _episode_slices(store, episode)
    if cams.stop == cams.start:
        raise ValueError(f"episode {episode} has no camera frames (a failed episode keeps none)")
    keyframes = set(root["keyframe"][kfs].tolist())
    cam_frame = root["cam_frame"][cams]
    rgb = root["rgb"][cams]  # (C, V, H, W, 3)
    frames = []
    for c in range(len(rgb)):
        strip = np.concatenate(list(rgb[c]), axis=1)
        img = Image.new("RGB", (strip.shape[1], strip.shape[0] + 14), (255, 255, 255))
        img.paste(Image.fromarray(strip), (0, 14))
        draw = ImageDraw.Draw(img)
        key = int(cam_frame[c]) in keyframes
        draw.text((2, 1), f"{meta['task']}: {meta['instruction']}  frame {int(cam_frame[c])}{'  keyframe' if key else ''}",
                  fill=(0, 0, 0))
        if key:
            draw.rectangle([0, 14, strip.shape[1] - 1, strip.shape[0] + 13], outline=(255, 0, 255), width=2)
        frames.append(img.convert("P", palette=Image.ADAPTIVE))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_image(frames[0], out, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    return out
