"""`mvpdata analyze ...`: the analyses behind docs/results.md and docs/log/, over eval folders,
runs and demonstration stores (their cores are mvpdata.analyze.*)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import click

from mvpdata.cli.common import main, reported_errors


@main.group("analyze")
def analyze() -> None:
    """Analyses of eval folders, training runs and demonstrations (tables on standard output)."""


def _run(module: str, **options) -> None:
    import importlib

    with reported_errors(KeyError):
        importlib.import_module(f"mvpdata.analyze.{module}").run(SimpleNamespace(**options))


@analyze.command("evals")
@click.argument("rows", nargs=-1, required=True, metavar="NAME=EVAL_DIR[,EVAL_DIR...]...")
@click.option("--perturbed", is_flag=True, help="COLOSSEUM's factors from EVAL_DIR-<factor> beside each row's folder.")
@click.option("--png", default=None, help="Also draw the table as this PNG.")
@click.option("--curves", default=None, help="Rows are train policy run folders: draw their training losses here.")
@click.option("--by-variation", is_flag=True, help="Successes per task and variation.")
@click.option("--demos", default=None, help="With --by-variation: the training store, for its demonstrations per variation.")
def evals_cmd(rows, perturbed, png, curves, by_variation, demos):
    """Tables of eval folders: per task, per seed, against the first row (paired McNemar, seeds'
    permutation test), under COLOSSEUM's factors. A study's rows: `mvpdata report` instead."""
    _run("evals", rows=list(rows), perturbed=perturbed, png=png, curves=curves, by_variation=by_variation, demos=demos)


@analyze.command("probe")
@click.argument("policy")
@click.argument("demos")
@click.option("--batch", default=16, show_default=True, type=click.IntRange(min=1))
@click.option("--every", default=1, show_default=True, type=click.IntRange(min=1), help="Every k-th sample only.")
@click.option("--switches", is_flag=True, help="Only the samples whose target gripper state differs from the current one.")
@click.option("--time", "time_", is_flag=True, help="The grasp decision with the time input moved.")
def probe_cmd(policy, demos, batch, every, switches, time_):
    """How far off a policy is, keyframe by keyframe, on demonstrations (offline, no simulator)."""
    _run("probe", policy=policy, demos=demos, batch=batch, every=every, switches=switches, time=time_)


@analyze.command("grips")
@click.argument("folders", nargs=-1, required=True, metavar="EXPERT_EVAL EVAL_DIR...")
@click.option("--near-cm", default=None, type=float, help="3 cm, 4 with --targets.")
@click.option("--episodes", is_flag=True, help="Every episode's first close against the grasp.")
@click.option("--first-close", is_flag=True, help="Each eval's episodes by the keyframe of their first close (no expert).")
@click.option("--tracking", is_flag=True, help="Does the policy's grasp follow the expert's? (needs --demos)")
@click.option("--targets", is_flag=True, help="First closes by the variation's target they lie nearest.")
@click.option("--png", default=None, help="With --tracking: the policies' grasps against the expert's.")
@click.option("--demos", default=None, metavar="STORE", help="With --tracking: the training demonstrations' store.")
def grips_cmd(folders, near_cm, episodes, first_close, tracking, targets, png, demos):
    """Do failed episodes miss the grasp, or reach it and not close? Evals against the expert's eval."""
    _run("grips", folders=list(folders), near_cm=near_cm, episodes=episodes, first_close=first_close, tracking=tracking,
         targets=targets, png=png, demos=demos)


@analyze.command("keyframe-steps")
@click.argument("demos", type=click.Path(path_type=Path))
@click.option("--image-size", default=66, show_default=True, type=click.IntRange(min=1))
@click.option("--eval", "evals", multiple=True, type=click.Path(path_type=Path), help="Eval folders (repeatable).")
@click.option("--by-step", is_flag=True, help="Each task's steps keyframe by keyframe.")
def keyframe_steps_cmd(demos, image_size, evals, by_step):
    """How far apart a task's keyframes lie, in pixels of the virtual views; stalls of failed episodes."""
    _run("keyframe_steps", demos=demos, image_size=image_size, eval=list(evals), by_step=by_step)


@analyze.command("runs")
@click.argument("runs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--last", default=200, show_default=True, type=click.IntRange(min=1), help="Steps at the end to average over.")
@click.option("--start", default=None, help="fresh, or the encoder the run started from: how far its weights moved.")
def runs_cmd(runs, last, start):
    """What train policy runs' logs and weights say: loss terms at the end, the gripper term, weight changes."""
    _run("runs", runs=list(runs), last=last, start=start)


@analyze.command("vs-expert")
@click.argument("eval_dir")
@click.argument("demos")
@click.option("--episodes", default=10, show_default=True, type=click.IntRange(min=1))
@click.option("--choice-cm", default=8.0, show_default=True, type=float)
def vs_expert_cmd(eval_dir, demos, episodes, choice_cm):
    """Where a policy's episodes leave the expert's path: its actions against the expert's keyframes."""
    _run("vs_expert", eval_dir=eval_dir, demos=demos, episodes=episodes, choice_cm=choice_cm)
