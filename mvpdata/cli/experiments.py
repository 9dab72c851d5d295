"""The experiment commands: run (a pipeline file, its variants), study (rows x seeds of runs and
their records), report (a study's tables from its records)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import click

from mvpdata.cli.common import main, reported_errors


def _names(values: tuple[str, ...]) -> list[str]:
    return [v.strip() for text in values for v in text.split(",") if v.strip()]


def parse_reseeds(values: tuple[str, ...]) -> list[tuple[str, int]]:
    """("policy=4", "demos=4,mae=4") -> [("policy", 4), ("demos", 4), ("mae", 4)]."""
    from mvpdata.experiments.pipeline import PipelineError

    out = []
    for item in _names(values):
        stage, eq, n = item.partition("=")
        if not eq or not stage.strip() or not re.fullmatch(r"[0-9]+", n.strip()):
            raise PipelineError(f"--reseed {item!r}: write STAGE=N (e.g. policy=4), several comma-separated")
        out.append((stage.strip(), int(n)))
    return out


def _print_runs(label, runs) -> None:
    click.echo(f"{label}:")
    for r in runs:
        click.echo(f"  {r.name:<20} {r.status:<11} {r.seconds:8.1f} s  {r.message}".rstrip())


@main.command("run")
@click.argument("pipeline_file", type=click.Path(path_type=Path))
@click.option("--variant", "variants", multiple=True, metavar="NAME[,NAME]",
              help="Apply the file's [variant.NAME] tables, in order (repeatable or comma-separated).")
@click.option("--set", "sets", multiple=True, metavar="STAGE.OPTION=VALUE",
              help="Change or add one stage's option for this run (repeatable), e.g. --set policy.steps=2400.")
@click.option("--reseed", "reseeds", multiple=True, metavar="STAGE=N[,STAGE=N]",
              help="Run stage STAGE with seed N (repeatable or comma-separated).")
@click.option("--only", default=None, help="Comma-separated stage names: run just these.")
@click.option("--rebuild-changed", is_flag=True,
              help="Rebuild outputs made with other settings or inputs (otherwise the run stops at them).")
@click.option("--dry-run", is_flag=True, help="Print each stage's resolved command and what changed it; run nothing.")
@click.option("--record", default=None, type=click.Path(dir_okay=False, path_type=Path),
              help="After a successful run, write its record here (results/<study>/<row>/seed-<n>.json: the "
                   "settings, the commit, the machine, the --measure stage's per-episode outcomes).")
@click.option("--measure", default="eval", show_default=True, help="With --record: the stage whose episodes it keeps.")
@click.option("--also", default=None, help="With --record: more stages (comma-separated) whose episodes it keeps.")
def run_cmd(pipeline_file, variants, sets, reseeds, only, rebuild_changed, dry_run, record, measure, also):
    """Run the stages of a pipeline file in order, skipping those whose output is up to date.

    Each stage is an mvpdata command with its options (see pipelines/default.toml); "${name}"
    stands for the output of the earlier stage called name. Variants, --set and --reseed change
    settings for this run; every stage they change, and every stage downstream, writes to its out
    renamed after the change (runs/policy -> runs/policy-5demos-seed3), so runs never collide and
    a rerun finds its own outputs; the stages upstream are shared (docs/pipelines.md)."""
    from mvpdata.experiments.pipeline import PipelineError, parse_override, run_pipeline
    from mvpdata.experiments.variants import resolve
    from mvpdata.experiments.study import StudyError, check_measures, check_record_path, make_record, record_identity, write_record

    also_names = _names((also,)) if also else []
    with reported_errors(PipelineError, StudyError):
        resolved = resolve(pipeline_file, main, variants=_names(variants), sets=[parse_override(t) for t in sets],
                           reseeds=parse_reseeds(reseeds))
        if record is not None:  # before any stage runs: a record that could not be written loses the run
            check_record_path(record, resolved)
            check_measures(resolved, measure, also_names)
        runs = run_pipeline(pipeline_file, main, only=only.split(",") if only else None, rebuild_changed=rebuild_changed,
                            dry_run=dry_run, resolved=resolved, echo=click.echo)
    if dry_run:
        click.echo(f"settings sha256 {resolved.settings_sha256()}")
        return
    _print_runs(pipeline_file, runs)
    if any(r.status == "failed" for r in runs):
        sys.exit(1)
    if record is not None:
        with reported_errors(StudyError):
            study, row, seed = record_identity(record)
            write_record(record, make_record(resolved, measure, study=study, row=row, seed=seed, also=also_names))
        click.echo(f"wrote {record}")


def _load(study_file, results):
    from mvpdata.experiments.study import load_study

    return load_study(study_file, results=results)


@main.command("study")
@click.argument("study_file", type=click.Path(path_type=Path))
@click.option("--rows", default=None, help="Comma-separated row labels: only these.")
@click.option("--seeds", default=None, help="Seeds to run, e.g. 0,1 or 0-3: only these (declared ones).")
@click.option("--print-commands", is_flag=True,
              help="Print one `mvpdata run ... --record ...` line per row and seed (what a Slurm array runs) and stop.")
@click.option("--dry-run", is_flag=True, help="Resolve every run (its pipeline, variants, seeds) and say what is missing.")
@click.option("--rebuild-changed", is_flag=True, help="Rebuild outputs made with other settings (as run --rebuild-changed).")
@click.option("--set", "sets", multiple=True, metavar="STAGE.OPTION=VALUE",
              help="How every run's stage runs (device, workers, quiet, log_every, ckpt_every; repeatable): "
                   "what a run computes is the study's, so no other option may be set here.")
@click.option("--results", default="results", show_default=True, type=click.Path(file_okay=False, path_type=Path),
              help="Where records go: RESULTS/<study>/<row>/seed-<n>.json.")
def study_cmd(study_file, rows, seeds, print_commands, dry_run, rebuild_changed, sets, results):
    """Run a study's missing runs (rows x seeds of pipeline runs), each leaving its record.

    A run whose record exists with the settings the study resolves to now is skipped; a stopped
    run resumes (each stage resumes its output). See docs/pipelines.md for the file."""
    from mvpdata.cli.common import parse_indices
    from mvpdata.experiments.pipeline import HOW_KEYS, PipelineError, parse_override, run_pipeline
    from mvpdata.experiments.study import (StudyError, check_record_path, command_line, load_records, make_record,
                               record_current, resolve_run, write_record)

    with reported_errors(StudyError, PipelineError):
        how = [parse_override(t) for t in sets]
        for stage, key, _ in how:
            if key not in HOW_KEYS:
                raise StudyError(f"--set {stage}.{key}: study --set changes only how a stage runs "
                                 f"({', '.join(sorted(HOW_KEYS))}); a setting of what it computes belongs in a row")
        st = _load(study_file, results)
        chosen = st.runs(_names((rows,)) if rows else None, list(parse_indices(seeds, "--seeds")) if seeds else None)
        # the records read, every run resolved and its record's place checked before anything
        # prints or runs: a Slurm array submits what --print-commands prints
        records = load_records(st)
        resolved_runs = []
        for row, seed in chosen:
            resolved = resolve_run(st, row, seed, main, how=how)
            check_record_path(st.record_path(row, seed), resolved)
            resolved_runs.append((row, seed, resolved))
        if print_commands:
            for row, seed, _ in resolved_runs:
                click.echo(command_line(st, row, seed, main, how=sets))
            return
        todo = []
        for row, seed, resolved in resolved_runs:
            rec = records.get((row.label, seed))
            state = ("done" if rec is not None and record_current(rec, resolved.settings_sha256())
                     else "stale" if rec is not None else "missing")
            click.echo(f"  {row.label:<28} seed {seed:<3} {state:<8} {st.record_path(row, seed)}")
            if state != "done":
                todo.append((row, seed, resolved))
        if dry_run:
            for row, seed, resolved in todo:
                click.echo(f"[{row.label} seed {seed}]")
                run_pipeline(row.pipeline, main, dry_run=True, resolved=resolved, echo=lambda s: click.echo("  " + s))
            return
        failed = []
        for row, seed, resolved in todo:
            click.echo(f"== {row.label} seed {seed}")
            runs = run_pipeline(row.pipeline, main, rebuild_changed=rebuild_changed, resolved=resolved, echo=click.echo)
            _print_runs(f"{row.label} seed {seed}", runs)
            if any(r.status == "failed" for r in runs):
                failed.append(f"{row.label} seed {seed}")
                continue
            path = write_record(st.record_path(row, seed), make_record(resolved, st.measure, study=st.name,
                                                                       row=row.label, seed=seed, also=st.also),
                                below=results)
            click.echo(f"wrote {path}")
        if failed:
            raise RuntimeError(f"{len(failed)} run(s) failed: {', '.join(failed)} (the others' records are written)")


@main.command("report")
@click.argument("study_file", type=click.Path(path_type=Path))
@click.option("--results", default="results", show_default=True, type=click.Path(file_okay=False, path_type=Path))
@click.option("--png", "png_dir", default=None, type=click.Path(file_okay=False, path_type=Path),
              help="Also draw the study's figure here (<study>.png).")
@click.option("--write-into", "page", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Replace the study's block in this page (between its report markers) with the tables.")
@click.option("--check", "check_page", default=None, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Exit 1 unless this page's block equals the tables the records give.")
def report_cmd(study_file, results, png_dir, page, check_page):
    """Print a study's tables (markdown) from its records alone: per row every seed's success, the
    mean over seeds with its t-interval, the pooled Wilson interval; per declared contrast the
    difference of means, a seed-level permutation test and a paired McNemar test on the same
    episodes, Holm-adjusted."""
    from mvpdata.experiments.pipeline import PipelineError
    from mvpdata.experiments.report import embedded, plot_study, report_markdown, write_into
    from mvpdata.experiments.study import StudyError, load_records

    with reported_errors(StudyError, PipelineError):
        st = _load(study_file, results)
        text = report_markdown(st, main)
        click.echo(text, nl=False)
        if png_dir is not None:
            click.echo(f"wrote {plot_study(st, load_records(st), Path(png_dir) / f'{st.name}.png')}")
        if page is not None:
            click.echo(f"{page}: {'updated' if write_into(page, study_file, text) else 'already up to date'}")
        if check_page is not None:
            have = embedded(check_page.read_text(), study_file, check_page)
            if have is None:
                raise ValueError(f"{check_page}: has no report block for {study_file}")
            if have != text:
                raise ValueError(f"{check_page}: its {study_file} tables differ from what the records give "
                                 f"(mvpdata report {study_file} --write-into {check_page})")
