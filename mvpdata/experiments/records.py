"""A study's records: the small file a finished run leaves, results/<study>/<row>/seed-<s>.json
(mvpdata.experiments.study says what it holds), made, written, checked and read back here.
`mvpdata report` reads these alone."""

from __future__ import annotations

import json
import os
import platform
import re
from datetime import datetime
from pathlib import Path

from mvpdata.experiments.study import Study, StudyError

RECORD_VERSION = 1
_RECORD = re.compile(r"seed-(\d+)\.json\Z")
#: what a record keeps of each episode (eval's results.json has more: the actions taken)
EPISODE_FIELDS = ("task", "variation", "seed", "split", "success", "steps", "error")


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
