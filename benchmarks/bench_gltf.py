"""A large GLB through build-objaverse: peak memory and time of this project's glTF reader beside
trimesh's loader, in one run.

Writes a textured grid of `--triangles` triangles (default 5M: float32 positions and uvs, uint32
indices, a 1024 x 1024 PNG) as one GLB, then, each in a fresh subprocess so that peak RSS is its
own:
- project: `mvpdata build-objaverse --source DIR --points P --max-faces ...` (the whole command:
  reader, sampling, store, hashes, manifest);
- baseline: `trimesh.load` of the same file + the project's sampler over trimesh's meshes (the
  path this project used before it read glTF itself).
Run:

    python benchmarks/bench_gltf.py [--triangles 5000000] [--points 16384]
"""

from __future__ import annotations

import argparse
import io
import json
import resource
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image


def write_grid_glb(path: Path, triangles: int) -> None:
    side = int(np.ceil(np.sqrt(triangles / 2))) + 1  # vertices a side: 2 (side-1)^2 >= triangles
    u, v = np.meshgrid(np.linspace(0, 1, side, dtype=np.float32), np.linspace(0, 1, side, dtype=np.float32))
    pos = np.stack([u.ravel(), v.ravel(), 0.1 * np.sin(8 * u.ravel()) * np.cos(8 * v.ravel())], 1).astype(np.float32)
    uv = np.stack([u.ravel(), v.ravel()], 1).astype(np.float32)
    i = np.arange(side - 1)
    a = (i[:, None] * side + i[None, :]).ravel().astype(np.uint32)
    quads = np.stack([a, a + 1, a + side + 1, a, a + side + 1, a + side], 1).reshape(-1, 3)[:triangles]
    tex = (np.random.default_rng(0).random((1024, 1024, 3)) * 255).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(tex).save(buf, format="PNG")
    parts = [pos.tobytes(), uv.tobytes(), quads.astype(np.uint32).tobytes(), buf.getvalue()]
    views, blob = [], b""
    for p in parts:
        blob += b"\0" * (-len(blob) % 4)
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(p)})
        blob += p
    blob += b"\0" * (-len(blob) % 4)
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "buffers": [{"byteLength": len(blob)}], "bufferViews": views,
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": len(pos), "type": "VEC3",
                          "min": pos.min(0).tolist(), "max": pos.max(0).tolist()},
                         {"bufferView": 1, "componentType": 5126, "count": len(uv), "type": "VEC2"},
                         {"bufferView": 2, "componentType": 5125, "count": quads.size, "type": "SCALAR"}],
           "images": [{"bufferView": 3, "mimeType": "image/png"}], "textures": [{"source": 0}],
           "materials": [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "material": 0}]}]}
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    path.write_bytes(b"glTF" + struct.pack("<II", 2, 28 + len(js) + len(blob)) + struct.pack("<I", len(js)) + b"JSON"
                     + js + struct.pack("<I", len(blob)) + b"BIN\0" + blob)


BASELINE = """
import sys, numpy as np, trimesh
from mvpdata.ops.geometry import sample_surface, submeshes_from_trimesh
scene = trimesh.load(sys.argv[1], process=False, force="scene")
subs = submeshes_from_trimesh(scene, gltf=True)
pc = sample_surface(subs, int(sys.argv[2]), np.random.default_rng(0))
print(len(pc))
"""


def measured(cmd: list[str]) -> tuple[float, float]:
    """(seconds, peak RSS in MB) of one command in a fresh child process."""
    wrapper = ("import resource, subprocess, sys, time; t = time.perf_counter(); "
               "subprocess.run(sys.argv[1:], check=True, capture_output=True); "
               "print(time.perf_counter() - t, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024)")
    out = subprocess.run([sys.executable, "-c", wrapper, *cmd], check=True, capture_output=True, text=True).stdout.split()
    return float(out[0]), float(out[1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--triangles", type=int, default=5_000_000)
    ap.add_argument("--points", type=int, default=16384)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "src").mkdir()
        glb = tmp / "src" / "grid.glb"
        t = time.perf_counter()
        write_grid_glb(glb, a.triangles)
        print(f"wrote {glb.stat().st_size / 1e6:.0f} MB GLB, {a.triangles} triangles, in {time.perf_counter() - t:.1f} s")
        proj = [sys.executable, "-m", "mvpdata.cli", "build-objaverse", "--source", str(tmp / "src"),
                "--out", str(tmp / "p.zarr"), "--points", str(a.points), "--max-faces", str(a.triangles + 1), "--quiet"]
        base = [sys.executable, "-c", BASELINE, str(glb), str(a.points)]
        print("| path | seconds | peak RSS MB |\n|---|---|---|")
        for name, cmd in (("project: build-objaverse (own glTF reader)", proj), ("baseline: trimesh.load + sampler", base)):
            s, mb = measured(cmd)
            print(f"| {name} | {s:.1f} | {mb:.0f} |")
    print(f"(peak RSS: ru_maxrss of the child; {resource.getpagesize()} B pages)")


if __name__ == "__main__":
    main()
