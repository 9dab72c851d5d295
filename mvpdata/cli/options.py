"""The command line generated from the settings dataclasses (mvpdata.configs): one click option
(or argument) per field, its flag, type, default, range and help read from the field, never
written again here. A command is declared by its settings class and a body that takes one
instance of it; the pipeline runner calls the same body with the instance it builds from a stage
table (`command.settings`, `command.run`), so a pipeline runs what the command line runs, without
an argument vector."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Callable, get_args

import click

from mvpdata.cli.common import fail
from mvpdata.configs.fields import Option, OptionError, build, kind, options, plain_type


def _shown(o: Option) -> Any:
    if isinstance(o.default, tuple):
        return ",".join(map(str, o.default))
    return o.default


def click_param(o: Option) -> click.Parameter:
    """The click option (or argument) of one setting."""
    m, k = o.meta, kind(o.type)
    lo, hi = m.get("min"), m.get("max")
    if k == "int":
        ctype = click.IntRange(lo, hi, min_open=m.get("min_open", False), max_open=m.get("max_open", False)) \
            if lo is not None or hi is not None else click.INT
    elif k == "float":
        ctype = click.FloatRange(lo, hi, min_open=m.get("min_open", False), max_open=m.get("max_open", False)) \
            if lo is not None or hi is not None else click.FLOAT
    elif k == "path":
        ctype = click.Path(exists=m.get("exists", False), file_okay=m.get("file_okay", True),
                           dir_okay=m.get("dir_okay", True), path_type=Path)
    elif k == "choice":
        ctype = click.Choice(list(get_args(plain_type(o.type)[0])))
    else:  # str, a comma list, one number or three: build() reads the text
        ctype = click.STRING
    if o.positional:
        many = k == "list"
        return click.Argument([o.key], type=ctype, nargs=-1 if many else 1, required=o.required)
    if k == "bool":
        return click.Option([f"--{o.flag}/--no-{o.flag}", o.key], default=o.default, show_default=True,
                            help=m.get("help") or None)
    if m.get("repeat"):
        return click.Option([f"--{o.flag}", o.key], multiple=True, help=m.get("help") or None, metavar=m.get("metavar"))
    default = None if o.required else _shown(o)
    return click.Option([f"--{o.flag}", o.key], type=ctype, default=default, required=o.required,
                        show_default=default is not None, help=m.get("help") or None, metavar=m.get("metavar"))


def settings_command(group: click.Group, name: str, settings: type) -> Callable:
    """Decorator: `body(settings)` becomes the command `name` of group, its options generated from
    the settings class. The command keeps both (`.settings`, `.run`) for the pipeline runner."""

    def deco(body: Callable[[Any], None]) -> Callable[[Any], None]:
        def callback(**values):
            given = {k: (list(v) if isinstance(v, tuple) else v) for k, v in values.items()}
            try:
                s = build(settings, given)
            except OptionError as exc:  # a value the option cannot take: exit 2, as click's own usage errors
                click.echo(f"mvpdata: error: {exc}", err=True)
                sys.exit(2)
            except ValueError as exc:  # the settings' own checks (two options that disagree, ...)
                fail(exc)
            body(s)

        cmd = click.Command(name, callback=callback, params=[click_param(o) for o in options(settings)],
                            help=body.__doc__, context_settings=group.context_settings)
        cmd.settings, cmd.run = settings, body
        group.add_command(cmd)
        return body

    return deco

