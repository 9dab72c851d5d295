"""Pipeline files: several mvpdata commands run in order from one TOML file, each skipped when
its output is up to date.

A pipeline file lists stages; each names an mvpdata command and its options, as on the command
line (`points = 20000` is `--points 20000`; `true` is a bare flag; a list is comma-joined;
`args` holds positional arguments). A value "${name}" stands for the `out` of the earlier stage
called name, which makes the order of the data explicit:

    [[stage]]
    name = "points"
    command = "build-objaverse"
    source = "builtin:pybullet"
    out = "data/points.zarr"

    [[stage]]
    name = "views"
    command = "render-views"
    points = "${points}"
    out = "data/views.zarr"

Every stage already knows when its output is up to date (its manifest records the settings and
the content hashes of its inputs), resumes an unfinished output, and by default refuses an
output made with other settings; run_pipeline(rebuild_changed=True) rebuilds those instead, so
a change upstream flows down. Paths are taken relative to the current directory.

Options can be changed for one run without editing the file: overrides {"policy": {"seed": 4,
"out": "runs/x-seed4"}} (`mvpdata run FILE --set policy.seed=4 --set policy.out=runs/x-seed4`)
replace or add those options of that stage before references are filled, so a later stage's
"${policy}" follows the new out. reseed() writes the overrides of one common case: another seed
for one stage (`--reseed policy=4`), its output and those of every stage that reads it, directly
or not, renamed "<out>-seed4". That is how one committed file runs many training seeds, one after
another or as a Slurm array (scripts/slurm/seeds.sbatch); each output's manifest records the
command line it was made with.

Before anything runs (and in a dry run) the whole file is checked: only [[stage]] tables at the
top level; each stage's command exists and every option is one of that command's, with a value of
its type (paths excepted: earlier stages make them); no two stages write one output; a train mae
or train policy view size fits its network's patch. The commands are the click group handed in
(mvpdata.cli passes its own): this module imports no command-line code.
"""

from __future__ import annotations

import re
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

REF = re.compile(r"\$\{([A-Za-z0-9_.-]+)\}")


class PipelineError(ValueError):
    """A pipeline file that cannot run: the message names the file, the stage and the reason."""


@dataclass
class Stage:
    name: str
    command: list[str]
    args: list[str] = field(default_factory=list)
    options: dict = field(default_factory=dict)
    needs: list[str] = field(default_factory=list)

    @property
    def out(self) -> str | None:
        out = self.options.get("out")
        return None if out is None else str(out)

    def argv(self) -> list[str]:
        """The command line of this stage (after `mvpdata`)."""
        argv = list(self.command) + [str(a) for a in self.args]
        for key, value in self.options.items():
            flag = "--" + key.replace("_", "-")
            if value is True:
                argv.append(flag)
            elif value is False or value is None:
                continue
            elif isinstance(value, list):
                argv += [flag, ",".join(str(v) for v in value)]
            else:
                argv += [flag, str(value)]
        return argv


def _stage_tables(path: Path, doc: dict) -> list[dict]:
    """The [[stage]] tables of a parsed file, each a table whose name (if any) is a string."""
    extra = sorted(set(doc) - {"stage", "variant"})
    raw = doc.get("stage")
    if not isinstance(raw, list) or not raw:
        raise PipelineError(f"{path}: no [[stage]] tables" + (f" (unknown top-level key(s) {', '.join(extra)})" if extra else ""))
    if extra:
        raise PipelineError(f"{path}: unknown top-level key(s) {', '.join(extra)} "
                            "(a pipeline holds [[stage]] and [variant.NAME] tables only)")
    for i, t in enumerate(raw):
        if not isinstance(t, dict):
            raise PipelineError(f"{path}: stage {i + 1} is {t!r}, not a table (write [[stage]] tables with "
                                "name = \"...\" and command = \"...\")")
        if not isinstance(t.get("name", ""), str):
            raise PipelineError(f"{path}: stage {i + 1}: name = {t['name']!r}: a stage's name is a string")
    return raw


def control_characters(value) -> bool:
    """Whether a value (a string, or a list of them) holds a control character: a newline in a
    setting would print one run as two lines of `study --print-commands`."""
    if isinstance(value, list):
        return any(control_characters(v) for v in value)
    return isinstance(value, str) and any(ord(c) < 32 or ord(c) == 127 for c in value)


