"""What the hostile-input tests share: the CLI run as a user runs it, and a tree's state to
compare before and after a command."""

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
