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
from mvpdata.site.html import esc, plot2d, relative, scatter3d, slug, tidy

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


def heat_overlay(rgb: np.ndarray, heat: np.ndarray, *, scale: int = 1, label: str = "target"):
    """Five virtual views' rgb (5, S, S, 3) uint8 and heatmaps (5, S, S) -> a PIL image: a row of
    each view's rgb, and below it the same with the heatmap over it in magenta (its peak opaque),
    the views' names on top."""
    from PIL import Image, ImageDraw

    v, s = rgb.shape[:2]
    pad, top = 3, 12
    cw = s * scale
    im = Image.new("RGB", (v * (cw + pad) + pad, 2 * (cw + top) + pad), (255, 255, 255))
    draw = ImageDraw.Draw(im)
    for i in range(v):
        base = rgb[i].astype(np.float64)
        h = np.asarray(heat[i], np.float64)
        h = h / max(float(h.max()), 1e-12)
        over = base * (1 - h[..., None]) + np.array([255.0, 0.0, 255.0]) * h[..., None]
        x = pad + i * (cw + pad)
        for r, tile in enumerate((base, over)):
            y = r * (cw + top) + top
            im.paste(Image.fromarray(tile.round().astype(np.uint8)).resize((cw, cw), Image.NEAREST), (x, y))
            draw.text((x, y - 11), f"{contract.VIEWS[i]}" + (f" {label}" if r else ""), fill=(0, 0, 0))
    return im


def views_rgb(views: np.ndarray) -> np.ndarray:
    """(5, 10, S, S) float views -> their rgb (5, S, S, 3) uint8."""
    return np.clip(views[:, contract.CH_RGB].transpose(0, 2, 3, 1) * 255, 0, 255).round().astype(np.uint8)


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


def player_html(pid: str, data: dict, names: list[str], size: int, plots: str, *, cams_note: str,
                policy_note: str | None, frame_word: str = "frame", key_word: str = "keyframe") -> str:
    """The player (the site's script drives it from data, written into an attribute): controls,
    a canvas a camera, the policy's picture of the current moment (policy_note: what it shows;
    None: none) and the plots (their divs)."""
    obs = data.get("observations") or []
    return (f'<div class="player" id="{esc(pid)}" data-frame="0" '
            f'data-episode="{esc(json.dumps(data, separators=(",", ":"), sort_keys=True))}">'
            f'<div class="controls"><button data-act="key-" title="previous {key_word}">&laquo; {key_word}</button>'
            f'<button data-act="prev" title="previous {frame_word} (left arrow)">&#x25C0; {frame_word}</button>'
            '<button data-act="play" title="play or pause (space)">play</button>'
            f'<button data-act="next" title="next {frame_word} (right arrow)">{frame_word} &#x25B6;</button>'
            f'<button data-act="key+" title="next {key_word}">{key_word} &raquo;</button>'
            f'<input type="range" class="scrub" min="0" max="{data["frames"] - 1}" value="0" step="1" '
            f'aria-label="{frame_word}"><span class="readout"></span></div>'
            '<div class="cams">' + "".join(
                f'<figure><canvas width="{size}" height="{size}" data-cam="{v}"></canvas>'
                f'<figcaption>{esc(n)}</figcaption></figure>' for v, n in enumerate(names))
            + f'</div><p class="muted">{esc(cams_note)}</p>'
            + (f'<h3>What the policy sees and is asked</h3><p class="muted">{esc(policy_note)}</p>'
               '<figure><img class="policy-view" alt="the virtual views at the current moment" '
               f'src="{esc(obs[0]["src"])}"><figcaption class="policy-caption"></figcaption></figure>'
               if policy_note and obs else "")
            + f'<div class="plots">{plots}</div></div>')


