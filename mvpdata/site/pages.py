"""One page builder per kind of store mvpdata makes: point, views and demos stores (the pages of
training runs, evaluations and studies are in site.result_pages), and the helpers both share.
Each reads its input (never writes it), writes its pictures through the SiteWriter and returns
the page's body; `sample` bounds how many items get pictures, so that a page stays light
whatever the size of the store (docs/browse.md)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mvpdata import contract
from mvpdata.core.outputs import check_input
from mvpdata.site.html import (
    SiteWriter,
    esc,
    img,
    link,
    pairs,
    relative,
    scatter3d,
    table,
)


@dataclass
class Page:
    """A page of the site: where it is (relative to the site), its title, kind, a line for the
    index and its body (HTML)."""

    rel: str
    title: str
    kind: str
    summary: str
    body: str
    plotly: bool = False


def read_json(path: Path, want: type, what: str):
    """A JSON file read through no link and no FIFO (core.files.read_plain), checked to be a
    `want` (dict or list): ValueError naming the file and what it expected otherwise."""
    from mvpdata.core.files import read_plain

    try:
        value = json.loads(read_plain(path).decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not JSON ({str(exc)[:120]})") from None
    if not isinstance(value, want):
        raise ValueError(f"{path}: {what} must be a JSON {'object' if want is dict else 'list'}, "
                         f"not {type(value).__name__}")
    return value


def objects(values, where: str) -> list[dict]:
    """values, which must be a JSON list of objects (a manifest's items, eval's episodes)."""
    if not isinstance(values, list) or not all(isinstance(v, dict) for v in values):
        bad = type(values).__name__ if not isinstance(values, list) else \
            type(next(v for v in values if not isinstance(v, dict))).__name__
        raise ValueError(f"{where} must be a list of JSON objects (found a {bad})")
    return values


def _items(man: dict | None, path: Path, columns: list[str]) -> list[dict]:
    """A store's per-item records, only these keys: from its items.parquet (read by column and
    checked against the manifest's sha256), or from a manifest that holds them as a list."""
    from mvpdata.core.manifest import manifest_records

    if man is not None and isinstance(man.get("items"), dict):
        return manifest_records(man, path, "items", columns=columns)
    return objects((man or {}).get("items", []), f"{path}/manifest.json: items")


