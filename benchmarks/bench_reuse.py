"""What does taking up an equal output cost, against computing it again? Two variants of one
pipeline that set the same thing (`a` and `b`) name their outputs apart; `mvpdata run --variant b`
finds `a`'s point store, views store and MAE run beside its own outs with the same stage_sha256 and takes them
up after the stages' own up-to-date checks (mvpdata.experiments.pipeline, docs/pipelines.md).
Side by side, each a fresh `mvpdata run` process on the same files (builtin objects):

  * variant a: all three computed;
  * variant b: all three taken up (each check reads the output's manifest, and rehashes it
    unless a recorded verification still vouches for its files);
  * variant b --no-reuse: all three computed again under b's names (the baseline).

Prints each run's wall seconds and what the take-up saves.

    python benchmarks/bench_reuse.py [--objects 64] [--points 20000] [--renders 2] [--mae-steps 100]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PIPELINE = """[variant.a]
"points.points" = {points}

[variant.b]
"points.points" = {points}

[[stage]]
name = "points"
command = "build-objaverse"
source = "builtin:pybullet"
uids = "{tmp}/uids.txt"
out = "{tmp}/points.zarr"
points = 1000  # what neither variant runs: both set their own
workers = 2
quiet = true

[[stage]]
name = "views"
command = "render-views"
points = "${{points}}"
out = "{tmp}/views.zarr"
renders = {renders}
image_size = 66
workers = 2
quiet = true

[[stage]]
name = "mae"
command = "train mae"
views = "${{views}}"
out = "{tmp}/mae"
arch = "small"
steps = {mae_steps}
batch_size = 8
quiet = true
"""


def _run(pipeline: Path, *extra: str) -> tuple[float, str]:
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "mvpdata", "run", str(pipeline), *extra], capture_output=True, text=True)
    dt = time.perf_counter() - t
    if r.returncode:
        raise SystemExit(f"mvpdata run {' '.join(extra)} failed:\n{r.stdout}{r.stderr}")
    return dt, r.stdout


def _statuses(out: str) -> list[str]:
    """The status column of run's closing table (its lines: two spaces, the stage, the status)."""
    return [line.split()[1] for line in out.splitlines() if line.startswith("  ") and len(line.split()) > 2]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--objects", type=int, default=64)
    ap.add_argument("--points", type=int, default=20000)
    ap.add_argument("--renders", type=int, default=2)
    ap.add_argument("--mae-steps", type=int, default=100, help="the small MAE at 66 px, batch 8 (Table 1's)")
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    try:
        uids = [f"random_urdfs/{i:03d}" for i in range(args.objects - 4)] + ["duck", "teddy", "mug", "lego"]
        (tmp / "uids.txt").write_text("\n".join(uids) + "\n")
        pipeline = tmp / "p.toml"
        pipeline.write_text(PIPELINE.format(tmp=tmp, points=args.points, renders=args.renders, mae_steps=args.mae_steps))
        t_a, _ = _run(pipeline, "--variant", "a")
        time.sleep(2.1)  # as a later session finds them: past the 2 s in which a file's stamp vouches for nothing
        t_reuse, out = _run(pipeline, "--variant", "b")
        assert _statuses(out) == ["reused"] * 3, out
        t_again, out = _run(pipeline, "--variant", "b", "--no-reuse")
        assert _statuses(out) == ["built"] * 3, out
        print(f"{args.objects} objects, {args.points} points, {args.renders} renders at 66 px, {args.mae_steps} MAE "
              "steps; one process a run")
        print(f"  variant a, computed:             {t_a:7.1f} s")
        print(f"  variant b, taken up:             {t_reuse:7.1f} s")
        print(f"  variant b --no-reuse, computed:  {t_again:7.1f} s  ({t_again / t_reuse:.1f}x the take-up)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