def path_traces(targets: np.ndarray, gripper: np.ndarray, name: str, labels: list[str]) -> list[dict]:
    """Two plotly 3D traces drawn with a scene's cloud: the action targets (N, 3) m as magenta points
    on a line, each labelled on hover, and the gripper's path (T, 3) m in cyan."""
    return [{"type": "scatter3d", "mode": "lines+markers", "name": name, "x": _r(targets[:, 0], 4),
             "y": _r(targets[:, 1], 4), "z": _r(targets[:, 2], 4), "marker": {"size": 5, "color": "#ff00ff"},
             "line": {"color": "#ff00ff", "width": 4}, "text": labels, "hoverinfo": "text"},
            {"type": "scatter3d", "mode": "lines", "name": "gripper", "x": _r(gripper[:, 0], 4),
             "y": _r(gripper[:, 1], 4), "z": _r(gripper[:, 2], 4), "hoverinfo": "none",
             "line": {"color": "#00bcd4", "width": 3}}]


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
    axis_end = approach_points(act[:, :3], act[:, 3:7]) if len(act) else np.zeros((0, 3))
    cams = []
    for v, name in enumerate(names):
        src = site.image(f"img/{stem}/episode-{e}-{v}-{slug(name)}.png", _sprite(rgb[:, v]))
        # where the gripper is now (cyan) and where the next keyframe puts it (magenta), per camera frame
        nxt = np.minimum(np.searchsorted(kf, cam_frame, side="right"), len(kf) - 1) if len(kf) else None
        now = np.stack([camera_pixels(grip_pos[cam_frame[c]][None], intr[c, v], extr[c, v])[0] for c in range(len(cam_frame))])
        goal = (np.stack([camera_pixels(act[nxt[c], :3][None], intr[c, v], extr[c, v])[0]
                          for c in range(len(cam_frame))]) if nxt is not None else np.full_like(now, np.nan))
        tip = (np.stack([camera_pixels(axis_end[nxt[c]][None], intr[c, v], extr[c, v])[0]
                         for c in range(len(cam_frame))]) if nxt is not None else np.full_like(now, np.nan))
        cams.append({"name": name, "src": relative(src, rel), "cols": min(SPRITE_COLUMNS, len(cam_frame)), "size": size,
                     "gripper": _r(now, 1), "target": _r(goal, 1), "axis": _r(tip, 1)})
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
        pic = site.image(f"img/{stem}/episode-{e}-policy-{len(obs)}.png", heat_overlay(views_rgb(views), heat, scale=2))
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
    player = player_html(f"player-{e}", data, names, size, plot_divs, cams_note=(
        "The camera frame shown is the last one recorded at or before the current frame. Cyan: the gripper now; "
        "magenta: where the next keyframe puts it."), policy_note=(
        "At the observation before each keyframe (frame 0 and every keyframe but the last): the four cameras fused "
        "into one cloud in the scene bounds, rendered into RVT's five virtual views "
        f"({VIEW_SIZE} px; top), and the target heatmap of the next keyframe's position over them (bottom): RVT's "
        "input and its translation label.") if obs else None)
    captions = "".join(f"<li>{c}</li>" for c in obs_pics)
    scene = ""
    if cloud is not None:
        extra = path_traces(act[:, :3], grip_pos, "keyframes", [f"keyframe {i + 1}" for i in range(len(act))])
        scene = ("<h3>The scene in 3D</h3><p class=muted>The fused cloud at frame 0 (3,000 of its points), the gripper's "
                 "path (cyan) and the keyframe actions (magenta). Drag to turn.</p>"
                 + scatter3d(f"scene-{e}", cloud[0], cloud[1], most=3000, seed=e, extra=extra))
    return head + player + (f"<ul class=muted>{captions}</ul>" if captions else "") + scene


#: how far the drawn approach axis reaches from a target position (m): about the fingers' length
AXIS = 0.06


def _per_pose(quat: np.ndarray, width: int, f) -> np.ndarray:
    """f(rotations, ok) of the finite, nonzero quaternions (N, 4) xyzw, NaN (N, width) elsewhere: a
    zero or broken quaternion has no rotation and is drawn as a gap."""
    from scipy.spatial.transform import Rotation

    q = np.asarray(quat, np.float64).reshape(-1, 4)
    n = np.linalg.norm(q, axis=1)
    ok = np.isfinite(n) & (n > 1e-8)
    out = np.full((len(q), width), np.nan)
    if ok.any():
        out[ok] = f(Rotation.from_quat(q[ok] / n[ok, None]), ok)
    return out


