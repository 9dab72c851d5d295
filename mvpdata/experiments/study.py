"""Studies: rows of runs, seeds and contrasts declared before anything runs, and the small records
finished runs leave for `mvpdata report` (made, written and read in mvpdata.experiments.records).

A study file (studies/*.toml):

    [study]
    name = "three-task"                # its records go to results/three-task/
    about = "what it asks"
    seeds = [0, 1]                     # every row's, unless a row gives its own
    reseed = ["demos", "mae", "policy"]  # the stages a seed reseeds (those a row's pipeline has)
    measure = "eval"                   # the stage whose episodes are the outcome
    also = ["eval-swapped"]            # more stages whose episodes the records keep (secondary measures)
    primary = "seeds"                  # the declared test: "seeds" (sign flips over seeds) or "episodes"

    [[row]]
    label = "scratch-100"
    pipeline = "pipelines/compare-scratch.toml"
    variants = []                      # [variant.NAME] tables of that file, applied in order
    set = []                           # more "stage.option=value" changes

    [[contrast]]
    a = "3d-mvp-all-100"
    b = "scratch-100"

    [[reference]]                      # published or measured numbers shown beside the rows
    label = "RVT-1 (published)"
    source = "3D-MVP's Table 1"
    values = { close_jar = 52.0 }      # success (%) per task, as the measure's task names
    mean = 62.9                        # optional: the source's own mean

Seed s of a row is its pipeline with variants and sets applied and every stage of `reseed` run
with seed s: the demonstration draw, the pretraining and the policy's initialisation and batch
order, not only the policy. The evaluation's episodes never follow the seed, so every row and
seed is judged on the same episodes (paired). Seed 0 of a file whose stages use seed 0 is the
file's own outputs.

A run's record, results/<study>/<row>/seed-<s>.json: the resolved settings and their hash, the
commit, the machine, each stage's wall time, the task suite's version the episodes were judged
under (mvpdata.sim.tasks.SUITE_VERSION) and the measure stage's per-episode outcomes (and each
`also` stage's, under "also"). A few kilobytes, committed: the report reads these alone.
"""

from __future__ import annotations

import re
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

RESULTS = Path("results")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*\Z")


class StudyError(ValueError):
    """A study file that cannot run, or a record that does not fit its study."""


@dataclass
class Row:
    label: str
    pipeline: Path
    variants: list[str] = field(default_factory=list)
    sets: list[str] = field(default_factory=list)
    seeds: list[int] = field(default_factory=list)
    about: str = ""


@dataclass
class Contrast:
    a: str
    b: str
    about: str = ""

    @property
    def label(self) -> str:
        return f"{self.a} vs {self.b}"


@dataclass
class Reference:
    """Numbers from elsewhere (a paper's table, a ceiling) shown beside a study's rows, never tested."""
    label: str
    source: str
    values: dict[str, float]
    mean: float | None = None


@dataclass
class Study:
    path: Path
    name: str
    about: str
    reseed: list[str]
    measure: str
    primary: str
    rows: list[Row]
    contrasts: list[Contrast]
    results: Path
    also: list[str] = field(default_factory=list)
    references: list[Reference] = field(default_factory=list)

    def row(self, label: str) -> Row:
        for r in self.rows:
            if r.label == label:
                return r
        raise StudyError(f"{self.path}: no row called {label!r} (its rows: {', '.join(r.label for r in self.rows)})")

    def runs(self, rows: list[str] | None = None, seeds: list[int] | None = None) -> list[tuple[Row, int]]:
        """(row, seed) of every declared run, in file order; rows / seeds select a subset."""
        if rows and len(set(rows)) != len(rows):
            raise StudyError(f"--rows names {', '.join(sorted({r for r in rows if rows.count(r) > 1}))} more than once")
        chosen = [self.row(label) for label in rows] if rows else self.rows
        undeclared = sorted(set(seeds or ()) - {s for r in chosen for s in r.seeds})
        if undeclared:
            raise StudyError(f"{self.path}: seed {', '.join(map(str, undeclared))} is declared for none of the rows "
                             f"chosen (their seeds: {', '.join(map(str, sorted({s for r in chosen for s in r.seeds})))})")
        out = []
        for r in chosen:
            for s in r.seeds:
                if seeds is None or s in seeds:
                    out.append((r, s))
        return out

    def record_path(self, row: Row, seed: int) -> Path:
        return self.results / row.label / f"seed-{seed}.json"


def _list(where: str, value, kind) -> list:
    if value is None:
        return []
    if not isinstance(value, list) or not all(isinstance(v, kind) and not isinstance(v, bool) for v in value):
        raise StudyError(f"{where}: must be a list of {kind.__name__}s")
    return list(value)


def _tables(path: Path, doc: dict, key: str) -> list[dict]:
    """The [[key]] tables of a study file; anything else there is an error naming the key."""
    value = doc.get(key, [])
    if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
        raise StudyError(f"{path}: {key} = {value!r}: write [[{key}]] tables (each with its keys)")
    return value


