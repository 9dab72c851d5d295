"""What a run of a pipeline file changes and what its outputs are called: variants, `--set`,
`--reseed` (resolve), the labels they give the outputs they rename, and the hash of the settings
a run computes (settings_hash), which a study record keeps."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

from mvpdata.configs.commands import how_of
from mvpdata.experiments.pipeline import REF, PipelineError, load_pipeline, read_pipeline_file, stage_tables
from mvpdata.experiments.resolved import TABLE_KEYS, Change, Resolved

_SUFFIXED = (".zarr", ".png", ".json", ".jsonl", ".pt", ".npz")



def _suffixed(out: str, suffix: str) -> str:
    p = Path(out)
    if p.suffix in _SUFFIXED:
        return str(p.with_name(p.stem + suffix + p.suffix))
    return out.rstrip("/") + suffix



def reseed(path: str | Path, commands, stage: str, seed: int) -> tuple[dict[str, dict], list[str]]:
    """The overrides that run stage `stage` of a pipeline file with `seed`, and the names of the
    stages they touch (that stage and every later one that reads its output, directly or not).

    Their outputs are renamed as resolve() names them ("x.zarr" -> "x-seed<seed>.<stage>.zarr"), so each seed
    keeps its own runs beside the file's; the stages before it (data, a pretrained encoder) are
    shared. A seed equal to the file's own gives no overrides: the file's outputs, as committed."""
    stages = load_pipeline(path, commands)
    by_name = {s.name: s for s in stages}
    if stage not in by_name:
        raise PipelineError(f"{path}: --reseed names no stage called {stage} (its stages: {', '.join(by_name)})")
    from mvpdata.configs.fields import options

    param = next((o for o in options(type(by_name[stage].settings)) if o.key == "seed"), None)
    if param is None:
        raise PipelineError(f"{path}: stage {stage} (mvpdata {' '.join(by_name[stage].command)}) takes no --seed")
    touched = [stage]
    for st in stages:
        if st.name not in touched and any(n in touched for n in st.needs):
            touched.append(st.name)
    if int(by_name[stage].options.get("seed", param.default)) == seed:
        return {}, touched
    overrides: dict[str, dict] = {stage: {"seed": seed}}
    renamed = {st.name: st.out for st in resolve(path, commands, reseeds=[(stage, seed)]).stages}
    for name in touched:  # the names `mvpdata run --reseed` gives them
        if by_name[name].out is not None:
            overrides.setdefault(name, {})["out"] = renamed[name]
    return overrides, touched



_LABEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*\Z")



_SEED_LABEL = re.compile(r"seed\d")



def _suggest(word: str, known) -> str:
    import difflib

    close = difflib.get_close_matches(word, list(known), n=1, cutoff=0.5)
    return f" (did you mean {close[0]!r}?)" if close else ""



def _command(commands, words: list[str]):
    cmd = commands
    for w in words:
        cmd = getattr(cmd, "commands", {}).get(w)
        if cmd is None:
            return None
    return cmd



def stage_commands(path: str | Path) -> dict[str, str]:
    """{stage name: its command} of a pipeline file, every stage enabled or not, in file order."""
    path = Path(path)
    return {t.get("name"): str(t.get("command", "")) for t in stage_tables(path, read_pipeline_file(path))}



def variant_names(path: str | Path) -> dict[str, str]:
    """{variant name: its `about` line ("" if none)} of a pipeline file, in file order."""
    doc = read_pipeline_file(Path(path))
    return {k: str(v.get("about", "")) if isinstance(v, dict) else "" for k, v in doc.get("variant", {}).items()}



def set_label(stage: str, key: str, value) -> str:
    """The label a --set change gives the outputs it renames: "policy.steps2400". The stage is
    named (policy.steps and mae.steps are other settings), and a value whose characters are not
    all letters, digits and dots gets the first 8 hex digits of its sha256 too, so that values
    which read alike (-3 and 3, runs/mae_1 and runs/mae-1) never share a name."""

    raw = "" if value is True else str(value)
    text = re.sub(r"[^A-Za-z0-9.]+", "_", raw).strip("_")
    if text != raw:
        text += "_" + hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()[:8]
    return f"{stage}.{key.replace('_', '')}{text}"



def _render_labels(tags: list, order: list, stages: list[str]) -> list[str]:
    """A stage's labels in the order of the run's changes (order: a change's label, or ("seed", N)
    for the reseeds to seed N): variants by name, --set changes by set_label, and the reseeds of
    each seed grouped with the stages they reseed ("seed3.demos+policy"; tags hold those as
    (stage, N)), so that reseeding the MAE and reseeding the policy never share a name."""
    out: list[str] = []
    for key in order:
        if isinstance(key, tuple):
            reseeded = [t[0] for t in tags if isinstance(t, tuple) and t[1] == key[1]]
            if reseeded:
                out.append(f"seed{key[1]}." + "+".join(sorted(reseeded, key=stages.index)))
        elif key in tags:
            out.append(key)
    return out



def resolve(path: str | Path, commands, *, variants=(), sets=(), reseeds=()) -> Resolved:
    """A pipeline file as one run runs it: its [variant.NAME] tables `variants` applied in order,
    then `sets` ((stage, option, value), as parse_override reads "--set STAGE.OPTION=VALUE"), then
    `reseeds` ((stage, seed): that stage's --seed).

    Every stage whose settings change, and every stage that reads its output directly or not,
    writes to its out renamed after the changes, in the order given: "runs/policy" with variant
    5demos and policy's seed 3 becomes "runs/policy-5demos-seed3.policy" ("x.zarr" ->
    "x-5demos-seed3.policy.zarr"); a --set names itself by set_label ("policy.steps2400"). Two
    runs with different settings never share an output name, a rerun finds its own outputs, and
    the stages upstream are shared. A change of how a stage runs (its command's how options: device,
    workers, ...) renames nothing, nor does a change that leaves a setting as it was (seed 0 of a file whose
    seed is 0: the file's own outputs), nor a change of a stage that does not run. An explicit out
    is taken as given. Unknown variants, stages and options, values of the wrong type and a
    setting changed twice by --set or --reseed are refused before anything runs."""
    path = Path(path)
    doc = read_pipeline_file(path)
    tables = {t.get("name"): t for t in stage_tables(path, doc)}
    declared = doc.get("variant", {})
    if not isinstance(declared, dict) or not all(isinstance(v, dict) for v in declared.values()):
        raise PipelineError(f"{path}: variants are tables: [variant.NAME] with \"stage.option\" = value lines")
    for name in declared:
        if not _LABEL.match(name) or _SEED_LABEL.match(name):
            raise PipelineError(f"{path}: variant name {name!r}: letters, digits, '_', '-' only, and not seed<N> "
                                "(it names outputs beside --set and --reseed labels)")
    changes = _changes(path, commands, tables, declared, variants, sets, reseeds)
    overrides: dict[str, dict] = {}
    final = {(c.stage, c.key): c for c in changes}  # the last change of a setting holds
    for c in final.values():
        param = _option(path, commands, tables, c.by, c.stage, c.key)
        default = getattr(param, "default", None)
        default = ",".join(map(str, default)) if isinstance(default, tuple) else default  # as the command line shows it
        base = tables[c.stage].get(c.key, tables[c.stage].get(c.key.replace("_", "-"), default))
        if c.key != "out" and _same(c.value, base):
            continue
        overrides.setdefault(c.stage, {})[c.key] = c.value
    dropped = _dropped(tables, overrides)
    # the labels: a kept stage's own changes, then those of every kept stage it reads
    order: list = []
    for c in changes:
        key = ("seed", c.value) if c.by == "--reseed" else c.label
        if key is not None and key not in order:
            order.append(key)
    tags: dict[str, list] = {}
    for name, table in tables.items():
        if name in dropped:
            continue
        got = []
        for c in final.values():
            if c.stage == name and c.key in overrides.get(name, {}) and c.key not in TABLE_KEYS \
                    and c.key not in how_of(str(table.get("command", ""))) \
                    and c.label is not None and (c.by == "--reseed" or c.label not in got):
                got.append((name, c.value) if c.by == "--reseed" else c.label)
        for r in _reads(table, overrides.get(name, {})):
            got += [t for t in tags.get(r, []) if t not in got]
        tags[name] = got
        labels = _render_labels(got, order, list(tables))
        out = table.get("out")
        if labels and out is not None and "out" not in overrides.get(name, {}):
            overrides.setdefault(name, {})["out"] = _suffixed(str(out), "-" + "-".join(labels))
    stages = load_pipeline(path, commands, overrides=overrides, drop=dropped)
    return Resolved(path, stages, list(variants), changes,
                    {n: _render_labels(t, order, list(tables)) for n, t in tags.items()}, sorted(dropped, key=list(tables).index))



def _same(value, base) -> bool:
    """Whether a change leaves a setting as it was (2 and 2.0 alike; True and 1 not)."""
    if value == base and type(value) is type(base):
        return True
    num = (int, float)
    return (isinstance(base, num) and isinstance(value, num) and not isinstance(base, bool)
            and not isinstance(value, bool) and float(value) == float(base))



def _option(path: Path, commands, tables: dict, where: str, stage: str, key: str):
    """The option of the stage's command settings a change sets (None for args, enabled,
    only_if_read), or a PipelineError naming the stage or option that does not exist."""
    if stage not in tables:
        raise PipelineError(f"{path}: {where} names no stage called {stage!r}{_suggest(stage, tables)} "
                            f"(its stages: {', '.join(str(n) for n in tables)})")
    command = tables[stage].get("command")
    if not isinstance(command, str):
        raise PipelineError(f"{path}: stage {stage} needs a command (e.g. command = \"render-views\")")
    cmd = _command(commands, command.split())
    if cmd is None or key in ("args", "enabled", "only_if_read"):
        return None  # load_pipeline names a bad command and checks the positional arguments
    from mvpdata.configs.fields import options

    flags = {o.key: o for o in options(cmd.settings) if not o.positional} if getattr(cmd, "settings", None) else {}
    if key not in flags:
        raise PipelineError(f"{path}: {where}: {key!r} is not an option of stage {stage} "
                            f"(mvpdata {command}){_suggest(key, flags)}")
    return flags[key]



def _changes(path: Path, commands, tables: dict, declared: dict, variants, sets, reseeds) -> list[Change]:
    """The changes of one run, in order: the variants', then --set's, then --reseed's."""
    changes: list[Change] = []
    for v in variants:
        if v not in declared:
            known = ", ".join(declared) or "none"
            raise PipelineError(f"{path}: no variant called {v!r}{_suggest(v, declared)} (its variants: {known})")
        for target, value in declared[v].items():
            if target == "about":
                continue
            stage, dot, key = target.partition(".")
            if not dot:
                raise PipelineError(f"{path}: variant {v}: {target!r}: write \"stage.option\" = value")
            key = key.replace("-", "_")
            _option(path, commands, tables, f"variant {v}", stage, key)
            changes.append(Change(stage, key, value, f"variant {v}", v))
    seen: set[tuple[str, str]] = set()
    for stage, key, value in sets:
        if (stage, key) in seen:
            raise PipelineError(f"{path}: --set {stage}.{key} is given twice; give each setting once")
        seen.add((stage, key))
        _option(path, commands, tables, f"--set {stage}.{key}", stage, key)
        changes.append(Change(stage, key, value, "--set", set_label(stage, key, value)))
    again: set[str] = set()
    for stage, seed in reseeds:
        if stage in again:
            raise PipelineError(f"{path}: --reseed {stage} is given twice; give each stage's seed once")
        again.add(stage)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise PipelineError(f"{path}: --reseed {stage}={seed}: a seed is a whole number from 0")
        try:
            _option(path, commands, tables, f"--reseed {stage}={seed}", stage, "seed")
        except PipelineError as exc:
            if stage not in tables or not isinstance(tables[stage].get("command"), str):
                raise
            raise PipelineError(f"{path}: --reseed: stage {stage} (mvpdata {tables[stage]['command']}) takes no --seed") from exc
        changes.append(Change(stage, "seed", seed, "--reseed", f"seed{seed}"))
    return changes



def _refs(value) -> set[str]:
    if isinstance(value, list):
        return set().union(*(_refs(v) for v in value)) if value else set()
    return set(REF.findall(value)) if isinstance(value, str) else set()



def _reads(table: dict, overrides: dict) -> set[str]:
    """The stages a stage reads under these overrides."""
    merged = {**table, **overrides}
    return set().union(*(_refs(v) for k, v in merged.items() if k not in ("name", "command") and v is not False))



def _dropped(tables: dict, overrides: dict[str, dict]) -> set[str]:
    """The stages not run: disabled ones, and those something reads in the file (or marked
    only_if_read) that no kept stage reads under these changes (a variant that drops the encoder
    drops its pretraining)."""
    read_in_file = set().union(*(_refs(v) for t in tables.values() for k, v in t.items() if k not in ("name", "command")))
    kept: set[str] = set()
    for name in reversed(list(tables)):
        if {**tables[name], **overrides.get(name, {})}.get("enabled", True) is False:
            continue
        if not (name in read_in_file or tables[name].get("only_if_read")) or any(
                name in _reads(tables[n], overrides.get(n, {})) for n in kept):
            kept.add(name)
    return {n for n in tables if n not in kept}
