"""Studies: rows of runs, seeds and contrasts declared before anything runs, and the small records
finished runs leave for `mvpdata report`.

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


#: The CPU's vector units that decide a run's speed here (hosts of one model name differ 3-5x by
#: them: an AVX2-only AMD EPYC against one with AVX512-BF16), as /proc/cpuinfo's flags name them.
ISA_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")


def machine() -> dict:
    """The machine a run ran on, as a record names it: the CPU's model name, its cores, the vector
    units of ISA_FLAGS it has (empty where /proc/cpuinfo cannot be read), the system and Python."""
    model = platform.processor() or platform.machine()
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    # the first core's lines name them all: a host of this kind has one model
    names = [line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")]
    model = names[0] if names else model
    flags = next((set(line.split(":", 1)[1].split()) for line in lines if line.startswith("flags")), set())
    return {"cpu": model, "cores": os.cpu_count(), "isa": [f for f in ISA_FLAGS if f in flags],
            "system": platform.system(), "python": platform.python_version()}


def _seconds(manifest: dict) -> float | None:
    """A stage's wall time from its manifest: from when `mvpdata run` started it (the manifest's
    pipeline.started) to when its manifest was written, plus what killed runs before that one
    spent up to their last kept work (earlier_seconds; absent in manifests written before it was)."""
    try:
        a = datetime.strptime((manifest.get("pipeline") or {}).get("started") or manifest["created"], "%Y-%m-%dT%H:%M:%SZ")
        b = datetime.strptime(manifest["finished"], "%Y-%m-%dT%H:%M:%SZ")
    except (KeyError, ValueError, TypeError):
        return None
    from mvpdata.core.manifest import seconds_value

    return (b - a).total_seconds() + seconds_value(manifest.get("earlier_seconds"))


def _outcomes(resolved, stage: str) -> dict:
    """A finished eval stage's per-episode outcomes, as a record keeps them."""
    from mvpdata.core.manifest import read_manifest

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
    part = {"stage": stage, "out": str(out), "suite": params.get("suite", 1),
            "instruction": params.get("instruction", "own"), "time": params.get("time", "own"), "episodes": episodes}
    if params.get("perturb"):  # a COLOSSEUM factor (eval --perturb): the report's robustness table reads it
        part["perturb"] = params["perturb"]
    return part


def make_record(resolved, measure: str, *, study: str | None = None, row: str | None = None,
                seed: int | None = None, also: list[str] | tuple = ()) -> dict:
    """The record of a finished run of `resolved` (mvpdata.experiments.resolved.Resolved): its measure
    stage's per-episode outcomes (from its results.json), each `also` stage's, and what made them."""
    from mvpdata.core.manifest import git_commit, read_manifest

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


def record_current(rec: dict, settings_sha256: str | None) -> bool:
    """Whether a record is of the run a study resolves to now (settings_sha256; None: taken as
    such) and judged under the task suite's current version. The settings are hashed again from
    those the record keeps (mvpdata.experiments.resolved.settings_hash), so a record made before the hash
    left out how a stage runs and where outputs go stays current."""
    from mvpdata.experiments.resolved import settings_hash
    from mvpdata.sim.tasks import SUITE_VERSION

    if rec["measure"].get("suite", 1) != SUITE_VERSION:
        return False
    return settings_sha256 is None or settings_hash(rec["settings"]) == settings_sha256


def write_record(path: str | Path, record: dict, *, below: str | Path | None = None) -> Path:
    """Write a record atomically (a crash leaves the old one or none, never half of one). below:
    the results folder; no folder between it and the record, nor the record, may be a link
    (a planted results/<study>/<row> link would carry the record out of results/)."""
    from mvpdata.core.files import atomic_write

    path = Path(path)
    if below is not None:
        parts = path.relative_to(below).parts
        at = Path(below)
        for part in parts:
            at = at / part
            if at.is_symlink():
                raise StudyError(f"{at}: is a symbolic link inside {below}; mvpdata writes no record through one "
                                 "(remove it, or give --results a folder of plain folders)")
    check_record_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(record, indent=1, default=str) + "\n")
    return path


def check_record_path(path: str | Path, resolved=None) -> None:
    """Refuse a record path that would lose data: one not ending in .json, a link, a file there
    that is not a record, one inside a store or an output folder, or one that is (or lies in) an
    input or output of the run `resolved` (its pipeline file, its stages' outs and inputs)."""
    from mvpdata.core.outputs import is_mvpdata_output

    p = Path(path)
    if p.suffix != ".json":
        raise StudyError(f"{p}: a record is a .json file (results/<study>/<row>/seed-<n>.json)")
    for link in (p, p.parent, p.parent.parent):  # the record, results/<study>/<row>, results/<study>
        if link.is_symlink():
            raise StudyError(f"{link}: is a symbolic link; mvpdata writes no record through one")
    target = p.resolve()
    for folder in target.parents:
        if (folder / "zarr.json").is_file() or (folder / ".zgroup").is_file() or is_mvpdata_output(folder):
            raise StudyError(f"{p}: lies inside the store or output {folder}; a record goes outside every store")
    if p.exists():
        try:
            old = json.loads(p.read_text()) if p.is_file() else None
        except (OSError, ValueError, UnicodeDecodeError):
            old = None
        if not (isinstance(old, dict) and "record_version" in old):
            raise StudyError(f"{p}: exists and is not a study record; it is left as it is (choose another name)")
    if resolved is None:
        return
    named = [resolved.path]
    for st in resolved.stages:
        named += [v for v in [*st.args, *st.options.values()] if isinstance(v, str) and v]
    for q in named:
        qr = Path(q).resolve()
        if qr == target or qr in target.parents:
            raise StudyError(f"{p}: is {'' if qr == target else 'inside '}{q}, an input or output of the run; "
                             "a record is a new file outside them")


