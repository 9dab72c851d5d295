"""What the command-line tests share: the CLI run as a user runs it, a tree's state to
compare before and after a command, a quick three-stage pipeline file."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from click.testing import CliRunner

from mvpdata.cli import main


def invoke(*args):
    """(exit code, output) of `mvpdata ARGS...`."""
    r = CliRunner().invoke(main, [str(a) for a in args])
    return r.exit_code, r.output


def tree(root: Path) -> dict:
    """Every file below root (links as links) with its size, mtime and bytes' hash."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_symlink():
            out[str(p.relative_to(root))] = ("link", os.readlink(p))
        elif p.is_file():
            out[str(p.relative_to(root))] = (p.stat().st_size, p.stat().st_mtime_ns,
                                             hashlib.sha256(p.read_bytes()).hexdigest())
    return out


#: a pipeline of three quick stages (points of two builtin meshes, their views, a picture)
THREE_STAGES = """
[[stage]]
name = "points"
command = "build-objaverse"
source = "builtin:pybullet"
uids = "{uids}"
out = "{tmp}/points.zarr"
points = {points}
quiet = true

[[stage]]
name = "views"
command = "render-views"
points = "${{points}}"
out = "{tmp}/views.zarr"
image_size = 32
renders = {renders}
quiet = true

[[stage]]
name = "look"
command = "preview"
args = ["${{views}}"]
out = "{tmp}/v.png"
"""


def write_pipeline(tmp_path: Path, *, points: int = 2000, renders: int = 1, head: str = "") -> Path:
    """tmp_path/p.toml: head (variants, as written) then THREE_STAGES over the duck and the mug."""
    uids = tmp_path / "uids.txt"
    uids.write_text("duck\nmug\n")
    p = tmp_path / "p.toml"
    p.write_text(head + THREE_STAGES.format(uids=uids, tmp=tmp_path, points=points, renders=renders))
    return p
