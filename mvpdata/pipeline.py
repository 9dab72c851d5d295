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


def load_pipeline(path: str | Path) -> list[Stage]:
    """Read and check a pipeline file: known commands, unique names, references to earlier stages
    that have an `out`. Returns the stages in file order with their references filled in."""
    from mvpdata.cli import main

    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise PipelineError(f"{path}: no such pipeline file") from None
    except tomllib.TOMLDecodeError as exc:
        raise PipelineError(f"{path}: not valid TOML: {exc}") from None
    raw = doc.get("stage")
    if not isinstance(raw, list) or not raw:
        raise PipelineError(f"{path}: no [[stage]] tables")
    stages: dict[str, Stage] = {}
    for i, table in enumerate(raw):
        table = dict(table)
        name = table.pop("name", None)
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

        stages[name] = Stage(name=name, command=words, args=[fill(a) for a in args],
                             options={k: fill(v) for k, v in table.items()}, needs=needs)
    return list(stages.values())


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


def run_pipeline(path: str | Path, *, only: list[str] | None = None, rebuild_changed: bool = False,
                 dry_run: bool = False, echo=print) -> list[StageRun]:
    """Run the stages of a pipeline file in order; stop at the first that fails.

    only: run just these stages (their inputs must exist). rebuild_changed: rebuild outputs made
    with other settings or inputs instead of stopping at them. Returns one record per stage."""
    from mvpdata.cli import main
    from mvpdata.parallel import replace_changed

    stages = load_pipeline(path)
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