def record_identity(path: str | Path) -> tuple[str | None, str | None, int | None]:
    """(study, row, seed) that a path results/<study>/<row>/seed-<n>.json names."""
    p = Path(path)
    m = _RECORD.match(p.name)
    if not m:
        return None, None, None
    return p.parent.parent.name or None, p.parent.name or None, int(m.group(1))


def _check_episodes(where: str, part) -> None:
    if not isinstance(part, dict) or not isinstance(part.get("episodes"), list):
        raise StudyError(f"{where}: must be a table with a list of episodes")
    if not part["episodes"]:
        raise StudyError(f"{where}: has no episodes")
    types = {"task": (str,), "variation": (int,), "seed": (int,), "success": (bool,)}
    for i, e in enumerate(part["episodes"]):
        if not isinstance(e, dict):
            raise StudyError(f"{where}: episode {i + 1} is {e!r}, not a table")
        for key, kind in types.items():
            v = e.get(key)
            if not isinstance(v, kind) or (kind == (int,) and isinstance(v, bool)):
                raise StudyError(f"{where}: episode {i + 1}: {key} = {json.dumps(v)}: must be "
                                 + {"task": "a task name", "success": "true or false"}.get(key, "a whole number"))
    if "suite" in part and (not isinstance(part["suite"], int) or isinstance(part["suite"], bool)):
        raise StudyError(f"{where}: suite = {json.dumps(part['suite'])}: must be a whole number")


def read_record(path: str | Path) -> dict:
    """A record read and checked against the one schema records have (RECORD_VERSION): a table
    with the pipeline's description (settings_sha256), the settings, and the measure's (and each
    `also` stage's) non-empty episodes, each with task, variation, seed and a true/false success.
    Raises StudyError naming the file and the field."""
    from mvpdata.core.files import LinkRefused, read_plain

    path = Path(path)
    try:
        rec = json.loads(read_plain(path).decode("utf-8"))
    except LinkRefused as exc:
        raise StudyError(str(exc)) from None
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise StudyError(f"{path}: not a record ({exc})") from None
    if not isinstance(rec, dict):
        raise StudyError(f"{path}: not a record (a JSON table is expected, not {type(rec).__name__})")
    if rec.get("record_version") != RECORD_VERSION:
        raise StudyError(f"{path}: not a version {RECORD_VERSION} record (record_version = {rec.get('record_version')!r})")
    if not isinstance(rec.get("pipeline"), dict) or not isinstance(rec["pipeline"].get("settings_sha256"), str):
        raise StudyError(f"{path}: pipeline: must be a table with the run's settings_sha256")
    settings = rec.get("settings")
    if not isinstance(settings, dict) or not all(
            isinstance(s, dict) and isinstance(s.get("options"), dict) and isinstance(s.get("args", []), list)
            for s in settings.values()):
        raise StudyError(f"{path}: settings: must be a table of the stages' command, args and options")
    _check_episodes(f"{path}: measure", rec.get("measure"))
    also = rec.get("also", {})
    if not isinstance(also, dict):
        raise StudyError(f"{path}: also: must be a table of stages")
    for name, part in also.items():
        _check_episodes(f"{path}: also.{name}", part)
    _, row, seed = record_identity(path)
    for key, want in (("row", row), ("seed", seed)):
        if rec.get(key) is not None and rec[key] != want:
            raise StudyError(f"{path}: {key} = {json.dumps(rec[key])}, but the file is the record of {key} {want}")
    return rec


def load_records(study: Study) -> dict[tuple[str, int], dict]:
    """{(row label, seed): record} of the study's records found under its results folder (only
    the declared runs; a record of another row or seed, a name other than seed-<n>.json, a link,
    or a record that does not fit the schema is an error naming the file)."""
    out = {}
    declared = {(r.label, s) for r, s in study.runs()}
    if study.results.is_symlink():  # results/<study>, as write_record refuses it
        raise StudyError(f"{study.results}: is a symbolic link; records are read and written only as plain files "
                         "and folders")
    if not study.results.is_dir():
        return out
    for f in sorted(study.results.glob("*/seed-*.json")):
        for link in (f, f.parent):  # as write_record: no link below the results folder
            if link.is_symlink():
                raise StudyError(f"{link}: is a symbolic link inside {study.results}; records are read and written "
                                 "only as plain files and folders")
        _, row, seed = record_identity(f)
        if seed is None or f.name != f"seed-{seed}.json":
            raise StudyError(f"{f}: not a record's name (seed-<n>.json, n without leading zeros); rename or remove it")
        if (row, seed) not in declared:
            raise StudyError(f"{f}: a record of no declared run of {study.path} (row {row}, seed {seed})")
        out[(row, seed)] = read_record(f)
    return out
