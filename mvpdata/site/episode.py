"""An episode of a demos store as a page: a player of every camera in sync (one scrubber; play,
pause, step by frame and by keyframe), the gripper, joints and keyframe actions as plots with a
cursor at the current frame, and what the policy is given and asked at each keyframe observation:
the five virtual views the fused cloud is rendered into with the target heatmap of the next
keyframe's position on them (RVT's input and label, ops.render and ops.actions), and a 3D view of
the cloud with the keyframe path in it.

The maths (fusing, rendering, projecting) takes arrays and returns arrays; the page's data rides in
attributes that the site's script reads (no inline script), rounded to what it means: positions to
0.1 mm, joints to 0.001 rad, pixels to 0.1 px."""

from __future__ import annotations

import json

import numpy as np

from mvpdata import contract
from mvpdata.site.html import esc, plot2d, relative, scatter3d

#: the virtual views' size on the page (px): RVT renders 220 for its policy and this project's
#: policies 66-220; 96 shows the scene's parts and keeps a keyframe's picture near 60 KB
VIEW_SIZE = 96
#: camera frames per row of a camera's sprite sheet (a 128 px camera: 1,536 px wide)
SPRITE_COLUMNS = 12


def camera_pixels(world: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray) -> np.ndarray:
    """Pixel (column, row) of world points (N, 3) in a pinhole camera with intrinsics (3, 3) and
    camera-to-world extrinsics (4, 4), OpenCV axes, pixel centres at +0.5 (ops.geometry.unproject's
    convention); NaN for a point behind the camera. -> (N, 2) float."""
    w2c = np.linalg.inv(np.asarray(extrinsics, np.float64))
    cam = np.asarray(world, np.float64).reshape(-1, 3) @ w2c[:3, :3].T + w2c[:3, 3]
    z = cam[:, 2:3]
    uv = cam[:, :2] / np.where(z > 1e-6, z, np.nan) * [intrinsics[0, 0], intrinsics[1, 1]] + \
        [intrinsics[0, 2], intrinsics[1, 2]]
    return uv


def keyframe_inputs(rgb: np.ndarray, depth: np.ndarray, intrinsics: np.ndarray, extrinsics: np.ndarray,
                    target: np.ndarray, *, image_size: int = VIEW_SIZE) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What the policy sees and is asked at one observation: the cameras rgb (C, H, W, 3) uint8,
    depth (C, H, W) m, intrinsics (C, 3, 3) and extrinsics (C, 4, 4) fused into one cloud in the
    scene bounds (as policies/rvt/inputs.py does), rendered into the five virtual views, and the
    target heatmaps of the next keyframe's position target (3,) world m (RVT's label).
    -> (views (5, 10, S, S) float32, heatmaps (5, S, S) float32 each summing to about 1,
    cloud xyz (N, 3) float32 m, cloud rgb (N, 3) uint8)."""
    import torch

    from mvpdata.ops.actions import gaussian_heatmaps, heatmap_pixels, observation_cloud
    from mvpdata.ops.geometry import unproject
    from mvpdata.ops.render import render_views

    points = np.stack([unproject(depth[c], intrinsics[c], extrinsics[c]) for c in range(len(depth))])
    xyz, col = observation_cloud(rgb, points, depth, contract.CAMERA_FAR)
    views = render_views(xyz, col, image_size=image_size)
    views = views.numpy() if hasattr(views, "numpy") else np.asarray(views)
    pix = torch.from_numpy(heatmap_pixels(np.asarray(target, np.float64)[None], image_size=image_size)[0]).float()
    heat = gaussian_heatmaps(pix, image_size).numpy()
    return views.astype(np.float32), heat.astype(np.float32), xyz, col


def heat_overlay(views: np.ndarray, heat: np.ndarray, *, scale: int = 1):
    """(5, 10, S, S) views and (5, S, S) heatmaps -> a PIL image: a row of each view's rgb, and
    below it the same with the heatmap over it in magenta (its peak opaque), the views' names on top."""
    from PIL import Image, ImageDraw

    v, _, s, _ = views.shape
    pad, top = 3, 12
    cw = s * scale
    im = Image.new("RGB", (v * (cw + pad) + pad, 2 * (cw + top) + pad), (255, 255, 255))
    draw = ImageDraw.Draw(im)
    for i in range(v):
        rgb = np.clip(views[i, contract.CH_RGB].transpose(1, 2, 0) * 255, 0, 255)
        h = heat[i] / max(float(heat[i].max()), 1e-12)
        over = rgb * (1 - h[..., None]) + np.array([255.0, 0.0, 255.0]) * h[..., None]
        x = pad + i * (cw + pad)
        for r, tile in enumerate((rgb, over)):
            y = r * (cw + top) + top
            im.paste(Image.fromarray(tile.round().astype(np.uint8)).resize((cw, cw), Image.NEAREST), (x, y))
            draw.text((x, y - 11), f"{contract.VIEWS[i]}" + (" target" if r else ""), fill=(0, 0, 0))
    return im