def read_npz(path: Path) -> dict:
    """A rollout record's arrays (eval --save-frames), read through no link and no FIFO, no pickles:
    ValueError naming the file where it is not an .npz of arrays."""
    import io

    from mvpdata.core.files import read_plain

    try:
        with np.load(io.BytesIO(read_plain(path)), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as exc:
        raise ValueError(f"{path}: not a rollout record ({str(exc)[:120]})") from None


def is_number(v) -> bool:
    """v is a finite JSON number (not a bool)."""
    import math

    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def manifest_of(path: Path) -> dict | None:
    f = Path(path) / contract.MANIFEST_NAME
    return read_json(f, dict, "a manifest") if f.is_file() else None


def manifest_section(man: dict | None) -> str:
    if man is None:
        return "<p class=muted>no manifest.json</p>"
    keep = {k: man.get(k) for k in ("stage", "mvpdata_version", "git_commit", "command", "seed", "source")
            if man.get(k) is not None}
    out = "<h2>Manifest</h2>" + pairs(keep)
    if isinstance(man.get("params"), dict) and man["params"]:
        out += "<h2>Settings</h2>" + pairs(man["params"])
    if isinstance(man.get("summary"), dict) and man["summary"]:
        summ = {k: v for k, v in man["summary"].items() if k != "table"}
        if summ:
            out += "<h2>Summary</h2>" + pairs(summ)
    return out


#: The most rows a page's table lists (an item, an episode, a failure each): a table of Objaverse's
#: 800K objects would be some 80 MB of HTML, so past this a page lists the first rows and says
#: where the rest are (the input's manifest.json, which holds them all).
TABLE_ROWS = 2000


def capped_table(headers: list[str], rows: list[list], classes: list[str] | None = None, *, what: str) -> str:
    """table() of at most TABLE_ROWS rows, followed by a line naming how many were left out."""
    if len(rows) <= TABLE_ROWS:
        return table(headers, rows, classes=classes)
    out = table(headers, rows[:TABLE_ROWS], classes=classes[:TABLE_ROWS] if classes else None)
    return out + (f"<p class=muted>the first {TABLE_ROWS} of {len(rows)} {esc(what)}; every one is in the input's "
                  "manifest.json</p>")


def _failures(items: list[dict]) -> str:
    bad = [it for it in items if it.get("status") not in (None, "ok")]
    if not bad:
        return "<p>No failures.</p>"
    return f"<h2>Failures ({len(bad)})</h2>" + capped_table(
        ["uid", "status", "reason"], [[it.get("uid"), it.get("status"), it.get("reason") or it.get("error")] for it in bad],
        ["failed"] * len(bad), what="failures")


def _rgb_image(chw: np.ndarray) -> np.ndarray:
    """(3, H, W) in [0, 1] -> (H, W, 3) uint8."""
    return np.clip(np.asarray(chw).transpose(1, 2, 0) * 255, 0, 255).round().astype(np.uint8)


def _colour_map(chw: np.ndarray, filled: np.ndarray) -> np.ndarray:
    """(3, H, W) values -> (H, W, 3) uint8, each channel stretched over its filled pixels."""
    out = np.zeros(chw.shape[1:] + (3,), np.uint8)
    for c in range(3):
        v = chw[c][filled]
        if v.size:
            lo, hi = float(v.min()), float(v.max())
            out[..., c][filled] = np.clip(255 * (v - lo) / max(hi - lo, 1e-6), 0, 255).round().astype(np.uint8)
    return out


def channel_grid(views: np.ndarray, names, *, scale: int = 1):
    """(V, 10, H, W) views -> a PIL image: one column per view, rows rgb, depth (near bright), the
    composited cube xyz (channels 0-2 as colours) and the pixel-location channels (7-9)."""
    from PIL import Image, ImageDraw

    from mvpdata.ops.pictures import depth_grey

    v, _, h, w = views.shape
    pad, top = 4, 14
    labels = ("rgb", "depth", "xyz", "location")
    cw, ch = w * scale, h * scale
    im = Image.new("RGB", (v * (cw + pad) + pad, len(labels) * (ch + top) + pad), (255, 255, 255))
    draw = ImageDraw.Draw(im)
    for i in range(v):
        filled = views[i, contract.CH_DEPTH] > contract.EMPTY_DEPTH
        dep = depth_grey(views[i, contract.CH_DEPTH])
        tiles = [_rgb_image(views[i, contract.CH_RGB]), np.repeat(dep[:, :, None], 3, axis=2),
                 _colour_map(views[i, contract.CH_XYZ], filled), _colour_map(views[i, contract.CH_LOC], np.ones_like(filled))]
        x = pad + i * (cw + pad)
        for r, (label, tile) in enumerate(zip(labels, tiles)):
            y = r * (ch + top) + top
            im.paste(Image.fromarray(tile).resize((cw, ch), Image.NEAREST), (x, y))
            draw.text((x, y - 12), f"{names[i]} {label}", fill=(0, 0, 0))
    return im


def points_page(path: Path, site: SiteWriter, rel: str, sample: int) -> Page:
    """A point store: the manifest's summary, every item in a sortable table (uid, status,
    points, licence, source), the failures with their reasons, and for the first `sample`
    objects five rendered views and an interactive 3D view of the coloured points."""
    from mvpdata.ops.render import render_views
    from mvpdata.store.points import open_points

    man = manifest_of(path)
    check_input(path, "point store")  # a deleted chunk would show as an all-zero cloud
    items = _items(man, path, ["uid", "status", "n_points", "points", "license", "source", "path", "reason"])
    store = open_points(path)
    licences: dict[str, int] = {}
    for it in items:
        licences[str(it.get("license"))] = licences.get(str(it.get("license")), 0) + 1
    body = [f"<p>{len(store)} objects stored, {len(items)} in the manifest. Licences: "
            + ", ".join(f"{esc(k)} ({v})" for k, v in sorted(licences.items())) + ".</p>"]
    shown, anchors = [], {}
    stem = Path(rel).stem
    for i in range(min(sample, len(store))):
        uid, xyz, rgb = store[i]
        views = render_views(xyz, rgb, image_size=96)
        views = views.numpy() if hasattr(views, "numpy") else views
        pic = site.image(f"img/{stem}/object-{i}.png", channel_grid(views[0] if views.ndim == 5 else views, contract.VIEWS))
        anchors[str(uid)] = f"obj-{i}"
        shown.append(f"<h3 id=obj-{i}>{esc(uid)}</h3>" + img(relative(pic, rel), f"{uid}: the five views",
                     caption=f"{uid}: the five views (rgb, depth, xyz, location)")
                     + scatter3d(f"points-{i}", np.asarray(xyz), np.asarray(rgb), seed=i))
    rows, classes = [], []
    for it in items:  # a row of an object shown above links to it; the others are in the store by uid
        at = anchors.get(str(it.get("uid")))
        rows.append([("html", f'<a href="#{at}">shown</a>') if at else "", it.get("uid"), it.get("status"),
                     it.get("n_points", it.get("points")), it.get("license"), it.get("source") or it.get("path")])
        classes.append("failed" if it.get("status") not in (None, "ok") else "")
    body.append(f"<h2>The first {len(shown)} objects</h2><p class=muted><code>--sample {sample}</code>: the first "
                "objects of the store are drawn here; every other is listed below by its uid "
                f"(<code>open_points(&quot;{esc(path)}&quot;)</code>).</p>" + "".join(shown))
    body.append(_failures(items))
    body.append("<h2>Items</h2>" + capped_table(["view", "uid", "status", "points", "licence", "source"], rows, classes,
                                                 what="items"))
    body.append(manifest_section(man))
    ok = sum(it.get("status") == "ok" for it in items)
    return Page(rel, f"point store {path.name}", "point store", f"{len(store)} objects ({ok} ok of {len(items)})",
                "".join(body), plotly=bool(shown))


def views_page(path: Path, site: SiteWriter, rel: str, sample: int) -> Page:
    """A views store: per sample of the first `sample`, the five views' ten channels as a grid and
    the augmentation each object was rendered with (yaw, scale, translation)."""
    import zarr

    from mvpdata.store.views import open_views

    man = manifest_of(path)
    check_input(path, "views store")
    ds = open_views(path)
    root = zarr.open_group(str(path), mode="r")
    stem = Path(rel).stem
    parts = [f"<p>{len(ds)} samples of {len(ds.views)} views ({esc(', '.join(map(str, ds.views)))}).</p>"]
    for i in range(min(sample, len(ds))):
        item = ds[i]
        views = item["views"].numpy()
        pic = site.image(f"img/{stem}/sample-{i}.png", channel_grid(views, ds.views, scale=1 if views.shape[-1] >= 96 else 2))
        j = int(item["index"])
        aug = np.asarray(root["aug"][j]) if "aug" in root else None
        members = np.asarray(root["members"][j]) if "members" in root else None
        rows = []
        if aug is not None:
            for m, a in enumerate(aug):
                if members is not None and members[m] < 0:
                    continue
                rows.append([int(members[m]) if members is not None else m, float(np.degrees(a[0])), float(a[1]),
                             float(a[2]), float(a[3]), float(a[4])])
        parts.append(f"<h3>sample {i}: {esc(item['uid'])} (render {esc(item['render'])})</h3>"
                     + img(relative(pic, rel), f"sample {i}", caption=f"{item['uid']}: rgb, depth, xyz and location "
                           "channels of each view")
                     + table(["point-store index", "yaw (deg)", "scale", "x (m)", "y (m)", "z (m)"], rows, sortable=False))
    parts.append(manifest_section(man))
    return Page(rel, f"views store {path.name}", "views store", f"{len(ds)} samples", "".join(parts))


def chosen_episodes(metas: list[dict], sample: int) -> list[int]:
    """The episodes a demos page makes players of: up to `sample`, the first of each task, then the
    second of each, and so on (tasks in the order they first appear), in store order."""
    by_task: dict[str, list[int]] = {}
    for e, m in enumerate(metas):
        by_task.setdefault(str(m.get("task")), []).append(e)
    out: list[int] = []
    depth = 0
    while len(out) < sample and any(depth < len(v) for v in by_task.values()):
        for eps in by_task.values():
            if depth < len(eps) and len(out) < sample:
                out.append(eps[depth])
        depth += 1
    return sorted(out)


def demos_page(path: Path, site: SiteWriter, rel: str, sample: int) -> Page:
    """A demos store: every episode in a sortable, filterable table (task, variation, instruction,
    success, retries, frames, keyframes), and for up to `sample` of them (the first of each task in
    turn) a page of its own, linked from its row: the episode player (every camera in sync, plots
    with a cursor), the policy's virtual views and target heatmaps at each keyframe observation, the
    cameras at each keyframe and a 3D view of the scene (site/episode.py)."""
    import zarr

    from mvpdata.analyze.preview import save_episode_png
    from mvpdata.site.episode import episode_body
    from mvpdata.store.common import read_strings

    man = manifest_of(path)
    check_input(path, "demos store")
    root = zarr.open_group(str(path), mode="r")
    metas = objects([json.loads(m) for m in read_strings(root["episodes"])], f"{path}: episodes")
    stem = Path(rel).stem
    chosen = chosen_episodes(metas, sample)
    pages: dict[int, str] = {}
    for e in chosen:
        m = metas[e]
        sub = f"pages/{stem}/episode-{e}.html"
        body = episode_body(root, m, e, site, sub, stem)
        if m.get("n_camera_frames", 1) and int(root["cam_ends"][e]) > (int(root["cam_ends"][e - 1]) if e else 0):
            png = f"img/{stem}/episode-{e}.png"
            save_episode_png(path, e, site.place(png))
            site.added(png)
            body += "<h3>The cameras at each keyframe</h3>" + img(relative(png, sub), "cameras at each keyframe", caption=(
                "the four cameras at each keyframe; the keyframe path over the first front view"))
        site.page(sub, f"{m['task']} #{m.get('index')}: {m['instruction']}", "episode", body, plotly=True,
                  parent=(relative(rel, sub), f"demos store {path.name}"))
        pages[e] = sub
    rows = [[("html", link(relative(pages[e], rel), "player")) if e in pages else "", e, m["task"], m.get("index"),
             m["variation"], m["instruction"], "yes" if m["success"] else "no", m.get("retries", 0), m.get("n_frames"),
             m.get("n_keyframes"), m.get("reason", "")] for e, m in enumerate(metas)]
    parts = [f"<p>{len(metas)} episodes of {len({m['task'] for m in metas})} tasks, "
             f"{sum(m['success'] for m in metas)} successful.</p>"]
    if pages:
        parts.append(f"<h2>Players ({len(pages)} of {len(metas)} episodes)</h2><p class=muted>"
                     f"<code>--sample {sample}</code> chooses which episodes get a page: the first of each task, then "
                     "the second, and so on." + (" The others are listed below by their index in the store "
                     f"(<code>open_demos(&quot;{esc(path)}&quot;).episodes[e]</code>); browse again with a larger "
                     "<code>--sample</code> to see them." if len(pages) < len(metas) else "") + "</p><ul>" + "".join(
                         f"<li>{link(relative(pages[e], rel), metas[e]['task'] + ' #' + str(metas[e].get('index')))}: "
                         f"{esc(metas[e]['instruction'])} ({'success' if metas[e]['success'] else 'failed'})</li>"
                         for e in chosen) + "</ul>")
    parts.append("<h2>Episodes</h2>" + capped_table(["page", "episode", "task", "index", "variation", "instruction",
                                                     "success", "retries", "frames", "keyframes", "reason"], rows,
                                                    ["" if m["success"] else "failed" for m in metas], what="episodes"))
    parts.append(manifest_section(man))
    return Page(rel, f"demos store {path.name}", "demos store",
                f"{len(metas)} episodes, {sum(m['success'] for m in metas)} successful", "".join(parts))