def _text(where: str, value) -> str:
    """A string of a study file that names outputs or prints on a command line: no control characters."""
    from mvpdata.experiments.pipeline import control_characters

    text = str(value)
    if control_characters(text):
        raise StudyError(f"{where}: {text!r}: control characters (a newline, a tab) are not allowed")
    return text


def load_study(path: str | Path, *, results: str | Path = RESULTS) -> Study:
    """Read and check a study file (module docstring). Row pipelines are paths from the current
    directory, as a pipeline's own outputs are. Raises StudyError naming the file and the reason."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise StudyError(f"{path}: no such study file") from None
    except IsADirectoryError:
        raise StudyError(f"{path}: is a folder, not a study file (e.g. studies/table1.toml)") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise StudyError(f"{path}: not valid TOML: {exc}") from None
    extra = sorted(set(doc) - {"study", "row", "contrast", "reference"})
    if extra:
        raise StudyError(f"{path}: unknown top-level key(s) {', '.join(extra)} "
                         "(a study holds [study], [[row]], [[contrast]], [[reference]])")
    head = doc.get("study")
    if not isinstance(head, dict):
        raise StudyError(f"{path}: needs a [study] table with its name")
    unknown = sorted(set(head) - {"name", "about", "seeds", "reseed", "measure", "also", "primary"})
    if unknown:
        raise StudyError(f"{path}: [study]: unknown key(s) {', '.join(unknown)}")
    name = head.get("name")
    if not isinstance(name, str) or not _NAME.match(name):
        raise StudyError(f"{path}: [study] name: letters, digits, '_', '.', '-' (it names results/<name>/)")
    seeds = _list(f"{path}: [study] seeds", head.get("seeds", [0]), int)
    primary = head.get("primary", "seeds")
    if primary not in ("seeds", "episodes"):
        raise StudyError(f"{path}: [study] primary = {primary!r}: 'seeds' or 'episodes'")
    rows = [_row(path, name, i, t, seeds) for i, t in enumerate(_tables(path, doc, "row"))]
    if not rows:
        raise StudyError(f"{path}: no [[row]] tables")
    labels = [r.label for r in rows]
    if len(set(labels)) != len(labels):
        raise StudyError(f"{path}: a row label is used twice ({', '.join(sorted({x for x in labels if labels.count(x) > 1}))})")
    contrasts = []
    for i, t in enumerate(_tables(path, doc, "contrast")):
        a, b = t.get("a"), t.get("b")
        for side in (a, b):
            if side not in labels:
                raise StudyError(f"{path}: contrast {i + 1}: {side!r} is not a row (its rows: {', '.join(labels)})")
        if a == b:
            raise StudyError(f"{path}: contrast {i + 1}: a row against itself")
        if any({a, b} == {c.a, c.b} for c in contrasts):
            raise StudyError(f"{path}: contrast {i + 1}: {a} vs {b} is declared twice (Holm would count it twice)")
        contrasts.append(Contrast(a, b, _text(f"{path}: contrast {i + 1} about", t.get("about", ""))))
    references = [_reference(path, i, t) for i, t in enumerate(_tables(path, doc, "reference"))]
    measure = head.get("measure", "eval")
    also = _list(f"{path}: [study] also", head.get("also", []), str)
    if not isinstance(measure, str):
        raise StudyError(f"{path}: [study] measure = {measure!r}: the name of an eval stage")
    if measure in also or len(set(also)) != len(also):
        raise StudyError(f"{path}: [study] also names a stage twice or the measure itself")
    for r in rows:  # the measures are eval stages of every row's pipeline (enabled there or by a variant)
        from mvpdata.experiments.pipeline import PipelineError
        from mvpdata.experiments.variants import stage_commands

        try:
            commands = stage_commands(r.pipeline)
        except PipelineError as exc:
            raise StudyError(f"{path}: row {r.label}: {exc}") from None
        for m in [measure, *also]:
            if commands.get(m) != "eval":
                what = f"its stage {m!r} is mvpdata {commands[m]}" if m in commands else f"it has no stage {m!r}"
                raise StudyError(f"{path}: row {r.label}: the measure {m!r} must be an eval stage of {r.pipeline}, "
                                 f"and {what}")
    return Study(path, name, _text(f"{path}: [study] about", head.get("about", "")),
                 _list(f"{path}: [study] reseed", head.get("reseed", []), str),
                 measure, primary, rows, contrasts, Path(results) / name, also, references)


def _row(path: Path, study: str, i: int, t: dict, seeds: list[int]) -> Row:
    where = f"{path}: row {i + 1}"
    bad = sorted(set(t) - {"label", "pipeline", "variants", "set", "seeds", "about"})
    if bad:
        raise StudyError(f"{where}: unknown key(s) {', '.join(bad)}")
    label, pipe = t.get("label"), t.get("pipeline")
    if not isinstance(label, str) or not _NAME.match(label):
        raise StudyError(f"{where}: label: letters, digits, '_', '.', '-' (it names results/{study}/<label>/)")
    if not isinstance(pipe, str):
        raise StudyError(f"{where} ({label}): needs pipeline = \"pipelines/....toml\"")
    _text(f"{where} ({label}) pipeline", pipe)
    if not Path(pipe).is_file():
        raise StudyError(f"{where} ({label}): no pipeline file {pipe} (paths are from the current directory)")
    row_seeds = _list(f"{where} seeds", t.get("seeds", seeds), int)
    if not row_seeds:
        raise StudyError(f"{where} ({label}): no seeds (seeds = [] declares no run)")
    if len(set(row_seeds)) != len(row_seeds) or any(s < 0 for s in row_seeds):
        raise StudyError(f"{where} ({label}): seeds must be distinct whole numbers")
    sets = _list(f"{where} set", t.get("set"), str)
    variants = _list(f"{where} variants", t.get("variants"), str)
    for text in sets + variants:
        _text(f"{where} ({label})", text)
    return Row(label, Path(pipe), variants, sets, row_seeds, _text(f"{where} about", t.get("about", "")))


def _reference(path: Path, i: int, t: dict) -> Reference:
    import math

    where = f"{path}: reference {i + 1}"
    bad = sorted(set(t) - {"label", "source", "values", "mean"})
    if bad:
        raise StudyError(f"{where}: unknown key(s) {', '.join(bad)}")
    values = t.get("values")
    if not isinstance(t.get("label"), str) or not isinstance(values, dict) or not values:
        raise StudyError(f"{where}: needs label = \"...\" and values = {{ task = percent, ... }}")

    def percent(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and 0 <= v <= 100

    if not all(percent(v) for v in values.values()):
        raise StudyError(f"{where} ({t['label']}): values must be percentages from 0 to 100")
    mean = t.get("mean")
    if mean is not None and not percent(mean):
        raise StudyError(f"{where} ({t['label']}): mean = {mean!r}: a percentage from 0 to 100")
    return Reference(_text(f"{where} label", t["label"]), _text(f"{where} source", t.get("source", "")),
                     {k: float(v) for k, v in values.items()}, None if mean is None else float(mean))


def run_changes(study: Study, row: Row, seed: int, stage_names: list[str], how=()) -> dict:
    """The variants, --set changes and reseeds of one run: {"variants", "sets", "reseeds"}; how:
    (stage, option, value) changes of how its stages run, after the row's own."""
    from mvpdata.experiments.pipeline import parse_override

    return {"variants": list(row.variants), "sets": [parse_override(t) for t in row.sets] + list(how),
            "reseeds": [(s, seed) for s in study.reseed if s in stage_names]}


