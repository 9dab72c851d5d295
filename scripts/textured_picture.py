"""docs/img/textured-builtin.png: six builtin objects as `builtin:pybullet` samples them (top) and
as `builtin:pybullet-textured` does (bottom), each a cloud of 4000 surface points seen from the
same side.

    .venv/bin/python scripts/textured_picture.py [--out docs/img/textured-builtin.png]
"""

from __future__ import annotations

import argparse

import numpy as np

UIDS = ("duck", "mug", "teddy", "random_urdfs/001", "random_urdfs/004", "random_urdfs/010")


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mvpdata.ops.geometry import sample_surface
    from mvpdata.sources import load_item, resolve

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/img/textured-builtin.png")
    a = ap.parse_args()
    fig = plt.figure(figsize=(2.2 * len(UIDS), 4.6), dpi=110)
    for r, source in enumerate(("builtin:pybullet", "builtin:pybullet-textured")):
        items = {it.uid: it for it in resolve(source, uids=list(UIDS))}
        for c, uid in enumerate(UIDS):
            subs, _ = load_item(items[uid])
            pc = sample_surface(subs, 4000, np.random.default_rng(0))
            ax = fig.add_subplot(2, len(UIDS), r * len(UIDS) + c + 1, projection="3d")
            x = pc.xyz - pc.xyz.mean(0)
            ax.scatter(x[:, 0], x[:, 1], x[:, 2], c=pc.rgb / 255.0, s=1.5, depthshade=False)
            half = np.abs(x).max()
            ax.set(xlim=(-half, half), ylim=(-half, half), zlim=(-half, half))
            ax.view_init(elev=20, azim=-60)
            ax.set_axis_off()
            ax.set_title(f"{uid}\n{source.split(':')[1]}", fontsize=7)
    fig.tight_layout()
    fig.savefig(a.out)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
