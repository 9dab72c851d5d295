"""Model files: written atomically, read with torch.load(weights_only=True) so that a crafted
file runs nothing, checked for their format and version. Used by the models (CLIP's weights), the
trainers, the policy room and the RVT converter alike.
"""

from __future__ import annotations

from pathlib import Path

import torch


def save_checkpoint(path: Path, state: dict) -> None:
    """torch.save to a temporary file, then rename: a kill leaves the previous checkpoint whole."""
    from mvpdata.core.files import replaced

    with replaced(path) as tmp:  # a fresh folder: never a link planted where the temporary file goes
        torch.save(state, tmp)


def safe_load(path: Path, map_location="cpu"):
    """torch.load with weights_only=True: tensors, numbers, strings and containers only, so that a
    crafted file cannot run code; any failure is an error naming the file."""
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # pickle errors, truncation, refused globals
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{path}: cannot be read as a model file ({reason})") from None


def read_model_file(path: str | Path, default_name: str, fmt: str, version: int, made_by: str,
                    map_location="cpu", min_version: int = 1) -> dict:
    """Load a model file written with save_checkpoint({"format": fmt, "version": v, ...}) (path may
    be its run folder), checking its format and that min_version <= its version <= `version`."""
    path = Path(path)
    if path.is_dir():
        path = path / default_name
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file (did {made_by} finish?)")
    ck = safe_load(path, map_location)
    if not isinstance(ck, dict) or ck.get("format") != fmt:
        raise ValueError(f"{path}: not a {fmt} file (one written by {made_by})")
    if ck.get("version", 0) > version:
        raise ValueError(f"{path}: {fmt} version {ck['version']} is newer than this mvpdata reads ({version})")
    if ck.get("version", 0) < min_version:
        raise ValueError(f"{path}: {fmt} version {ck.get('version')} holds the network of an earlier mvpdata "
                         f"(before RVT's own architecture); run {made_by} again")
    return ck
