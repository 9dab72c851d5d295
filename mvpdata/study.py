"""Studies: rows of runs, seeds and contrasts declared before anything runs, and the small records
finished runs leave for `mvpdata report`.

A study file (studies/*.toml):

    [study]
    name = "paper-comparison"          # its records go to results/paper-comparison/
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

import json
import os
import platform
import re
import shlex
import sys
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

RECORD_VERSION = 1
RESULTS = Path("results")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*\Z")
_RECORD = re.compile(r"seed-(\d+)\.json\Z")
#: what a record keeps of each episode (eval's results.json has more: the actions taken)
EPISODE_FIELDS = ("task", "variation", "seed", "split", "success", "steps", "error")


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
        chosen = [self.row(label) for label in rows] if rows else self.rows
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


def load_study(path: str | Path, *, results: str | Path = RESULTS) -> Study:
    """Read and check a study file (module docstring). Row pipelines are paths from the current
    directory, as a pipeline's own outputs are. Raises StudyError naming the file and the reason."""
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise StudyError(f"{path}: no such study file") from None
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
    rows = []
    for i, t in enumerate(doc.get("row", [])):
        where = f"{path}: row {i + 1}"
        bad = sorted(set(t) - {"label", "pipeline", "variants", "set", "seeds", "about"})
        if bad:
            raise StudyError(f"{where}: unknown key(s) {', '.join(bad)}")
        label, pipe = t.get("label"), t.get("pipeline")
        if not isinstance(label, str) or not _NAME.match(label):
            raise StudyError(f"{where}: label: letters, digits, '_', '.', '-' (it names results/{name}/<label>/)")
        if not isinstance(pipe, str):
            raise StudyError(f"{where} ({label}): needs pipeline = \"pipelines/....toml\"")
        if not Path(pipe).is_file():
            raise StudyError(f"{where} ({label}): no pipeline file {pipe} (paths are from the current directory)")
        row_seeds = _list(f"{where} seeds", t.get("seeds", seeds), int)
        if len(set(row_seeds)) != len(row_seeds) or any(s < 0 for s in row_seeds):
            raise StudyError(f"{where} ({label}): seeds must be distinct whole numbers")
        rows.append(Row(label, Path(pipe), _list(f"{where} variants", t.get("variants"), str),
                        _list(f"{where} set", t.get("set"), str), row_seeds, str(t.get("about", ""))))
    if not rows:
        raise StudyError(f"{path}: no [[row]] tables")
    labels = [r.label for r in rows]
    if len(set(labels)) != len(labels):
        raise StudyError(f"{path}: a row label is used twice ({', '.join(sorted({x for x in labels if labels.count(x) > 1}))})")
    contrasts = []
    for i, t in enumerate(doc.get("contrast", [])):
        a, b = t.get("a"), t.get("b")
        for side in (a, b):
            if side not in labels:
                raise StudyError(f"{path}: contrast {i + 1}: {side!r} is not a row (its rows: {', '.join(labels)})")
        if a == b:
            raise StudyError(f"{path}: contrast {i + 1}: a row against itself")
        contrasts.append(Contrast(a, b, str(t.get("about", ""))))
    references = []
    for i, t in enumerate(doc.get("reference", [])):
        where = f"{path}: reference {i + 1}"
        bad = sorted(set(t) - {"label", "source", "values", "mean"})
        if bad:
            raise StudyError(f"{where}: unknown key(s) {', '.join(bad)}")
        values = t.get("values")
        if not isinstance(t.get("label"), str) or not isinstance(values, dict) or not values:
            raise StudyError(f"{where}: needs label = \"...\" and values = {{ task = percent, ... }}")
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 100 for v in values.values()):
            raise StudyError(f"{where} ({t['label']}): values must be percentages from 0 to 100")
        mean = t.get("mean")
        if mean is not None and (not isinstance(mean, (int, float)) or isinstance(mean, bool)):
            raise StudyError(f"{where} ({t['label']}): mean must be a number")
        references.append(Reference(t["label"], str(t.get("source", "")), {k: float(v) for k, v in values.items()},
                                    None if mean is None else float(mean)))
    measure = str(head.get("measure", "eval"))
    also = _list(f"{path}: [study] also", head.get("also", []), str)
    if measure in also or len(set(also)) != len(also):
        raise StudyError(f"{path}: [study] also names a stage twice or the measure itself")
    return Study(path, name, str(head.get("about", "")), _list(f"{path}: [study] reseed", head.get("reseed", []), str),
                 measure, primary, rows, contrasts, Path(results) / name, also, references)


def run_changes(study: Study, row: Row, seed: int, stage_names: list[str]) -> dict:
    """The variants, --set changes and reseeds of one run: {"variants", "sets", "reseeds"}."""
    from mvpdata.pipeline import parse_override

    return {"variants": list(row.variants), "sets": [parse_override(t) for t in row.sets],
            "reseeds": [(s, seed) for s in study.reseed if s in stage_names]}


def resolve_run(study: Study, row: Row, seed: int, commands):
    """The pipeline of one run as it runs (mvpdata.pipeline.Resolved)."""
    from mvpdata.pipeline import load_pipeline, resolve

    names = [s.name for s in load_pipeline(row.pipeline, commands)]
    unknown = [s for s in study.reseed if not any(s in [x.name for x in load_pipeline(r.pipeline, commands)]
                                                  for r in study.rows)]
    if unknown:
        raise StudyError(f"{study.path}: reseed names {', '.join(unknown)}, a stage of no row's pipeline")
    ch = run_changes(study, row, seed, names)
    resolved = resolve(row.pipeline, commands, variants=ch["variants"], sets=ch["sets"], reseeds=ch["reseeds"])
    # measured against the stages the row runs: a variant may enable one the file leaves out
    have = [st.name for st in resolved.stages]
    missing = [s for s in [study.measure, *study.also] if s not in have]
    if missing:
        raise StudyError(f"{study.path}: row {row.label}: its pipeline {row.pipeline} has no stage "
                         f"{', '.join(map(repr, missing))} to measure (its stages: {', '.join(have)})")
    return resolved


