"""The `mvpdata` command group and what its commands share: the error path, the common options,
the index-list parser."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path

import click

from mvpdata import __version__


def perturbation(value: str | None) -> str | None:
    """--perturb of collect-demos and eval, read by the one parser both stages use."""
    from mvpdata.sim import perturb

    try:
        return perturb.parse(value)
    except ValueError as exc:
        raise ValueError(f"--perturb: {exc}") from None


def fail(exc: Exception) -> None:
    click.echo(f"mvpdata: error: {exc}", err=True)
    sys.exit(1)


@contextlib.contextmanager
def reported_errors(*extra: type[BaseException]):
    """Every command's one error path: a ValueError, RuntimeError or OSError, a diverging run's
    FloatingPointError or an OverflowError (and the extra kinds given) raised inside becomes one
    line, `mvpdata: error: ...`, and exit status 1."""
    try:
        yield
    except (ValueError, RuntimeError, OSError, FloatingPointError, OverflowError, *extra) as exc:
        fail(exc)


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="mvpdata")
def main() -> None:
    """Offline data pipelines for 3D multi-view pretraining for manipulation (3D-MVP).

    Mesh corpora, 3D-FRONT rooms and robot scenes become point clouds (build-objaverse,
    build-3dfront, build-scenes); point clouds become RVT's ten-channel virtual views
    (render-views); the pybullet suite gives demonstrations (collect-demos), RLBench's come in
    (import-rlbench) and go out to LeRobot (export lerobot); views pretrain the multi-view encoder
    as a masked autoencoder (train mae); demonstrations finetune it into a policy (train policy),
    evaluated closed loop in the simulator (eval). `run` runs a pipeline file and its variants,
    `study` a study's rows x seeds, leaving records that `report` turns into tables; `analyze`
    holds the analyses behind docs/log/. Every output carries a manifest (manifest show/verify)."""


def exit_if_none_ok(out: Path, summary: dict, what: str) -> None:
    """A stage whose every unit failed exits non-zero (the manifest keeps the reasons)."""
    if summary.get("ok", 1) == 0:
        fail(RuntimeError(f"{out}: every {what} failed; the reasons are in its manifest "
                          f"(mvpdata manifest show {out})"))

