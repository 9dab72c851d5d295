"""`mvpdata analyze ...`: the analyses behind docs/results.md and docs/log/, over eval folders,
runs and demonstration stores (their cores are mvpdata.analyze.*; their options are generated
from their settings, mvpdata.configs.commands)."""

from __future__ import annotations

from mvpdata.cli.common import main, reported_errors
from mvpdata.cli.options import settings_command
from mvpdata.configs import commands as C


@main.group("analyze")
def analyze() -> None:
    """Analyses of eval folders, training runs and demonstrations (tables on standard output)."""


def _run(module: str, settings) -> None:
    """The analysis module's run() with the settings as the namespace it reads (and may fill in)."""
    import dataclasses
    import importlib
    from types import SimpleNamespace

    args = SimpleNamespace(**{f.name: list(v) if isinstance(v := getattr(settings, f.name), tuple) else v
                              for f in dataclasses.fields(settings)})
    with reported_errors(KeyError):
        importlib.import_module(f"mvpdata.analyze.{module}").run(args)


@settings_command(analyze, "evals", C.AnalyzeEvals)
def evals_cmd(a: C.AnalyzeEvals) -> None:
    """Tables of eval folders: per task, per seed, against the first row (paired McNemar, seeds'
    permutation test), under COLOSSEUM's factors. A study's rows: `mvpdata report` instead."""
    _run("evals", a)


@settings_command(analyze, "probe", C.AnalyzeProbe)
def probe_cmd(a: C.AnalyzeProbe) -> None:
    """How far off a policy is, keyframe by keyframe, on demonstrations (offline, no simulator)."""
    _run("probe", a)


@settings_command(analyze, "grips", C.AnalyzeGrips)
def grips_cmd(a: C.AnalyzeGrips) -> None:
    """Do failed episodes miss the grasp, or reach it and not close? Evals against the expert's eval."""
    _run("grips", a)


@settings_command(analyze, "keyframe-steps", C.AnalyzeKeyframeSteps)
def keyframe_steps_cmd(a: C.AnalyzeKeyframeSteps) -> None:
    """How far apart a task's keyframes lie, in pixels of the virtual views; stalls of failed episodes."""
    _run("keyframe_steps", a)


@settings_command(analyze, "runs", C.AnalyzeRuns)
def runs_cmd(a: C.AnalyzeRuns) -> None:
    """What train policy runs' logs and weights say: loss terms at the end, the gripper term, weight changes."""
    _run("runs", a)


@settings_command(analyze, "vs-expert", C.AnalyzeVsExpert)
def vs_expert_cmd(a: C.AnalyzeVsExpert) -> None:
    """Where a policy's episodes leave the expert's path: its actions against the expert's keyframes."""
    _run("vs_expert", a)