def command_line(study: Study, row: Row, seed: int, commands, program: str = "mvpdata") -> str:
    """The one `mvpdata run` line that makes this run and its record."""
    from mvpdata.pipeline import load_pipeline

    ch = run_changes(study, row, seed, [s.name for s in load_pipeline(row.pipeline, commands)])
    argv = [program, "run", str(row.pipeline)]
    if ch["variants"]:
        argv += ["--variant", ",".join(ch["variants"])]
    for text in row.sets:
        argv += ["--set", text]
    if ch["reseeds"]:
        argv += ["--reseed", ",".join(f"{s}={n}" for s, n in ch["reseeds"])]
    argv += ["--record", str(study.record_path(row, seed))]
    if study.measure != "eval":
        argv += ["--measure", study.measure]
    if study.also:
        argv += ["--also", ",".join(study.also)]
    return shlex.join(argv)


def machine() -> dict:
    """The machine a run ran on, as a record names it."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": model, "cores": os.cpu_count(), "system": platform.system(), "python": platform.python_version()}


def _seconds(manifest: dict) -> float | None:
    """A stage's wall time from its manifest: from when `mvpdata run` started it (the manifest's
    pipeline.started; a resumed stage counts its last run only) to when its manifest was written."""
    try:
        a = datetime.strptime((manifest.get("pipeline") or {}).get("started") or manifest["created"], "%Y-%m-%dT%H:%M:%SZ")
        b = datetime.strptime(manifest["finished"], "%Y-%m-%dT%H:%M:%SZ")
    except (KeyError, ValueError, TypeError):
        return None
    return (b - a).total_seconds()


def _outcomes(resolved, stage: str) -> dict:
    """A finished eval stage's per-episode outcomes, as a record keeps them."""
    from mvpdata.manifest import read_manifest

    by_name = {s.name: s for s in resolved.stages}
    if stage not in by_name or by_name[stage].out is None:
        raise StudyError(f"{resolved.path}: no stage {stage!r} with an out to take the outcomes from")
    out = Path(by_name[stage].out)
    try:
        results = json.loads((out / "results.json").read_text())
    except (OSError, ValueError) as exc:
        raise StudyError(f"{out}/results.json: cannot be read ({exc}); did the {stage} stage finish?") from None
    params = read_manifest(out).get("params", {})
    split = params.get("split", "test")
    episodes = [{k: e.get(k, split if k == "split" else None) for k in EPISODE_FIELDS} for e in results["episodes"]]
    return {"stage": stage, "out": str(out), "suite": params.get("suite", 1),
            "instruction": params.get("instruction", "own"), "episodes": episodes}


def make_record(resolved, measure: str, *, study: str | None = None, row: str | None = None,
                seed: int | None = None, also: list[str] | tuple = ()) -> dict:
    """The record of a finished run of `resolved` (mvpdata.pipeline.Resolved): its measure
    stage's per-episode outcomes (from its results.json), each `also` stage's, and what made them."""
    from mvpdata.manifest import git_commit, read_manifest

    main = _outcomes(resolved, measure)
    seconds = {}
    for st in resolved.stages:
        if st.out and (Path(st.out) / "manifest.json").is_file():
            seconds[st.name] = _seconds(read_manifest(st.out))
    rec = {"record_version": RECORD_VERSION, "study": study, "row": row, "seed": seed,
           "pipeline": resolved.describe(), "settings": resolved.settings(),
           "commit": git_commit(), "machine": machine(), "stage_seconds": seconds, "measure": main}
    if also:
        rec["also"] = {name: _outcomes(resolved, name) for name in also}
    return rec


def write_record(path: str | Path, record: dict) -> Path:
    """Write a record atomically (a crash leaves the old one or none, never half of one)."""
    from mvpdata.files import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(record, indent=1, default=str) + "\n")
    return path


def record_identity(path: str | Path) -> tuple[str | None, str | None, int | None]:
    """(study, row, seed) that a path results/<study>/<row>/seed-<n>.json names."""
    p = Path(path)
    m = _RECORD.match(p.name)
    if not m:
        return None, None, None
    return p.parent.parent.name or None, p.parent.name or None, int(m.group(1))


def load_records(study: Study) -> dict[tuple[str, int], dict]:
    """{(row label, seed): record} of the study's records found under its results folder (only
    the declared runs; a record of another row or seed is an error naming it)."""
    out = {}
    declared = {(r.label, s) for r, s in study.runs()}
    if not study.results.is_dir():
        return out
    for f in sorted(study.results.glob("*/seed-*.json")):
        _, row, seed = record_identity(f)
        if (row, seed) not in declared:
            raise StudyError(f"{f}: a record of no declared run of {study.path} (row {row}, seed {seed})")
        try:
            rec = json.loads(f.read_text())
        except ValueError as exc:
            raise StudyError(f"{f}: not a record ({exc})") from None
        if rec.get("record_version") != RECORD_VERSION or not isinstance(rec.get("measure", {}).get("episodes"), list):
            raise StudyError(f"{f}: not a version {RECORD_VERSION} record")
        out[(row, seed)] = rec
    return out
