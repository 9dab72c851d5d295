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


def load_pipeline(path: str | Path, commands, *, overrides: dict[str, dict] | None = None) -> list[Stage]:
    """Read and check a pipeline file (module docstring) against the click group `commands`.
    overrides: {stage name: {option: value}} replacing or adding options of those stages
    (parse_override reads them from "STAGE.OPTION=VALUE"). Returns the stages in file order with
    their references filled in."""
    main = commands
    overrides = overrides or {}
    path = Path(path)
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
    extra = sorted(set(doc) - {"stage"})
    raw = doc.get("stage")
    if not isinstance(raw, list) or not raw:
        raise PipelineError(f"{path}: no [[stage]] tables" + (f" (unknown top-level key(s) {', '.join(extra)})" if extra else ""))
    if extra:
        raise PipelineError(f"{path}: unknown top-level key(s) {', '.join(extra)} (a pipeline holds [[stage]] tables only)")
    names = [t.get("name") for t in raw if isinstance(t, dict)]
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise PipelineError(f"{path}: --set names no stage called {', '.join(unknown)} "
                            f"(its stages: {', '.join(str(n) for n in names)})")
    stages: dict[str, Stage] = {}
    for i, table in enumerate(raw):
        table = dict(table)
        name = table.pop("name", None)
        table.update(overrides.get(name, {}))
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

    Their outputs are renamed "<out>-seed<seed>" ("x.zarr" -> "x-seed<seed>.zarr"), so each seed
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
    for name in touched:
        if by_name[name].out is not None:
            overrides.setdefault(name, {})["out"] = _suffixed(by_name[name].out, f"-seed{seed}")
    return overrides, touched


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
                 dry_run: bool = False, overrides: dict[str, dict] | None = None, echo=print) -> list[StageRun]:
    """Run the stages of a pipeline file in order with the click group `commands`; stop at the
    first that fails.

    only: run just these stages (their inputs must exist). rebuild_changed: rebuild outputs made
    with other settings or inputs instead of stopping at them. overrides: as load_pipeline's.
    Returns one record per stage."""
    from mvpdata.outputs import replace_changed

    main = commands
    stages = load_pipeline(path, commands, overrides=overrides)
    if only:
        unknown = sorted(set(only) - {s.name for s in stages})
        if unknown:
            raise PipelineError(f"{path}: no stage called {', '.join(unknown)}")
    runs: list[StageRun] = []
    failed = False
    for st in stages:
        if (only and st.name not in only) or failed:
            runs.append(StageRun(st.name, "skipped", 0.0))
            continue
        argv = st.argv()
        echo(f"[{st.name}] mvpdata {shlex.join(argv)}")
        if dry_run:
            runs.append(StageRun(st.name, "skipped", 0.0, "dry run"))
            continue
        before = _manifest_state(st)
        t = time.perf_counter()
        saved_argv = sys.argv
        sys.argv = ["mvpdata", *argv]  # manifests record the stage's own command line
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
