"""Pipeline files: several mvpdata commands run in order from one TOML file, each skipped when
its output is up to date.

A pipeline file lists stages; each names an mvpdata command and its options, the fields of the
command's settings dataclass (mvpdata.configs.commands: `points = 20000` is `--points 20000`; a
flag is true or false; a list is a comma list; `args` holds positional arguments). A value "${name}" stands for the `out` of the earlier stage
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
a change upstream flows down. A stage whose out does not exist yet takes up an equal output that
another run made under another name beside it (run_pipeline(reuse=True), the default: the same
stage_sha256, and the stage's own command finds it up to date). Paths are taken relative to the
current directory.

Options can be changed for one run without editing the file: overrides {"policy": {"seed": 4,
"out": "runs/x-seed4"}} (`mvpdata run FILE --set policy.seed=4 --set policy.out=runs/x-seed4`)
replace or add those options of that stage before references are filled, so a later stage's
"${policy}" follows the new out. variants.reseed() writes the overrides of one common case: another seed
for one stage (`--reseed policy=4`), its output and those of every stage that reads it, directly
or not, renamed "<out>-seed4". That is how one committed file runs many training seeds, one after
another or as a Slurm array (scripts/slurm/seeds.sbatch); each output's manifest records the
command line it was made with.

Before anything runs (and in a dry run) the whole file is checked: only [[stage]] tables at the
top level; each stage's command exists and its table builds the command's settings (every option
one of that command's, of its type and range; paths need not exist yet: earlier stages make them);
no two stages write one output; a train mae or train policy view size fits its network's patch.
The commands are the click group handed in (mvpdata.cli passes its own); a stage runs by calling
its command's body with the settings built from its table (`command.settings`, `command.run`),
never through an argument vector: this module imports no command-line code.
"""

from __future__ import annotations

import os
import re
import shlex
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from mvpdata.configs.commands import how_of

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
    #: options whose default is true: false is written --no-<flag> on the command line
    negatable: frozenset = frozenset()
    #: the command's settings dataclass built from options and args (what the stage runs with)
    settings: object = None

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
            elif value is False and key in self.negatable:
                argv.append("--no-" + flag[2:])
            elif value is False or value is None:
                continue
            elif isinstance(value, list):
                argv += [flag, ",".join(str(v) for v in value)]
            else:
                argv += [flag, str(value)]
        return argv


def stage_tables(path: Path, doc: dict) -> list[dict]:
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


def _check_value(key: str, value) -> None:
    if control_characters(value):
        raise PipelineError(f"{key} = {value!r}: control characters (a newline, a tab) are not allowed in a value")


def settings_values(cmd, options: dict, args: list) -> dict:
    """A stage's options and positional args as the option values its command's settings take (a
    value option set to false is left at its default, as the command line leaves out its flag)."""
    from mvpdata.configs.fields import kind
    from mvpdata.configs.fields import options as fields

    opts = fields(cmd.settings)
    positional = [o for o in opts if o.positional]
    valued = {o.key for o in opts if kind(o.type) != "bool"}
    # false leaves a value option unset (a variant's `"policy.encoder" = false`: from scratch)
    values = {k: v for k, v in options.items() if not (v is False and k in valued)}
    rest = list(args)
    for o in positional:
        if not rest:
            break
        if kind(o.type) == "list":
            values[o.key], rest = rest, []
        else:
            values[o.key] = rest.pop(0)
    if rest:
        raise PipelineError(f"takes {len(positional)} positional argument(s), args gives {len(args)}")
    return values


def _negatable(cmd) -> frozenset:
    from mvpdata.configs.fields import kind
    from mvpdata.configs.fields import options as fields

    if getattr(cmd, "settings", None) is None:
        return frozenset()
    return frozenset(o.key for o in fields(cmd.settings) if kind(o.type) == "bool" and o.default is True)


def stage_settings(where: str, cmd, options: dict, args: list):
    """The command's settings dataclass built from a stage's options and args (the command line's
    own parser and checks), or PipelineError naming the stage."""
    from mvpdata.configs.fields import OptionError, build

    if getattr(cmd, "settings", None) is None:
        raise PipelineError(f"{where}: {cmd.name!r} cannot run in a pipeline file")
    if control_characters([str(a) for a in args]):
        raise PipelineError(f"{where}: args: control characters (a newline, a tab) are not allowed")
    try:
        for key, value in options.items():
            _check_value(key, value)
        return build(cmd.settings, settings_values(cmd, options, args))
    except OptionError as exc:  # named as the file writes it
        raise PipelineError(f"{where}: {exc.key} = {exc.value!r}: {exc}") from None
    except (PipelineError, ValueError, TypeError) as exc:
        raise PipelineError(f"{where}: {exc}") from None