def _check_value(key: str, value, p) -> None:
    """A value of the TOML type the option takes: click's own conversion accepts too much
    (int(2.5) is 2, int(True) is 1), and the stage would refuse it only after its upstream ran."""
    kind = getattr(p.type, "name", "")
    if isinstance(value, bool):
        raise PipelineError(f"{key} = {str(value).lower()}: {key} takes a value ({kind or 'text'}), not true or false")
    if kind.startswith("integer") and not isinstance(value, (int, str)):
        raise PipelineError(f"{key} = {value!r}: {key} takes a whole number")
    if control_characters(value):
        raise PipelineError(f"{key} = {value!r}: control characters (a newline, a tab) are not allowed in a value")


def _check_options(where: str, cmd, options: dict, args: list) -> None:
    """Every option a parameter of the click command, its value of the parameter's type."""
    import difflib

    params = {p.name: p for p in cmd.params}
    flags = {}
    for p in cmd.params:
        for o in getattr(p, "opts", []):
            if o.startswith("--"):
                flags[o[2:].replace("-", "_")] = p
    for key, value in options.items():
        p = flags.get(key)
        if p is None or getattr(p, "param_type_name", "") != "option":
            close = difflib.get_close_matches(key, list(flags), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise PipelineError(f"{where}: {key!r} is not an option of this command{hint}")
        if value is False or value is None:
            continue
        if getattr(p, "is_flag", False):
            if value is not True:
                raise PipelineError(f"{where}: {key} is a flag: write {key} = true")
            continue
        try:
            _check_value(key, value, p)
        except PipelineError as exc:
            raise PipelineError(f"{where}: {exc}") from None
        kind = type(p.type).__name__
        if kind in ("Path", "File"):
            continue  # may be an earlier stage's output, not there yet
        try:
            p.type.convert(",".join(map(str, value)) if isinstance(value, list) else value, p, None)
        except Exception as exc:  # click.BadParameter and the like
            raise PipelineError(f"{where}: {key} = {value!r}: {getattr(exc, 'message', exc)}") from None
    missing = [n for n, p in params.items() if getattr(p, "required", False)
               and getattr(p, "param_type_name", "") == "option" and n not in options
               and not any(o[2:].replace("-", "_") in options for o in p.opts)]
    if missing:
        raise PipelineError(f"{where}: needs {', '.join(missing)}")
    positional = [p for p in cmd.params if getattr(p, "param_type_name", "") == "argument"]
    need = sum(1 for p in positional if p.required and p.nargs == 1)
    if len(args) < need:
        raise PipelineError(f"{where}: needs {need} positional argument(s) in args (got {len(args)})")
    if not any(p.nargs < 0 for p in positional) and len(args) > sum(p.nargs for p in positional):
        raise PipelineError(f"{where}: takes {sum(p.nargs for p in positional)} positional argument(s), "
                            f"args gives {len(args)}")
    if control_characters([str(a) for a in args]):
        raise PipelineError(f"{where}: args: control characters (a newline, a tab) are not allowed")


def _check_patch_sizes(path: Path, stages: list["Stage"]) -> None:
    """A train stage whose views or policy size cannot be cut into its network's patches fails
    before the stages that would make its input."""
    from mvpdata.models.rvt import ARCHS

    by_out = {s.out: s for s in stages if s.out}
    for st in stages:
        if st.command[:1] != ["train"]:
            continue
        arch = st.options.get("arch", "small" if st.command[1:] == ["mae"] else "rvt")
        if arch not in ARCHS or st.options.get("encoder") or st.options.get("init_rvt"):
            continue
        patch = int(st.options.get("patch_size") or ARCHS[arch].img_patch_size)
        if st.command[1:] == ["policy"]:
            size = int(st.options.get("image_size", 220))
        else:
            src = by_out.get(str(st.options.get("views")))
            if src is None or src.command != ["render-views"]:
                continue
            size = int(src.options.get("image_size", 220))
        if size % patch:
            raise PipelineError(f"{path}: stage {st.name}: {size} px views do not divide into --arch {arch}'s "
                                f"{patch} px patches")


def parse_override(text: str) -> tuple[str, str, object]:
    """"STAGE.OPTION=VALUE" -> (stage, option, value). VALUE is read as a TOML value where it is
    one (4, 0.5, true, "a b") and as a plain string otherwise (runs/x-seed4, open_drawer,turn_tap);
    dashes in OPTION count as underscores, as on the command line."""
    target, eq, raw = text.partition("=")
    stage, dot, key = target.strip().partition(".")
    if not eq or not dot or not stage or not key:
        raise PipelineError(f"--set {text!r}: write STAGE.OPTION=VALUE (e.g. policy.seed=4)")
    key = key.strip().replace("-", "_")
    if key in ("name", "command"):
        raise PipelineError(f"--set {text!r}: a stage's {key} cannot be changed from the command line")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return stage, key, value


def load_pipeline(path: str | Path, commands, *, overrides: dict[str, dict] | None = None,
                  drop: set[str] | frozenset = frozenset()) -> list[Stage]:
    """Read and check a pipeline file (module docstring) against the click group `commands`.
    overrides: {stage name: {option: value}} replacing or adding options of those stages
    (parse_override reads them from "STAGE.OPTION=VALUE"); drop: names of stages left out (resolve
    drops those nothing reads any more). Returns the stages in file order with their references
    filled in."""
    main = commands
    overrides = overrides or {}
    path = Path(path)
    raw = _stage_tables(path, _read(path))
    names = [t.get("name") for t in raw]
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise PipelineError(f"{path}: --set names no stage called {', '.join(unknown)} "
                            f"(its stages: {', '.join(str(n) for n in names)})")
    stages: dict[str, Stage] = {}
    for i, table in enumerate(raw):
        table = dict(table)
        name = table.pop("name", None)
        table.update(overrides.get(name, {}))
        for flag in ("only_if_read", "enabled"):
            if not isinstance(table.get(flag, False), bool):
                raise PipelineError(f"{path}: stage {i + 1} ({name}): {flag} = true or false")
        table.pop("only_if_read", None)
        if name in drop or table.pop("enabled", True) is False:
            drop = set(drop) | {name}
            continue
        where = f"{path}: stage {i + 1}" + (f" ({name})" if name else "")
        if not name or not isinstance(name, str):
            raise PipelineError(f"{where}: needs a name")
        if name in stages:
            raise PipelineError(f"{where}: the name {name!r} is used twice")
        command = table.pop("command", None)
        if not isinstance(command, str) or not command.split():
            raise PipelineError(f"{where}: needs a command (e.g. command = \"render-views\")")
        words = command.split()
        cmd = main
        for w in words:
            sub = getattr(cmd, "commands", {}).get(w)
            if sub is None:
                known = ", ".join(sorted(getattr(cmd, "commands", {})))
                raise PipelineError(f"{where}: unknown command {command!r} ({w!r} is not one of: {known})")
            cmd = sub
        if hasattr(cmd, "commands"):
            raise PipelineError(f"{where}: {command!r} needs a subcommand ({', '.join(sorted(cmd.commands))})")
        if words[0] == "run":
            raise PipelineError(f"{where}: a pipeline cannot run another pipeline")
        args = table.pop("args", [])
        if not isinstance(args, list):
            raise PipelineError(f"{where}: args must be a list")
        needs: list[str] = []

        def fill(value):
            if isinstance(value, list):
                return [fill(v) for v in value]
            if not isinstance(value, str):
                return value

            def sub(m):
                ref = m.group(1)
                if ref not in stages:
                    if ref in drop:
                        raise PipelineError(f"{where}: ${{{ref}}} is a stage left out of this run")
                    later = any(t.get("name") == ref for t in raw[i + 1:])
                    why = "comes later in the file" if later else "is not a stage of this pipeline"
                    raise PipelineError(f"{where}: ${{{ref}}} {why}")
                if stages[ref].out is None:
                    raise PipelineError(f"{where}: ${{{ref}}}: stage {ref!r} has no out")
                if ref not in needs:
                    needs.append(ref)
                return stages[ref].out

            return REF.sub(sub, value)

        st = Stage(name=name, command=words, args=[fill(a) for a in args],
                   options={k: fill(v) for k, v in table.items()}, needs=needs)
        _check_options(where, cmd, st.options, st.args)
        stages[name] = st
    outs: dict[str, str] = {}
    for st in stages.values():
        if st.out is None:
            continue
        key = str(Path(st.out).resolve())
        if key in outs:
            raise PipelineError(f"{path}: stages {outs[key]} and {st.name} both write {st.out}")
        outs[key] = st.name
    result = list(stages.values())
    _check_patch_sizes(path, result)
    return result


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
    cmd = commands
    for w in by_name[stage].command:
        cmd = cmd.commands[w]
    param = next((p for p in cmd.params if p.name == "seed"), None)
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



#: options that say how a stage runs, not what it makes: a change of one renames no output, and
#: (but out and enabled) none enters the settings hash (settings_hash)
RUNTIME_KEYS = frozenset({"out", "device", "workers", "quiet", "overwrite", "log_every", "ckpt_every", "enabled"})
HOW_KEYS = RUNTIME_KEYS - {"out", "enabled"}
#: the version of what settings_hash covers: 2 leaves out how a stage runs and where outputs go
SETTINGS_HASH_VERSION = 2
_LABEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*\Z")
_SEED_LABEL = re.compile(r"seed\d")


def settings_hash(settings: dict) -> str:
    """sha256 of what a run computes, from its settings ({stage: {"command", "args", "options"}},
    as Resolved.settings() gives them and a study record keeps them): every stage's command,
    arguments and options, less how it runs (HOW_KEYS) and where its output goes (`out`), with
    each earlier stage's out written back as the "${name}" it was filled from. So a record stays
    current when output names change or a run moves to a GPU, and goes stale when anything it
    computes does."""
    import hashlib
    import json

    outs = sorted(((s["options"]["out"], n) for n, s in settings.items() if isinstance(s["options"].get("out"), str)),
                  key=lambda x: -len(x[0]))

    def unfill(v):
        if isinstance(v, list):
            return [unfill(x) for x in v]
        if not isinstance(v, str):
            return v
        for out, name in outs:  # longest first: runs/x-seed1 before runs/x
            v = re.sub(re.escape(out) + r"(?=/|\Z)", "${" + name + "}", v)
        return v

    norm = {n: {"command": s["command"], "args": unfill(list(s["args"])),
                "options": {k: unfill(v) for k, v in s["options"].items() if k not in HOW_KEYS and k != "out"}}
            for n, s in settings.items()}
    return hashlib.sha256(json.dumps(norm, sort_keys=True, default=str).encode()).hexdigest()


@dataclass
class Change:
    """One setting a run changes: stage.key = value, given by `by` ("variant NAME", "--set",
    "--reseed"), naming the outputs it touches with `label` (None: renames nothing)."""
    stage: str
    key: str
    value: object
    by: str
    label: str | None


@dataclass
class Resolved:
    """A pipeline file with variants, --set changes and reseeds applied: the stages as they run."""
    path: Path
    stages: list[Stage]
    variants: list[str]
    changes: list[Change]
    labels: dict[str, list[str]]  # per stage: the labels its output name carries
    dropped: list[str] = field(default_factory=list)  # stages nothing reads under these changes

    def settings(self) -> dict:
        """{stage: {"command", "args", "options"}}: everything the run's outputs depend on, as run."""
        return {s.name: {"command": " ".join(s.command), "args": list(s.args), "options": dict(s.options)}
                for s in self.stages}

    def settings_sha256(self) -> str:
        """settings_hash of this run's settings."""
        return settings_hash(self.settings())

    def describe(self) -> dict:
        """What a manifest records of the run that made it (the file, its variants, the changes)."""
        import hashlib

        return {"file": str(self.path), "file_sha256": hashlib.sha256(self.path.read_bytes()).hexdigest(),
                "variants": list(self.variants),
                "changes": [{"stage": c.stage, "key": c.key, "value": c.value, "by": c.by} for c in self.changes
                            if c.stage not in self.dropped],
                "dropped": list(self.dropped),
                "settings_sha256": self.settings_sha256(), "settings_hash_version": SETTINGS_HASH_VERSION}


def _read(path: Path) -> dict:
    if path.is_dir():
        raise PipelineError(f"{path}: is a folder, not a pipeline file (e.g. pipelines/default.toml)")
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise PipelineError(f"{path}: no such pipeline file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise PipelineError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise PipelineError(f"{path}: cannot be read ({exc.strerror})") from None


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
    return {t.get("name"): str(t.get("command", "")) for t in _stage_tables(path, _read(path))}


def variant_names(path: str | Path) -> dict[str, str]:
    """{variant name: its `about` line ("" if none)} of a pipeline file, in file order."""
    doc = _read(Path(path))
    return {k: str(v.get("about", "")) if isinstance(v, dict) else "" for k, v in doc.get("variant", {}).items()}


def set_label(stage: str, key: str, value) -> str:
    """The label a --set change gives the outputs it renames: "policy.steps2400". The stage is
    named (policy.steps and mae.steps are other settings), and a value whose characters are not
    all letters, digits and dots gets the first 8 hex digits of its sha256 too, so that values
    which read alike (-3 and 3, runs/mae_1 and runs/mae-1) never share a name."""
    import hashlib
    import json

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
    the stages upstream are shared. A change of how a stage runs (RUNTIME_KEYS: device, workers,
    ...) renames nothing, nor does a change that leaves a setting as it was (seed 0 of a file whose
    seed is 0: the file's own outputs), nor a change of a stage that does not run. An explicit out
    is taken as given. Unknown variants, stages and options, values of the wrong type and a
    setting changed twice by --set or --reseed are refused before anything runs."""
    path = Path(path)
    doc = _read(path)
    tables = {t.get("name"): t for t in _stage_tables(path, doc)}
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
        base = tables[c.stage].get(c.key, tables[c.stage].get(c.key.replace("_", "-"), getattr(param, "default", None)))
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
            if c.stage == name and c.key in overrides.get(name, {}) and c.key not in RUNTIME_KEYS \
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
    """The click parameter a change sets (None for args, enabled, only_if_read), or a PipelineError
    naming the stage or option that does not exist."""
    if stage not in tables:
        raise PipelineError(f"{path}: {where} names no stage called {stage!r}{_suggest(stage, tables)} "
                            f"(its stages: {', '.join(str(n) for n in tables)})")
    command = tables[stage].get("command")
    if not isinstance(command, str):
        raise PipelineError(f"{path}: stage {stage} needs a command (e.g. command = \"render-views\")")
    cmd = _command(commands, command.split())
    if cmd is None or key in ("args", "enabled", "only_if_read"):
        return None  # load_pipeline names a bad command and checks the positional arguments
    flags = {o[2:].replace("-", "_"): p for p in cmd.params for o in getattr(p, "opts", []) if o.startswith("--")}
    if key not in flags or getattr(flags[key], "param_type_name", "") != "option":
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
                 dry_run: bool = False, overrides: dict[str, dict] | None = None, resolved: Resolved | None = None,
                 echo=print) -> list[StageRun]:
    """Run the stages of a pipeline file in order with the click group `commands`; stop at the
    first that fails.

    only: run just these stages (their inputs must exist). rebuild_changed: rebuild outputs made
    with other settings or inputs instead of stopping at them. overrides: as load_pipeline's;
    resolved: the file as resolve() gave it (variants, --set, reseeds), whose description every
    output's manifest records under "pipeline". Returns one record per stage."""
    from mvpdata.core.manifest import pipeline_context
    from mvpdata.core.outputs import replace_changed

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
            if notes:
                echo("    changed: " + "; ".join(notes))
            runs.append(StageRun(st.name, "skipped", 0.0, "dry run"))
            continue
        before = _manifest_state(st)
        t = time.perf_counter()
        saved_argv = sys.argv
        sys.argv = ["mvpdata", *argv]  # manifests record the stage's own command line
        token = pipeline_context.set(dict(described, stage=st.name,
                                          started=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())))
        try:
            if rebuild_changed:
                with replace_changed():
                    main.main(args=argv, prog_name="mvpdata", standalone_mode=False)
            else:
                main.main(args=argv, prog_name="mvpdata", standalone_mode=False)
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
        except Exception as exc:  # click usage errors and the like
            echo(f"[{st.name}] error: {exc}")
            code = 1
        finally:
            sys.argv = saved_argv
            pipeline_context.reset(token)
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
