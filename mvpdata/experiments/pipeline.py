"""Pipeline files: several mvpdata commands run in order from one TOML file, each skipped when
its output is up to date.

A pipeline file lists stages; each names an mvpdata command and its options, the fields of the
command's settings dataclass (mvpdata.configs.commands: `points = 20000` is `--points 20000`; a
flag is true or false; a list is a comma list; `args` holds positional arguments). A value "${name}" stands for the `out` of the earlier stage
called name, which makes the order of the data explicit; a value "${vars.NAME}" stands for the
file's [vars] table's NAME (fill_vars: one setting several stages share, written once):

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
output made with other settings; runner.run_pipeline(rebuild_changed=True) rebuilds those instead, so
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

import re
import sys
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
                            "(a pipeline holds [[stage]], [variant.NAME] and [vars] tables only)")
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


def find_command(where: str, main, command: str):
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
        cmd = find_command(where, main, command)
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
    """A pipeline file parsed, its [vars] written into its stage and variant tables (fill_vars)."""
    if path.is_dir():
        raise PipelineError(f"{path}: is a folder, not a pipeline file (e.g. pipelines/default.toml)")
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise PipelineError(f"{path}: no such pipeline file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise PipelineError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise PipelineError(f"{path}: cannot be read ({exc.strerror})") from None
    return fill_vars(path, doc)


#: "${vars.NAME}": a value of the file's [vars] table
VAR = re.compile(r"\$\{vars\.([^}]*)\}")
_VAR_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


def fill_vars(path: Path, doc: dict) -> dict:
    """doc with its [vars] table (NAME = a string, number or true/false) written into every stage
    and variant value that names one: a value that is "${vars.NAME}" alone becomes the value itself
    (66 stays a number), one inside a longer string its text. So one setting shared by several
    stages (the views' size: render-views and train policy) is written once. The table is the
    file's alone: nothing changes it for one run (a variant or --set changes a stage's option),
    so every output name still follows the stage settings it was made with."""
    table = doc.pop("vars", {})
    if not isinstance(table, dict):
        raise PipelineError(f"{path}: vars = {table!r}: write a [vars] table of NAME = value lines")
    for name, value in table.items():
        if not _VAR_NAME.match(name):
            raise PipelineError(f"{path}: [vars] {name!r}: a name is a letter, then letters, digits or '_'")
        if not isinstance(value, (str, int, float, bool)):
            raise PipelineError(f"{path}: [vars] {name} = {value!r}: a string, a number, true or false")

    def value_of(m: re.Match):
        if m.group(1) not in table:
            known = ", ".join(table) or "none"
            raise PipelineError(f"{path}: ${{vars.{m.group(1)}}}: no such value in its [vars] table (its values: {known})")
        return table[m.group(1)]

    def fill(value):
        if isinstance(value, list):
            return [fill(v) for v in value]
        if isinstance(value, dict):
            return {k: fill(v) for k, v in value.items()}
        if not isinstance(value, str) or "${vars." not in value:
            return value
        whole = VAR.fullmatch(value)
        return value_of(whole) if whole else VAR.sub(lambda m: _text(value_of(m)), value)

    return {k: fill(v) if k in ("stage", "variant") else v for k, v in doc.items()}


def _text(value) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)  # as TOML writes it