def _check_patch_sizes(path: Path, stages: list["Stage"]) -> None:
    """A train stage whose views or policy size cannot be cut into its network's patches fails
    before the stages that would make its input (sizes read off the stages' settings)."""
    from mvpdata.configs.models import ARCHS

    by_out = {s.out: s for s in stages if s.out}
    for st in stages:
        s = st.settings
        if st.command == ["train", "policy"]:
            if s.encoder or s.init_rvt:
                continue
            arch, size, patch = s.params.arch, s.params.image_size, s.params.patch_size
        elif st.command == ["train", "mae"]:
            src = by_out.get(str(s.views))
            if src is None or src.command != ["render-views"]:
                continue
            arch, size, patch = s.arch, src.settings.params.image_size, None
        else:
            continue
        patch = patch or ARCHS[arch].img_patch_size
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


def _find_command(where: str, main, command: str):
    """The click command `command` ("train policy") names in the group main, or PipelineError."""
    cmd = main
    for w in command.split():
        sub = getattr(cmd, "commands", {}).get(w)
        if sub is None:
            known = ", ".join(sorted(getattr(cmd, "commands", {})))
            raise PipelineError(f"{where}: unknown command {command!r} ({w!r} is not one of: {known})")
        cmd = sub
    if hasattr(cmd, "commands"):
        raise PipelineError(f"{where}: {command!r} needs a subcommand ({', '.join(sorted(cmd.commands))})")
    return cmd


@dataclass
class _References:
    """Fills a stage's "${name}" references with the outs of the stages before it, noting which
    it reads (needs)."""

    where: str
    stages: dict
    later: list[str]
    drop: set[str] | frozenset
    needs: list[str] = field(default_factory=list)

    def fill(self, value):
        if isinstance(value, list):
            return [self.fill(v) for v in value]
        if not isinstance(value, str):
            return value
        return REF.sub(self.out_of, value)

    def out_of(self, m: re.Match) -> str:
        ref = m.group(1)
        if ref not in self.stages:
            if ref in self.drop:
                raise PipelineError(f"{self.where}: ${{{ref}}} is a stage left out of this run")
            why = "comes later in the file" if ref in self.later else "is not a stage of this pipeline"
            raise PipelineError(f"{self.where}: ${{{ref}}} {why}")
        if self.stages[ref].out is None:
            raise PipelineError(f"{self.where}: ${{{ref}}}: stage {ref!r} has no out")
        if ref not in self.needs:
            self.needs.append(ref)
        return self.stages[ref].out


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
    raw = stage_tables(path, read_pipeline_file(path))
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
        cmd = _find_command(where, main, command)
        if words[0] == "run":
            raise PipelineError(f"{where}: a pipeline cannot run another pipeline")
        args = table.pop("args", [])
        if not isinstance(args, list):
            raise PipelineError(f"{where}: args must be a list")
        refs = _References(where, stages, [str(t.get("name")) for t in raw[i + 1:]], drop)
        st = Stage(name=name, command=words, args=[refs.fill(a) for a in args],
                   options={k: refs.fill(v) for k, v in table.items()}, needs=refs.needs,
                   negatable=_negatable(cmd))
        st.settings = stage_settings(where, cmd, st.options, st.args)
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