def resolve_run(study: Study, row: Row, seed: int, commands, how=()):
    """The pipeline of one run as it runs (mvpdata.experiments.resolved.Resolved)."""
    from mvpdata.experiments.pipeline import load_pipeline
    from mvpdata.experiments.variants import resolve

    names = [s.name for s in load_pipeline(row.pipeline, commands)]
    unknown = [s for s in study.reseed if not any(s in [x.name for x in load_pipeline(r.pipeline, commands)]
                                                  for r in study.rows)]
    if unknown:
        raise StudyError(f"{study.path}: reseed names {', '.join(unknown)}, a stage of no row's pipeline")
    ch = run_changes(study, row, seed, names, how)
    resolved = resolve(row.pipeline, commands, variants=ch["variants"], sets=ch["sets"], reseeds=ch["reseeds"])
    try:
        check_measures(resolved, study.measure, study.also)
    except StudyError as exc:
        raise StudyError(f"{study.path}: row {row.label}: {exc}") from None
    return resolved


def check_measures(resolved, measure: str, also=()) -> None:
    """The measure and `also` stages are eval stages the run runs (a variant may enable one the
    file leaves out), each named once."""
    if len(set([measure, *also])) != len([measure, *also]):
        raise StudyError(f"--measure {measure} and --also {','.join(also)} name a stage twice")
    by_name = {st.name: st for st in resolved.stages}
    for name in [measure, *also]:
        st = by_name.get(name)
        if st is None:
            raise StudyError(f"its pipeline {resolved.path} has no stage {name!r} that runs, to measure "
                             f"(its stages: {', '.join(by_name)})")
        if st.command != ["eval"]:
            raise StudyError(f"{resolved.path}: stage {name!r} is mvpdata {' '.join(st.command)}, not an eval stage "
                             "whose episodes could be measured")


def command_line(study: Study, row: Row, seed: int, commands, program: str = "mvpdata", how=()) -> str:
    """The one `mvpdata run` line that makes this run and its record (how: more --set texts of
    how its stages run)."""
    from mvpdata.experiments.pipeline import load_pipeline

    ch = run_changes(study, row, seed, [s.name for s in load_pipeline(row.pipeline, commands)])
    argv = [program, "run", str(row.pipeline)]
    if ch["variants"]:
        argv += ["--variant", ",".join(ch["variants"])]
    for text in [*row.sets, *how]:
        argv += ["--set", text]
    if ch["reseeds"]:
        argv += ["--reseed", ",".join(f"{s}={n}" for s, n in ch["reseeds"])]
    argv += ["--record", str(study.record_path(row, seed))]
    if study.measure != "eval":
        argv += ["--measure", study.measure]
    if study.also:
        argv += ["--also", ",".join(study.also)]
    return shlex.join(argv)
