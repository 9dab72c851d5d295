"""Running a pipeline file (mvpdata.experiments.pipeline reads and checks it): its stages in
order, each skipped when its output is up to date, each one's command body called with the
settings built from its table, an equal output under another name taken up, the first failure
stopping the run."""

from __future__ import annotations

import os
import shlex
import time
from dataclasses import dataclass
from pathlib import Path

from mvpdata.experiments.pipeline import PipelineError, Stage, find_command, load_pipeline
from mvpdata.experiments.resolved import SETTINGS_HASH_VERSION, Resolved


@dataclass
class StageRun:
    name: str
    status: str  # "up to date", "built", "ran", "failed", "skipped"
    seconds: float
    message: str = ""


def _manifest_state(stage: Stage) -> str | None:
    from mvpdata import contract

    if stage.out is None:
        return None
    m = Path(stage.out) / contract.MANIFEST_NAME
    return m.read_text() if m.is_file() else None


def run_pipeline(path: str | Path, commands, *, only: list[str] | None = None, rebuild_changed: bool = False,
                 dry_run: bool = False, overrides: dict[str, dict] | None = None, resolved: "Resolved | None" = None,
                 reuse: bool = True, echo=print) -> list[StageRun]:
    """Run the stages of a pipeline file in order with the click group `commands`; stop at the
    first that fails.

    only: run just these stages (their inputs must exist). rebuild_changed: rebuild outputs made
    with other settings or inputs instead of stopping at them. overrides: as load_pipeline's;
    resolved: the file as resolve() gave it (variants, --set, reseeds), whose description every
    output's manifest records under "pipeline". reuse: a stage whose out does not exist yet takes
    up a finished output beside it (same folder) that an earlier run made with the same settings
    from the same inputs under another name (status "reused"; its path replaces the stage's out in
    `resolved` and in every later stage that reads it). Returns one record per stage."""
    from mvpdata.core.outputs import held_stage

    main = commands
    if resolved is None:
        resolved = Resolved(Path(path), load_pipeline(path, commands, overrides=overrides), [], [], {})
    stages = resolved.stages
    if only:
        unknown = sorted(set(only) - {s.name for s in stages})
        if unknown:
            raise PipelineError(f"{path}: no stage called {', '.join(unknown)}")
    described = resolved.describe()
    changed = {}
    for c in resolved.changes:
        changed.setdefault(c.stage, {})[c.key] = c.by
    runs: list[StageRun] = []
    failed = False
    if dry_run and resolved.dropped:
        echo(f"(not run: {', '.join(resolved.dropped)}: no stage reads them under these changes)")
    for st in stages:
        if (only and st.name not in only) or failed:
            runs.append(StageRun(st.name, "skipped", 0.0))
            continue
        argv = st.argv()
        echo(f"[{st.name}] mvpdata {shlex.join(argv)}")
        if dry_run:
            notes = [f"{k} ({by})" for k, by in changed.get(st.name, {}).items()]
            if resolved.labels.get(st.name) and st.out:
                notes.append(f"out {st.out} ({', '.join(resolved.labels[st.name])})")
            held = held_stage(Path(st.out)) if st.out and st.command != ["merge"] else None
            if held is not None and held != "-".join(st.command):  # what the stage would refuse
                notes.append(f"refused: {st.out} holds the output of {held} (an output belongs to the stage that made it)")
            if reuse and st.out and not os.path.lexists(st.out):
                equal = _equal_outputs(st, resolved.stage_sha256(st.name))
                if equal:  # what a run would check first; it takes it up only if it is up to date
                    notes.append(f"an equal output: {equal[0]}, taken up if up to date")
            if notes:
                echo("    changed: " + "; ".join(notes))
            runs.append(StageRun(st.name, "skipped", 0.0, "dry run"))
            continue
        context = dict(described, stage=st.name, stage_sha256=resolved.stage_sha256(st.name),
                       started=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        t = time.perf_counter()
        if reuse:
            found = _take_up_equal(main, resolved, st, context)
            if found is not None:
                echo(f"[{st.name}] reusing {found}: made with these settings from these inputs")
                runs.append(StageRun(st.name, "reused", time.perf_counter() - t, found))
                continue
        before = _manifest_state(st)
        code = _run_stage(main, st, rebuild_changed, context, echo)
        dt = time.perf_counter() - t
        if code:
            echo(f"[{st.name}] failed (exit status {code}); the stages after it were not run"
                 + ("" if rebuild_changed else "; an output made with other settings is rebuilt with --rebuild-changed"))
            runs.append(StageRun(st.name, "failed", dt, f"exit status {code}"))
            failed = True
            continue
        after = _manifest_state(st)
        if after is None:  # a command without a manifest (preview, verify) simply ran
            status = "ran"
        else:
            status = "up to date" if before is not None and before == after else "built"
        runs.append(StageRun(st.name, status, dt))
    return runs


def _run_stage(main, st: Stage, rebuild_changed: bool, described: dict, echo) -> int:
    """Run one stage: its command's body called with the settings built from the stage's table
    (no argument vector); manifests record the stage's command line and the run's description.
    Returns the exit status."""
    from mvpdata.core.manifest import command_line, pipeline_context
    from mvpdata.core.outputs import replace_changed

    cmd = find_command(st.name, main, " ".join(st.command))
    tokens = (command_line.set(["mvpdata", *st.argv()]), pipeline_context.set(described))
    try:
        if rebuild_changed:
            with replace_changed():
                cmd.run(st.settings)
        else:
            cmd.run(st.settings)
        return 0
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1
    finally:
        command_line.reset(tokens[0])
        pipeline_context.reset(tokens[1])


def _equal_outputs(st: Stage, key: str) -> list[str]:
    """The finished outputs beside st's out (its folder, in name order) whose manifests say a
    pipeline stage with this stage_sha256 made them: folders and manifests that are links are
    passed over (a planted link is never taken up as an output)."""
    from mvpdata import contract
    from mvpdata.core.manifest import manifest_pipeline

    parent = Path(st.out).parent
    found = []
    try:
        entries = sorted(os.scandir(parent), key=lambda e: e.name)
    except OSError:
        return []
    for e in entries:
        if e.name.startswith(".") or not e.is_dir(follow_symlinks=False):
            continue
        made_by = manifest_pipeline(Path(e.path) / contract.MANIFEST_NAME) or {}
        if made_by.get("stage_sha256") == key and made_by.get("settings_hash_version") == SETTINGS_HASH_VERSION:
            found.append(str(parent / e.name))
    return found


def _take_up_equal(main, resolved: Resolved, st: Stage, context: dict) -> str | None:
    """Where st's out does not exist yet, the first equal output beside it (_equal_outputs) that
    st's own command finds up to date (the same identity: settings and input hashes; intact): st
    and every later stage then read that path (Resolved.move_out). None (and nothing changed)
    when there is none."""
    from mvpdata.core.outputs import NotFinishedHere, only_if_finished

    if st.out is None or os.path.lexists(st.out):
        return None
    for candidate in _equal_outputs(st, context["stage_sha256"]):
        trial = resolved.with_out(main, st, candidate)
        try:
            with only_if_finished():
                if _run_stage(main, trial, False, context, lambda _: None):
                    return None  # it failed before looking at an output: the run itself says why, once
        except NotFinishedHere:
            continue
        resolved.move_out(main, st.name, candidate)
        return candidate
    return None
