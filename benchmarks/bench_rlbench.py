"""How fast do RLBench demonstrations come in and LeRobot datasets go out?

Side by side in one process, on 20 episodes written in RLBench's exact format (the test fixture,
tests/rlbench_fixture.py, at RLBench's 128 x 128 px, 5 cameras, --frames frames each):

  * import-rlbench with 1 and 2 workers, against the bare decoding it cannot avoid (unpickling
    every low_dim_obs.pkl and decoding every RGB and depth PNG of the 4 kept cameras with PIL, one
    process): episodes/s and the ratio;
  * export lerobot of the imported store (4 AV1 videos, parquet), against encoding the same frames
    with PyAV alone: frames/s and the ratio.

    python benchmarks/bench_rlbench.py [--episodes 20] [--frames 60]
"""

from __future__ import annotations

import argparse
import pickle
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--frames", type=int, default=60)
    a = ap.parse_args()
    import rlbench_fixture as F

    from mvpdata.configs.stages import ExportParams
    from mvpdata.sources.rlbench import find_episodes
    from mvpdata.stages.export_lerobot import export_lerobot
    from mvpdata.stages.import_rlbench import import_rlbench

    F.SIZE, F.FRAMES = 128, a.frames
    tmp = Path(tempfile.mkdtemp(prefix="bench-rlbench-"))
    try:
        root = tmp / "train"
        t = time.perf_counter()
        for k in range(a.episodes):
            F.write_episode(root / "close_jar" / "variation0" / "episodes" / f"episode{k}", seed=k)
        (root / "close_jar/variation0/variation_descriptions.pkl").write_bytes(pickle.dumps(["close the jar"]))
        print(f"fixture: {a.episodes} episodes x {a.frames} frames x 5 cameras at 128 px written in "
              f"{time.perf_counter() - t:.1f} s")

        from PIL import Image

        t = time.perf_counter()
        for ref in find_episodes(root):
            with open(ref.path / "low_dim_obs.pkl", "rb") as fh:
                import rlbench_fixture  # noqa: F401  (the stand-in classes, for plain pickle.load)
                with F.rlbench_modules():
                    pickle.load(fh)
            for cam in ("front", "left_shoulder", "right_shoulder", "wrist"):
                for i in range(a.frames):
                    for kind in ("rgb", "depth"):
                        with Image.open(ref.path / f"{cam}_{kind}" / f"{i}.png") as im:
                            np.asarray(im.convert("RGB"))
        base = a.episodes / (time.perf_counter() - t)
        print(f"baseline (unpickle + decode the PNGs, 1 process): {base:.2f} episodes/s")
        for w in (1, 2):
            t = time.perf_counter()
            import_rlbench(root, tmp / f"demos-{w}.zarr", workers=w, progress=False)
            rate = a.episodes / (time.perf_counter() - t)
            print(f"import-rlbench, {w} worker(s): {rate:.2f} episodes/s ({rate / base:.2f} x the baseline)")

        import av

        store = tmp / "demos-1.zarr"
        import zarr

        rgb = zarr.open_group(str(store), mode="r")["rgb"][:]
        n = rgb.shape[0]
        t = time.perf_counter()
        for v in range(rgb.shape[1]):
            c = av.open(str(tmp / f"base-{v}.mp4"), "w")
            s = c.add_stream("libsvtav1", rate=10, options={"g": "2", "crf": "30", "preset": "12", "svtav1-params": "lp=1"})
            s.width = s.height = 128
            s.pix_fmt = "yuv420p"
            for i in range(n):
                fr = av.VideoFrame.from_ndarray(rgb[i, v], format="rgb24")
                fr.pts = i
                for p in s.encode(fr):
                    c.mux(p)
            for p in s.encode():
                c.mux(p)
            c.close()
        base = n / (time.perf_counter() - t)
        print(f"baseline (PyAV AV1 encoding of the 4 cameras alone): {base:.0f} frames/s")
        t = time.perf_counter()
        export_lerobot(store, tmp / "lerobot", params=ExportParams(), progress=False)
        rate = n / (time.perf_counter() - t)
        print(f"export lerobot: {rate:.0f} frames/s ({rate / base:.2f} x the baseline)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
