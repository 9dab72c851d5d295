"""`mvpdata study` as a function: a study's chosen runs resolved, their records' state said, the
missing and stale ones run, each leaving its record (the command is a few lines around it)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from mvpdata.configs.commands import ALL_HOW
from mvpdata.configs.indices import parse_indices, parse_names
from mvpdata.experiments.pipeline import parse_override
from mvpdata.experiments.records import check_record_path, load_records, make_record, record_current, write_record
from mvpdata.experiments.runner import run_pipeline
from mvpdata.experiments.study import StudyError, command_line, load_study, resolve_run


def print_runs(label: str, runs, echo: Callable[[str], None]) -> None:
    """A run's stages, one line each: name, status, seconds, message."""
    echo(f"{label}:")
    for r in runs:
        echo(f"  {r.name:<20} {r.status:<11} {r.seconds:8.1f} s  {r.message}".rstrip())


def run_study(study_file: str | Path, main, *, rows: str | None = None, seeds: str | None = None,
              sets: tuple[str, ...] = (), results: str | Path = "results", print_commands: bool = False,
              dry_run: bool = False, rebuild_changed: bool = False, reuse: bool = True,
              echo: Callable[[str], None] = print) -> list[str]:
    """Run a study's missing runs (rows x seeds; rows and seeds narrow them: "a,b" and "0-3"), each
    leaving its record under results; returns the runs that failed ("<row> seed <n>"). sets: how
    every run's stages run ("STAGE.OPTION=VALUE" of a how option only: what a run computes is the
    study's). print_commands: print one `mvpdata run ... --record ...` line a run and stop;
    dry_run: say what each missing run would do. main: the click group the stages run through.
    Every run is resolved and its record's place checked before anything prints or runs: a Slurm
    array submits what print_commands prints."""
    how = [parse_override(t) for t in sets]
    for stage, key, _ in how:
        if key not in ALL_HOW:
            raise StudyError(f"--set {stage}.{key}: study --set changes only how a stage runs "
                             f"({', '.join(sorted(ALL_HOW))}); a setting of what it computes belongs in a row")
    st = load_study(study_file, results=results)
    chosen = st.runs(parse_names(rows) if rows else None, list(parse_indices(seeds, "--seeds")) if seeds else None)
    records = load_records(st)
    resolved_runs = []
    for row, seed in chosen:
        resolved = resolve_run(st, row, seed, main, how=how)
        check_record_path(st.record_path(row, seed), resolved)
        resolved_runs.append((row, seed, resolved))
    if print_commands:
        for row, seed, _ in resolved_runs:
            echo(command_line(st, row, seed, main, how=sets))
        return []
    todo = []
    for row, seed, resolved in resolved_runs:
        rec = records.get((row.label, seed))
        state = ("done" if rec is not None and record_current(rec, resolved.settings_sha256())
                 else "stale" if rec is not None else "missing")
        echo(f"  {row.label:<28} seed {seed:<3} {state:<8} {st.record_path(row, seed)}")
        if state != "done":
            todo.append((row, seed, resolved))
    if dry_run:
        for row, seed, resolved in todo:
            echo(f"[{row.label} seed {seed}]")
            run_pipeline(row.pipeline, main, dry_run=True, resolved=resolved, reuse=reuse, echo=lambda s: echo("  " + s))
        return []
    failed = []
    for row, seed, resolved in todo:
        echo(f"== {row.label} seed {seed}")
        runs = run_pipeline(row.pipeline, main, rebuild_changed=rebuild_changed, resolved=resolved, reuse=reuse,
                            echo=echo)
        print_runs(f"{row.label} seed {seed}", runs, echo)
        if any(r.status == "failed" for r in runs):
            failed.append(f"{row.label} seed {seed}")
            continue
        path = write_record(st.record_path(row, seed), make_record(resolved, st.measure, study=st.name, row=row.label,
                                                                   seed=seed, also=st.also), below=results)
        echo(f"wrote {path}")
    return failed
