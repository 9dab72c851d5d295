"""The experiment commands: run (a pipeline file, its variants), study (rows x seeds of runs and
their records), report (a study's tables from its records)."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import click

from mvpdata.cli.common import main, reported_errors
from mvpdata.cli.options import settings_command
from mvpdata.configs import commands as C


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


@settings_command(main, "run", C.Run)
def run_cmd(a: C.Run) -> None:
    """Run the stages of a pipeline file in order, skipping those whose output is up to date.

    Each stage is an mvpdata command with its options (see pipelines/default.toml); "${name}"
    stands for the output of the earlier stage called name. Variants, --set and --reseed change
    settings for this run; every stage they change, and every stage downstream, writes to its out
    renamed after the change (runs/policy -> runs/policy-5demos-seed3), so runs never collide and
    a rerun finds its own outputs; the stages upstream are shared, and a stage whose output another
    run made alike under another name takes that one up (docs/pipelines.md)."""
    from mvpdata.experiments.pipeline import PipelineError, parse_override
    from mvpdata.experiments.records import check_record_path, make_record, record_identity, write_record
    from mvpdata.experiments.runner import run_pipeline
    from mvpdata.experiments.study import StudyError, check_measures
    from mvpdata.experiments.study_runs import print_runs
    from mvpdata.experiments.variants import resolve

    pipeline_file, record, measure, only, dry_run = a.pipeline_file, a.record, a.measure, a.only, a.dry_run
    also_names = _names((a.also,)) if a.also else []
    with reported_errors(PipelineError, StudyError):
        resolved = resolve(pipeline_file, main, variants=_names(a.variant), sets=[parse_override(t) for t in a.set],
                           reseeds=parse_reseeds(a.reseed))
        if record is not None:  # before any stage runs: a record that could not be written loses the run
            check_record_path(record, resolved)
            check_measures(resolved, measure, also_names)
        runs = run_pipeline(pipeline_file, main, only=only.split(",") if only else None, rebuild_changed=a.rebuild_changed,
                            dry_run=dry_run, resolved=resolved, reuse=a.reuse, echo=click.echo)
    if dry_run:
        click.echo(f"settings sha256 {resolved.settings_sha256()}")
        return
    print_runs(pipeline_file, runs, click.echo)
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


@settings_command(main, "study", C.Study)
def study_cmd(a: C.Study) -> None:
    """Run a study's missing runs (rows x seeds of pipeline runs), each leaving its record.

    A run whose record exists with the settings the study resolves to now is skipped; a stopped
    run resumes (each stage resumes its output). See docs/pipelines.md for the file."""
    from mvpdata.experiments.pipeline import PipelineError
    from mvpdata.experiments.study import StudyError
    from mvpdata.experiments.study_runs import run_study

    with reported_errors(StudyError, PipelineError):
        failed = run_study(a.study_file, main, rows=a.rows, seeds=a.seeds, sets=a.set, results=a.results,
                           print_commands=a.print_commands, dry_run=a.dry_run, rebuild_changed=a.rebuild_changed,
                           reuse=a.reuse, echo=click.echo)
        if failed:
            raise RuntimeError(f"{len(failed)} run(s) failed: {', '.join(failed)} (the others' records are written)")


@settings_command(main, "report", C.Report)
def report_cmd(a: C.Report) -> None:
    """Print a study's tables (markdown) from its records alone: per row every seed's success, the
    mean over seeds with its t-interval, the pooled Wilson interval; per declared contrast the
    difference of means, a seed-level permutation test and a paired McNemar test on the same
    episodes, Holm-adjusted."""
    from mvpdata.experiments.figures import plot_colosseum, plot_study
    from mvpdata.experiments.pipeline import PipelineError
    from mvpdata.experiments.records import load_records
    from mvpdata.experiments.report import embedded, report_markdown, write_into
    from mvpdata.experiments.study import StudyError

    study_file, png_dir, page, check_page = a.study_file, a.png, a.write_into, a.check
    with reported_errors(StudyError, PipelineError):
        st = _load(study_file, a.results)
        text = report_markdown(st, main)
        click.echo(text, nl=False)
        if png_dir is not None:
            click.echo(f"wrote {plot_study(st, load_records(st), Path(png_dir) / f'{st.name}.png')}")
            robust = plot_colosseum(st, load_records(st), Path(png_dir) / f"{st.name}-colosseum.png")
            if robust is not None:
                click.echo(f"wrote {robust}")
        if page is not None:
            click.echo(f"{page}: {'updated' if write_into(page, study_file, text) else 'already up to date'}")
        if check_page is not None:
            have = embedded(check_page.read_text(), study_file, check_page)
            if have is None:
                raise ValueError(f"{check_page}: has no report block for {study_file}")
            if have != text:
                raise ValueError(f"{check_page}: its {study_file} tables differ from what the records give "
                                 f"(mvpdata report {study_file} --write-into {check_page})")
