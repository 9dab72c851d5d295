"""How long each kind of browse page takes to be usable in a real browser, by the browser's own
clock, beside a baseline: the same page with plotly's library as a script tag in its head (how
every page loaded it before plotly was fetched by the site's script once a plot is on screen).

Builds small real inputs in a scratch folder (6 builtin meshes; 2 episodes each of close_jar and
open_drawer; a 4-step policy and its evaluation with saved frames), browses them with --sample 6,
and opens every page in headless Chromium over the DevTools protocol (tests/site/cdp.py), twice:
cold (a fresh profile: plotly compiled for the first time) and warm (reloaded). Per page:
ready = navigation start to the site's script having run (the page scrolls, sorts, filters, plays);
plot = to the first plot drawn (the first 3D view in the window, or the 2D charts).

    .venv/bin/python benchmarks/bench_browse.py [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "site"))


def make_inputs(d: Path) -> list[Path]:
    from mvpdata.configs.stages import DemoParams, EvalParams, PointParams, ViewParams
    from mvpdata.configs.train import PolicyParams, rvt_train_config
    from mvpdata.stages.build_points import build_points
    from mvpdata.stages.collect_demos import collect_demos
    from mvpdata.stages.eval import evaluate
    from mvpdata.stages.render_views import render_views_stage
    from mvpdata.train.policy import train_policy

    build_points("builtin:pybullet", d / "points.zarr", params=PointParams(points=2048),
                 uids=["duck", "mug", "teddy", "bunny", "domino", "jenga"], progress=False)
    render_views_stage(d / "points.zarr", d / "views.zarr", params=ViewParams(image_size=66), progress=False)
    collect_demos(["close_jar", "open_drawer"], d / "demos.zarr",
                  params=DemoParams(episodes=2, image_size=128, camera_every=10), progress=False)
    train_policy(d / "demos.zarr", d / "policy", params=PolicyParams(arch="small", image_size=44),
                 train=rvt_train_config(steps=4, batch_size=2, warmup=1, ckpt_every=2, log_every=1), workers=0,
                 progress=False)
    evaluate(d / "policy", d / "eval", tasks=["close_jar"], params=EvalParams(episodes=2, max_steps=2), save_frames=2,
             progress=False)
    return [d / "points.zarr", d / "views.zarr", d / "demos.zarr", d / "policy", d / "eval"]


def baseline_copy(page: Path) -> Path:
    """The page as it loaded before: plotly's library a blocking script tag in its head."""
    text = page.read_text()
    src = next((a.split('"')[1] for a in text.split("data-plotly=")[1:2]), None)
    if src is None:
        return page
    text = text.replace("<script src=", f'<script src="{src}"></script>\n<script src=', 1)
    out = page.with_name(page.stem + "-baseline.html")
    out.write_text(text)
    return out


def measure(b, page: Path) -> dict:
    ready = b.open(page)
    plots = "plot3d" in page.read_text() or "plot2d" in page.read_text()
    first = None
    if plots:
        b.js("var p=document.querySelector('div.plot3d,div.plot2d'); if(p) p.scrollIntoView();")
        b.wait_for("performance.getEntriesByName('mvp-3d').length + performance.getEntriesByName('mvp-plots').length"
                   " > 0", timeout=180)
        first = b.js("Math.min.apply(null, ['mvp-3d','mvp-plots'].map(function(n){var e=performance.getEntriesByName(n);"
                     "return e.length ? e[0].startTime : 1e12;}))") / 1000
    return {"ready_s": round(ready, 3), "plot_s": None if first is None else round(first, 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--keep", type=Path, help="build the inputs and site here and keep them")
    args = ap.parse_args()
    from cdp import Browser, find_browser

    from mvpdata.site.browse import browse

    exe = find_browser()
    if exe is None:
        sys.exit("no chromium-headless-shell (apt-get install chromium-headless-shell)")
    work = args.keep or Path(tempfile.mkdtemp(prefix="bench-browse-"))
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    inputs = make_inputs(work) if not (work / "eval").is_dir() else \
        [work / n for n in ("points.zarr", "views.zarr", "demos.zarr", "policy", "eval")]
    t1 = time.perf_counter()
    man = browse(inputs, work / "site", sample=6, progress=False, overwrite=True)
    t2 = time.perf_counter()
    pages = [p for p in sorted((work / "site").rglob("*.html")) if not p.stem.endswith("-baseline")]
    rows = []
    for page in pages:
        base = baseline_copy(page)
        row = {"page": str(page.relative_to(work / "site")), "bytes": page.stat().st_size}
        for label, target in (("now", page), ("baseline", base)):
            with Browser(exe, work / f"profile-{label}-{page.stem}") as b:
                row[f"{label}_cold"] = measure(b, target)
                row[f"{label}_warm"] = measure(b, target)
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(json.dumps({"machine": platform.processor() or platform.machine(), "inputs_s": round(t1 - t0, 1),
                      "browse_s": round(t2 - t1, 1), "site_bytes": man["summary"]["bytes"]}))


if __name__ == "__main__":
    main()
