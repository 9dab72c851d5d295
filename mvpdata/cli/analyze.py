"""`mvpdata analyze ...`: the analyses behind docs/results.md and docs/log/, over eval folders,
runs and demonstration stores (their cores are mvpdata.analyze.*; their options are generated
from their settings, mvpdata.configs.commands)."""

from __future__ import annotations

import dataclasses
import importlib
from types import SimpleNamespace

from mvpdata.cli.common import main, reported_errors
from mvpdata.cli.options import settings_command
from mvpdata.configs import commands as C


@main.group("analyze")
def analyze() -> None:
    """Analyses of eval folders, training runs and demonstrations (tables on standard output)."""


#: command -> (its settings, the module of mvpdata.analyze whose run() it calls, its help)
ANALYSES = {
    "evals": (C.AnalyzeEvals, "evals", "Tables of eval folders: per task, per seed, against the first row (paired "
              "McNemar, seeds' permutation test), under COLOSSEUM's factors. A study's rows: `mvpdata report` instead."),
    "probe": (C.AnalyzeProbe, "probe", "How far off a policy is, keyframe by keyframe, on demonstrations (offline, "
              "no simulator)."),
    "grips": (C.AnalyzeGrips, "grips", "Do failed episodes miss the grasp, or reach it and not close? Evals against "
              "the expert's eval."),
    "keyframe-steps": (C.AnalyzeKeyframeSteps, "keyframe_steps", "How far apart a task's keyframes lie, in pixels "
                       "of the virtual views; stalls of failed episodes."),
    "runs": (C.AnalyzeRuns, "runs", "What train policy runs' logs and weights say: loss terms at the end, the "
             "gripper term, weight changes."),
    "vs-expert": (C.AnalyzeVsExpert, "vs_expert", "Where a policy's episodes leave the expert's path: its actions "
                  "against the expert's keyframes."),
}


class Analysis:
    """The body of one analyze command: the module's run() with the settings as the namespace it
    reads (and may fill in), tuples as lists."""

    def __init__(self, module: str, doc: str):
        self.module, self.__doc__ = module, doc

    def __call__(self, settings) -> None:
        args = SimpleNamespace(**{f.name: list(v) if isinstance(v := getattr(settings, f.name), tuple) else v
                                  for f in dataclasses.fields(settings)})
        with reported_errors(KeyError):
            importlib.import_module(f"mvpdata.analyze.{self.module}").run(args)


for _name, (_settings, _module, _doc) in ANALYSES.items():
    settings_command(analyze, _name, _settings)(Analysis(_module, _doc))