def _sprite(frames: np.ndarray, columns: int = SPRITE_COLUMNS):
    """(N, H, W, 3) uint8 frames -> one PIL image, `columns` a row, in order."""
    from PIL import Image

    n, h, w, _ = frames.shape
    cols = max(1, min(columns, n))
    rows = -(-n // cols)
    sheet = Image.new("RGB", (cols * w, rows * h), (255, 255, 255))
    for i in range(n):
        sheet.paste(Image.fromarray(frames[i]), ((i % cols) * w, (i // cols) * h))
    return sheet


def _r(a, digits: int) -> list:
    """An array as a JSON list, rounded; NaN as null."""
    a = np.round(np.asarray(a, np.float64), digits)
    return [None if not np.isfinite(x) else float(x) for x in a.reshape(-1)] if a.ndim <= 1 else \
        [_r(x, digits) for x in a]


def episode_body(root, meta: dict, episode: int, site, rel: str, stem: str) -> str:
    """The body of episode `episode`'s page (rel, relative to the site) of the demos store whose
    zarr group is root: its pictures written through site under img/<stem>/episode-<episode>-*.
    -> HTML."""
    e = episode
    f0 = int(root["episode_ends"][e - 1]) if e else 0
    f1 = int(root["episode_ends"][e])
    c0 = int(root["cam_ends"][e - 1]) if e else 0
    c1 = int(root["cam_ends"][e])
    k0 = int(root["keyframe_ends"][e - 1]) if e else 0
    k1 = int(root["keyframe_ends"][e])
    names = list(root.attrs["cameras"])
    joints = np.asarray(root["joints"][f0:f1])
    grip_open = np.asarray(root["gripper_open"][f0:f1]).astype(np.float64)
    grip_pos = np.asarray(root["gripper_pos"][f0:f1])
    kf = np.asarray(root["keyframe"][k0:k1]) - f0
    act = np.asarray(root["action"][k0:k1])
    cam_frame = np.asarray(root["cam_frame"][c0:c1]) - f0
    n_frames = f1 - f0
    desc = "".join(f"<li>{esc(d)}</li>" for d in meta.get("descriptions", []))
    head = (f"<p>variation {esc(meta.get('variation'))}, seed {esc(meta.get('seed'))}, split {esc(meta.get('split'))}, "
            f"{'<b>success</b>' if meta.get('success') else '<b>failed</b>: ' + esc(meta.get('reason', ''))}, "
            f"{esc(meta.get('retries', 0))} retries; {n_frames} frames, {len(cam_frame)} of them with cameras, "
            f"{len(kf)} keyframes.</p>"
            f"<p>Instruction: <b>{esc(meta.get('instruction'))}</b>. Its variation's phrasings:</p><ul>{desc}</ul>")
    if c1 == c0:
        return head + "<p class=muted>This episode kept no camera frames (a failed episode keeps none).</p>"
    rgb = np.asarray(root["rgb"][c0:c1])  # (C, V, H, W, 3)
    intr = np.asarray(root["intrinsics"][c0:c1])
    extr = np.asarray(root["extrinsics"][c0:c1])
    size = int(rgb.shape[2])
    cams = []
    for v, name in enumerate(names):
        src = site.image(f"img/{stem}/episode-{e}-{v}-{name}.png", _sprite(rgb[:, v]))
        # where the gripper is now (cyan) and where the next keyframe puts it (magenta), per camera frame
        nxt = np.minimum(np.searchsorted(kf, cam_frame, side="right"), len(kf) - 1) if len(kf) else None
        now = np.stack([camera_pixels(grip_pos[cam_frame[c]][None], intr[c, v], extr[c, v])[0] for c in range(len(cam_frame))])
        goal = (np.stack([camera_pixels(act[nxt[c], :3][None], intr[c, v], extr[c, v])[0]
                          for c in range(len(cam_frame))]) if nxt is not None else np.full_like(now, np.nan))
        cams.append({"name": name, "src": relative(src, rel), "cols": min(SPRITE_COLUMNS, len(cam_frame)), "size": size,
                     "gripper": _r(now, 1), "target": _r(goal, 1)})
    # the policy's view at each keyframe observation: frame 0 and every keyframe but the last, each
    # paired with the next keyframe's action (store.demos.DemosDataset's samples)
    depth = np.asarray(root["depth"][c0:c1])
    obs, obs_pics = [], []
    cloud = None
    for c in range(len(cam_frame)):
        f = int(cam_frame[c])
        if f != 0 and f not in set(kf[:-1].tolist()):
            continue
        nxt = int(np.searchsorted(kf, f, side="right"))
        if nxt >= len(kf):
            continue
        views, heat, xyz, col = keyframe_inputs(rgb[c], depth[c], intr[c], extr[c], act[nxt, :3])
        if cloud is None:
            cloud = (xyz, col)
        pic = site.image(f"img/{stem}/episode-{e}-policy-{len(obs)}.png", heat_overlay(views, heat, scale=2))
        obs.append({"frame": f, "keyframe": nxt, "src": relative(pic, rel)})
        a = act[nxt]
        obs_pics.append(f"frame {f} &rarr; keyframe {nxt + 1} (frame {int(kf[nxt])}): position "
                        f"({', '.join(f'{x * 100:.1f}' for x in a[:3])}) cm, gripper {'open' if a[7] > 0.5 else 'closed'}")
    frames_x = list(range(n_frames))
    kf_shapes = [{"type": "line", "x0": int(k), "x1": int(k), "yref": "paper", "y0": 0, "y1": 1,
                  "line": {"color": "#ccc", "width": 1}} for k in kf]
    plots = [
        ("gripper", [{"x": frames_x, "y": _r(grip_open, 0), "name": "open", "mode": "lines", "line": {"color": "#000"}}]
         + [{"x": frames_x, "y": _r(joints[:, 7 + j], 4), "name": f"finger {j + 1} (m)", "mode": "lines"}
            for j in range(max(0, joints.shape[1] - 7))], "gripper open (0/1), fingers"),
        ("joints", [{"x": frames_x, "y": _r(joints[:, j], 3), "name": f"joint {j + 1}", "mode": "lines"}
                    for j in range(min(7, joints.shape[1]))], "arm joints (rad)"),
        ("position", [{"x": frames_x, "y": _r(grip_pos[:, k], 4), "name": f"gripper {'xyz'[k]}", "mode": "lines",
                       "line": {"color": c}} for k, c in zip(range(3), ("#d62728", "#2ca02c", "#1f77b4"))]
         + [{"x": kf.tolist(), "y": _r(act[:, k], 4), "name": f"keyframe {'xyz'[k]}", "mode": "markers",
             "marker": {"color": c, "size": 7}} for k, c in zip(range(3), ("#d62728", "#2ca02c", "#1f77b4"))],
         "gripper position and keyframe actions (m)"),
    ]
    plot_divs = "".join(plot2d(f"ep{e}-{key}", traces, title, shapes=kf_shapes, x_title="frame", cursor=True) for key, traces, title in plots)
    data = {"frames": n_frames, "cam_frame": cam_frame.tolist(), "keyframes": kf.tolist(), "cams": cams,
            "observations": obs, "plots": [f"ep{e}-{key}" for key, _, _ in plots],
            "gripper_cm": _r(grip_pos * 100, 1), "open": [int(x > 0.5) for x in grip_open]}
    player = (f'<div class="player" id="player-{e}" data-frame="0" '
              f'data-episode="{esc(json.dumps(data, separators=(",", ":"), sort_keys=True))}">'
              '<div class="controls"><button data-act="key-" title="previous keyframe">&laquo; keyframe</button>'
              '<button data-act="prev" title="previous frame (left arrow)">&#x25C0; frame</button>'
              '<button data-act="play" title="play or pause (space)">play</button>'
              '<button data-act="next" title="next frame (right arrow)">frame &#x25B6;</button>'
              '<button data-act="key+" title="next keyframe">keyframe &raquo;</button>'
              f'<input type="range" class="scrub" min="0" max="{n_frames - 1}" value="0" step="1" aria-label="frame">'
              '<span class="readout"></span></div>'
              '<div class="cams">' + "".join(
                  f'<figure><canvas width="{size}" height="{size}" data-cam="{v}"></canvas>'
                  f'<figcaption>{esc(n)}</figcaption></figure>' for v, n in enumerate(names))
              + '</div><p class="muted">The camera frame shown is the last one recorded at or before the current '
              'frame. Cyan: the gripper now; magenta: where the next keyframe puts it.</p>'
              + (f'<h3>What the policy sees and is asked</h3><p class="muted">At the observation before each keyframe '
                 f'(frame 0 and every keyframe but the last): the four cameras fused into one cloud in the scene bounds, '
                 f'rendered into RVT\'s five virtual views ({VIEW_SIZE} px; top), and the target heatmap of the next '
                 f'keyframe\'s position over them (bottom): RVT\'s input and its translation label.</p>'
                 '<figure><img class="policy-view" alt="the virtual views at the current observation" '
                 f'src="{esc(obs[0]["src"])}"><figcaption class="policy-caption"></figcaption></figure>' if obs else "")
              + f'<div class="plots">{plot_divs}</div></div>')
    captions = "".join(f"<li>{c}</li>" for c in obs_pics)
    scene = ""
    if cloud is not None:
        extra = [{"type": "scatter3d", "mode": "lines+markers", "name": "keyframes",
                  "x": _r(act[:, 0], 4), "y": _r(act[:, 1], 4), "z": _r(act[:, 2], 4),
                  "marker": {"size": 5, "color": "#ff00ff"}, "line": {"color": "#ff00ff", "width": 4},
                  "text": [f"keyframe {i + 1}" for i in range(len(act))], "hoverinfo": "text"},
                 {"type": "scatter3d", "mode": "lines", "name": "gripper", "x": _r(grip_pos[:, 0], 4),
                  "y": _r(grip_pos[:, 1], 4), "z": _r(grip_pos[:, 2], 4), "hoverinfo": "none",
                  "line": {"color": "#00bcd4", "width": 3}}]
        scene = ("<h3>The scene in 3D</h3><p class=muted>The fused cloud at frame 0 (3,000 of its points), the gripper's "
                 "path (cyan) and the keyframe actions (magenta). Drag to turn.</p>"
                 + scatter3d(f"scene-{e}", cloud[0], cloud[1], most=3000, seed=e, extra=extra))
    return head + player + (f"<ul class=muted>{captions}</ul>" if captions else "") + scene