def approach_points(pos: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """(N, 3) positions and (N, 4) quaternions xyzw -> (N, 3) points AXIS metres along each pose's
    approach axis (the gripper frame's z, the way the fingers point); NaN for a zero quaternion."""
    pos = np.asarray(pos, np.float64).reshape(-1, 3)
    return _per_pose(quat, 3, lambda r, ok: pos[ok] + r.apply([0, 0, AXIS]))


def _euler_deg(quat: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions xyzw -> (N, 3) xyz Euler angles in degrees (RVT's rotation bins' angles)."""
    return _per_pose(quat, 3, lambda r, ok: r.as_euler("xyz", degrees=True))


def rollout_body(z: dict, name: str, site, rel: str, stem: str) -> str:
    """The body of the page of one saved rollout (eval --save-frames: the arrays of its .npz, as
    stages/eval.py save_rollout_record writes them; name: the file's stem): the instruction; a
    player of every camera over the steps, the gripper (cyan) and the policy's predicted position
    (magenta) drawn into each; what the policy saw and said at each step, its five virtual views
    and its translation heatmaps over them; the predicted position, rotation and gripper by step.
    Pictures under img/<stem>/rollout-<name>-*. -> HTML."""
    meta = json.loads(bytes(np.asarray(z["meta"], np.uint8)).decode("utf-8"))
    if not isinstance(meta, dict):
        raise ValueError(f"{name}.npz: meta must be a JSON object")
    rgb = np.asarray(z["rgb"])
    if rgb.ndim != 5 or rgb.dtype != np.uint8:
        raise ValueError(f"{name}.npz: rgb must be (T, cameras, H, W, 3) uint8, not {rgb.shape} {rgb.dtype}")
    t, n_cams, size = rgb.shape[0], rgb.shape[1], rgb.shape[2]
    intr, extr = np.asarray(z["intrinsics"], np.float64), np.asarray(z["extrinsics"], np.float64)
    grip = np.asarray(z["gripper"], np.float64)
    act = np.asarray(z["actions"], np.float64).reshape(-1, 9)
    names = [str(c) for c in meta.get("cameras", [])][:n_cams] or [f"camera {i}" for i in range(n_cams)]
    sname = slug(name)
    axis_end = approach_points(act[:, :3], act[:, 3:7]) if len(act) else np.zeros((0, 3))
    cams = []
    for v, cam in enumerate(names):
        src = site.image(f"img/{stem}/rollout-{sname}-{v}.png", _sprite(rgb[:, v]))
        now = np.stack([camera_pixels(grip[i][None], intr[i, v], extr[i, v])[0] for i in range(t)])
        goal = np.stack([camera_pixels(act[i, :3][None], intr[i, v], extr[i, v])[0] if i < len(act)
                         else np.full(2, np.nan) for i in range(t)])
        tip = np.stack([camera_pixels(axis_end[i][None], intr[i, v], extr[i, v])[0] if i < len(act)
                        else np.full(2, np.nan) for i in range(t)])
        cams.append({"name": cam, "src": relative(src, rel), "cols": min(SPRITE_COLUMNS, t), "size": size,
                     "gripper": _r(now, 1), "target": _r(goal, 1), "axis": _r(tip, 1)})
    euler = _euler_deg(act[:, 3:7]) if len(act) else np.zeros((0, 3))
    notes = [f"next action ({', '.join(f'{x * 100:.1f}' for x in act[i, :3])}) cm, rotation "
             f"({', '.join(f'{x:.0f}' for x in euler[i])}) deg, {'open' if act[i, 7] > 0.5 else 'close'}"
             f"{', ignoring collisions' if act[i, 8] > 0.5 else ''}" if i < len(act) else "the end" for i in range(t)]
    obs = []
    if "views" in z and "heatmaps" in z:
        views, heat = np.asarray(z["views"]), np.asarray(z["heatmaps"], np.float32)
        for i in range(min(len(views), len(act))):
            pic = site.image(f"img/{stem}/rollout-{sname}-policy-{i}.png",
                             heat_overlay(views[i].transpose(0, 2, 3, 1), heat[i], scale=2, label="predicted"))
            obs.append({"frame": i, "keyframe": i, "src": relative(pic, rel),
                        "caption": f"step {i}: the policy's virtual views and its heatmaps; {notes[i]}"})
    steps = list(range(t))
    plots = [
        ("position", [{"x": steps, "y": _r(grip[:, k], 4), "name": f"gripper {'xyz'[k]}", "mode": "lines",
                       "line": {"color": c}} for k, c in zip(range(3), ("#d62728", "#2ca02c", "#1f77b4"))]
         + [{"x": list(range(len(act))), "y": _r(act[:, k], 4), "name": f"action {'xyz'[k]}", "mode": "markers",
             "marker": {"color": c, "size": 8, "symbol": "x"}} for k, c in zip(range(3), ("#d62728", "#2ca02c", "#1f77b4"))],
         "gripper position and each action's position (m)"),
        ("rotation", [{"x": list(range(len(act))), "y": _r(euler[:, k], 1), "name": f"{'xyz'[k]} (deg)",
                       "mode": "lines+markers"} for k in range(3)], "each action's rotation (xyz Euler, degrees)"),
        ("gripper", [{"x": list(range(len(act))), "y": _r(act[:, 7], 0), "name": "open", "mode": "lines+markers",
                      "line": {"color": "#000"}},
                     {"x": list(range(len(act))), "y": _r(act[:, 8], 0), "name": "ignore collisions",
                      "mode": "lines+markers", "line": {"color": "#999", "dash": "dot"}}],
         "each action's gripper open and ignore collisions (0/1)"),
    ]
    pid = f"ro-{sname}"
    divs = "".join(plot2d(f"{pid}-{key}", traces, title, x_title="step", cursor=True) for key, traces, title in plots)
    data = {"frames": t, "cam_frame": steps, "keyframes": list(range(1, t)), "cams": cams, "observations": obs,
            "plots": [f"{pid}-{key}" for key, _, _ in plots], "gripper_cm": _r(grip * 100, 1),
            "notes": notes, "words": {"frame": "step", "key": "step"}}
    outcome = "<b>success</b>" if meta.get("success") else "<b>failed</b>" + (f": {esc(tidy(meta['error']))}" if meta.get("error") else "")
    head = (f"<p>{esc(meta.get('task'))}, variation {esc(meta.get('variation'))}, seed {esc(meta.get('seed'))}, split "
            f"{esc(meta.get('split'))}"
            + (f", under COLOSSEUM's <b>{esc(meta['perturb'])}</b>" if meta.get("perturb") else ", unperturbed")
            + f": {outcome} in {esc(meta.get('steps'))} steps.</p>"
            f"<p>Actor: {esc(meta.get('actor', 'policy'))}. Instruction (what it was told): "
            f"<b>{esc(meta.get('instruction'))}</b></p>")
    actor = str(meta.get("actor", "policy"))
    player = player_html(pid, data, names, size, divs, frame_word="step", key_word="step", cams_note=(
        f"Each step's observation, and the end. Cyan: the gripper now; magenta: the position the {actor} chose "
        "from this observation (where the next action sends the gripper), its line the way the fingers point."),
        policy_note=("At each step: the four cameras fused into one cloud, rendered into RVT's five virtual views "
                     "(top) as the policy saw them, and its translation heatmaps over them (bottom; the softmax of "
                     "each view)." if obs else None))
    scene = ""
    if "depth" in z and len(act):  # the cloud the actor saw first, and where its actions sent the gripper
        from mvpdata.ops.actions import observation_cloud
        from mvpdata.ops.geometry import unproject

        depth = np.asarray(z["depth"][0], np.float32)
        points = np.stack([unproject(depth[c], intr[0, c], extr[0, c]) for c in range(n_cams)])
        xyz, col = observation_cloud(rgb[0], points, depth, contract.CAMERA_FAR)
        if len(xyz):
            extra = path_traces(act[:, :3], grip, f"{actor}'s actions", [f"step {i}" for i in range(len(act))])
            scene = ("<h3>The scene in 3D</h3><p class=muted>The cloud fused from the four cameras at step 0 (3,000 "
                     f"of its points), the gripper's path (cyan) and the {esc(actor)}'s action positions (magenta). "
                     "Drag to turn.</p>" + scatter3d(f"scene-{sname}", xyz, col, most=3000, seed=0, extra=extra))
    return head + player + scene