def read_pipeline_file(path: Path) -> dict:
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

    cmd = _find_command(st.name, main, " ".join(st.command))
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

    def stage_sha256(self, name: str) -> str:
        """settings_hash of what one stage's output depends on: its settings and those of every
        stage it reads, directly or not (not the rest of the run): equal for an output two runs
        compute alike under two names."""
        by_name = {s.name: s for s in self.stages}
        keep, todo = set(), [name]
        while todo:
            n = todo.pop()
            if n not in keep:
                keep.add(n)
                todo += by_name[n].needs
        return settings_hash({n: v for n, v in self.settings().items() if n in keep})

    def with_out(self, main, st: Stage, out: str) -> Stage:
        """A copy of stage st writing to out (its settings rebuilt with the click group main)."""
        copy = replace(st, options=dict(st.options, out=out))
        copy.settings = _rebuilt_settings(main, f"{self.path}: stage {st.name}", copy)
        return copy

    def move_out(self, main, name: str, out: str) -> None:
        """Stage `name` now has its output at out: it and every stage that reads its old out (as
        "${name}" filled it) read out instead."""
        by_name = {s.name: s for s in self.stages}
        old = by_name[name].out
        for st in self.stages:
            if st.name == name:
                st.options["out"] = out
            elif name in st.needs:
                st.args = [_sub_out(a, old, out) for a in st.args]
                st.options = {k: (v if k == "out" else _sub_out(v, old, out)) for k, v in st.options.items()}
            else:
                continue
            st.settings = _rebuilt_settings(main, f"{self.path}: stage {st.name}", st)

    def describe(self) -> dict:
        """What a manifest records of the run that made it (the file, its variants, the changes)."""
        import hashlib

        return {"file": str(self.path), "file_sha256": hashlib.sha256(self.path.read_bytes()).hexdigest(),
                "variants": list(self.variants),
                "changes": [{"stage": c.stage, "key": c.key, "value": c.value, "by": c.by} for c in self.changes
                            if c.stage not in self.dropped],
                "dropped": list(self.dropped),
                "settings_sha256": self.settings_sha256(), "settings_hash_version": SETTINGS_HASH_VERSION}


#: a stage table's own keys, not its command's options: where its output goes and whether it runs;
#: neither enters the settings hash, and a change of either names no output after itself
TABLE_KEYS = frozenset({"out", "enabled"})


#: the version of what settings_hash covers: 2 leaves out how a stage runs and where outputs go; 3
#: reads the negative flags of older files and records as the positive options they became
SETTINGS_HASH_VERSION = 3

#: (command, old key) -> the option that replaced it, whose value is the old one's negation
NEGATED_KEYS = {("train policy", "no_augment"): "augment", ("train policy", "no_time"): "time",
                ("render-views", "no_yaw"): "yaw"}


def _positive(command: str, options: dict) -> dict:
    """options with the negative flags of older files written as the options that replaced them."""
    out = {}
    for k, v in options.items():
        new = NEGATED_KEYS.get((command, k))
        if new is None:
            out[k] = v
        elif v is not None:
            out[new] = not v
    return out



def settings_hash(settings: dict) -> str:
    """sha256 of what a run computes, from its settings ({stage: {"command", "args", "options"}},
    as Resolved.settings() gives them and a study record keeps them): every stage's command,
    arguments and options, less how it runs (its command's how options) and where its output goes (`out`), with
    each earlier stage's out written back as the "${name}" it was filled from. So a record stays
    current when output names change or a run moves to a GPU, and goes stale when anything it
    computes does."""
    import hashlib
    import json

    outs = sorted(((s["options"]["out"], n) for n, s in settings.items() if isinstance(s["options"].get("out"), str)),
                  key=lambda x: -len(x[0]))

    def unfill(v):
        for out, name in outs:  # longest first: runs/x-seed1 before runs/x
            v = _sub_out(v, out, "${" + name + "}")
        return v

    norm = {n: {"command": s["command"], "args": unfill(list(s["args"])),
                "options": {k: unfill(v) for k, v in _positive(s["command"], s["options"]).items()
                            if k not in how_of(s["command"]) and k != "out"}}
            for n, s in settings.items()}
    return hashlib.sha256(json.dumps(norm, sort_keys=True, default=str).encode()).hexdigest()


def _sub_out(value, old: str, new: str):
    """value (a string, or a list of them) with the output path old, where it stands whole, as the
    start of a path inside it (old/policy.pt) or as one item of a comma list, written new; not
    where it ends a longer path (/elsewhere/old)."""
    if isinstance(value, list):
        return [_sub_out(v, old, new) for v in value]
    if not isinstance(value, str):
        return value
    return re.sub(r"(?<![^,\s])" + re.escape(old) + r"(?=/|,|\s|\Z)", lambda _: new, value)


def _rebuilt_settings(main, where: str, st: Stage):
    """st's command's settings dataclass built again from its changed options (with_out, move_out)."""
    return stage_settings(where, _find_command(where, main, " ".join(st.command)), st.options, st.args)
