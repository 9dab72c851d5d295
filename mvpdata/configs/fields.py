"""What the command line and pipeline files need to know of a setting beyond its type and default:
its help text, its flag, its range. A settings dataclass declares each field with `setting(...)`
(or `nested(...)` for a settings dataclass inside it, whose fields become options of their own);
`options(cls)` lists the options a command of that dataclass takes, flattened; `build(cls,
values)` makes the dataclass from option values, checking each against its field's type and range,
whether the values come from the command line (mvpdata.cli.options generates its options from
`options`) or from a pipeline file's stage table. One parser, one check, one default.

Types a setting may have: int, float, bool, str, Path, a Literal of str (choices), tuple[str, ...]
or tuple[int, ...] (a comma list on the command line, a list or comma string in a file), float |
tuple[float, float, float] (one number or three), and any of these | None.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import types
import typing
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

from mvpdata.configs.indices import parse_indices


def setting(default: Any = dataclasses.MISSING, *, help: str = "", flag: str | None = None,
            min: float | None = None, max: float | None = None, min_open: bool = False, max_open: bool = False,
            metavar: str | None = None, positional: bool = False, exists: bool = False, file_okay: bool = True,
            dir_okay: bool = True, option: bool = True, required: bool = False, repeat: bool = False,
            how: bool = False) -> Any:
    """A field of a settings dataclass. flag: the option's name without "--" (default: the field's
    name with "-" for "_"); min/max: its range (min_open/max_open: excluded); positional: a
    command-line argument (a pipeline file's `args`); exists/file_okay/dir_okay: the command
    line checks the path (a pipeline cannot: earlier stages make it); option=False: not an option
    (set by the command from others); required: no default, the option must be given; repeat: a
    tuple option given once per item on the command line (`--set a=1 --set b=2`); how: says how
    the command runs, not what it computes (workers, device, a progress bar): a change of it
    renames no output and enters no settings hash, and `study --set` may change it (how_keys)."""
    meta = {"help": help, "flag": flag, "min": min, "max": max, "min_open": min_open, "max_open": max_open,
            "metavar": metavar, "positional": positional, "exists": exists, "file_okay": file_okay,
            "dir_okay": dir_okay, "option": option, "required": required or default is dataclasses.MISSING,
            "repeat": repeat, "how": how}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def nested(cls: type, *, hide: tuple[str, ...] = (), **replace) -> Any:
    """A settings dataclass inside another, its fields flattened into the outer one's options
    (replace: field defaults it takes here instead of its own; hide: its fields that are no
    option here, which keep those defaults: a setting that does not apply to this command)."""
    unknown = [n for n in (*hide, *replace) if n not in {f.name for f in dataclasses.fields(cls)}]
    if unknown:
        raise TypeError(f"nested({cls.__name__}): no field {unknown[0]!r}")
    return dataclasses.field(default_factory=lambda: cls(**replace) if replace else cls(),
                             metadata={"nested": cls, "replace": replace, "hide": tuple(hide)})


@dataclasses.dataclass(frozen=True)
class Option:
    """One option of a settings dataclass, flattened: key (a pipeline file's key, the click
    parameter's name) is the flag with "_" for "-"; path the field names from the outer dataclass
    down to it."""

    key: str
    flag: str
    path: tuple[str, ...]
    type: Any
    default: Any
    meta: dict

    @property
    def required(self) -> bool:
        return bool(self.meta.get("required"))

    @property
    def positional(self) -> bool:
        return bool(self.meta.get("positional"))


@functools.cache
def options(cls: type) -> tuple[Option, ...]:
    """The options of settings dataclass cls, nested ones flattened, in field order. Raises
    TypeError if two share a flag (a nested dataclass's field must then be given another)."""
    out: list[Option] = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if f.metadata.get("nested"):
            inner = f.metadata["nested"]
            for o in options(inner):
                if len(o.path) == 1 and o.path[0] in f.metadata.get("hide", ()):
                    continue
                default = f.metadata["replace"].get(o.path[0], o.default) if len(o.path) == 1 else o.default
                out.append(dataclasses.replace(o, path=(f.name, *o.path), default=default))
            continue
        if f.metadata and not f.metadata.get("option", True):
            continue
        meta = dict(f.metadata) if f.metadata else {"help": "", "required": f.default is dataclasses.MISSING
                                                    and f.default_factory is dataclasses.MISSING}
        flag = meta.get("flag") or f.name.replace("_", "-")
        default = f.default if f.default is not dataclasses.MISSING else (
            f.default_factory() if f.default_factory is not dataclasses.MISSING else None)
        out.append(Option(flag.replace("-", "_"), flag, (f.name,), hints[f.name], default, meta))
    seen: dict[str, Option] = {}
    for o in out:
        if o.key in seen:
            raise TypeError(f"{cls.__name__}: --{o.flag} is both {'.'.join(seen[o.key].path)} and {'.'.join(o.path)}")
        seen[o.key] = o
    return tuple(out)


@functools.cache
def how_keys(cls: type) -> frozenset[str]:
    """The options of settings dataclass cls that say how it runs (setting(..., how=True)), by key."""
    return frozenset(o.key for o in options(cls) if o.meta.get("how"))


def plain_type(tp: Any) -> tuple[Any, bool]:
    """(the type without None, whether None is allowed)."""
    args = get_args(tp)
    if get_origin(tp) in (typing.Union, types.UnionType) and type(None) in args:
        rest = tuple(a for a in args if a is not type(None))
        return (rest[0] if len(rest) == 1 else typing.Union[rest]), True
    return tp, False


def kind(tp: Any) -> str:
    """What a setting's type is, for the command line: int, float, bool, str, path, choice, list
    (a comma list), numbers (one number or three)."""
    tp, _ = plain_type(tp)
    if tp is bool:
        return "bool"
    if tp in (int, float, str):
        return tp.__name__
    if tp is Path:
        return "path"
    if get_origin(tp) is Literal:
        return "choice"
    if get_origin(tp) is tuple:
        return "list"
    return "numbers"


class OptionError(ValueError):
    """A value an option cannot take (its type or range): the command line's usage error. key and
    value: the option (Option.key) and what it was given."""

    def __init__(self, message: str, key: str | None = None, value: Any = None):
        super().__init__(message)
        self.key, self.value = key, value


def _number(value: Any, want: type, name: str) -> int | float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (want is int and not isinstance(value, int)):
        raise ValueError(f"--{name} takes {'a whole number' if want is int else 'a number'} (got {value!r})")
    return value if want is int else float(value)


def _items(value: Any, name: str) -> list:
    if isinstance(value, str):
        return [v.strip() for v in value.split(",") if v.strip()]
    if isinstance(value, (list, tuple)):
        return list(value)
    raise ValueError(f"--{name} takes a comma list (got {value!r})")


def convert(o: Option, value: Any) -> Any:
    """value (from the command line or a pipeline file) as option o's field holds it, or ValueError
    naming the option."""
    tp, optional = plain_type(o.type)
    name = o.flag
    if value is None:
        if optional or o.default is None:
            return None
        raise ValueError(f"--{name} needs a value")
    k = kind(tp)
    if isinstance(value, bool) and k != "bool":
        raise ValueError(f"--{name} takes a value, not true or false (got {str(value).lower()})")
    if k == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"--{name} is true or false (got {value!r})")
        out = value
    elif k in ("int", "float"):
        out = _number(value, tp, name)
    elif k == "str":
        if isinstance(value, list) and all(isinstance(v, str) for v in value):
            value = ",".join(value)  # a list in a pipeline file is the command line's comma list
        elif isinstance(value, int) and not isinstance(value, bool):
            value = str(value)
        if not isinstance(value, str):
            raise ValueError(f"--{name} takes text (got {value!r})")
        out = value
    elif k == "path":
        if not isinstance(value, (str, Path)) or not str(value):
            raise ValueError(f"--{name} takes a path (got {value!r})")
        out = Path(value)
    elif k == "choice":
        choices = get_args(tp)
        if value not in choices:
            raise ValueError(f"--{name} {value!r}: choose {', '.join(map(str, choices))}")
        out = value
    elif k == "list":
        inner = get_args(tp)[0]
        if isinstance(value, str) and not value.strip():
            return ()  # the command line's empty default
        items = _items(value, name)
        if inner is int:
            if isinstance(value, str):
                return parse_indices(value, f"--{name}")
            out = tuple(_number(v, int, name) for v in items)
        else:
            if not all(isinstance(v, (str, Path)) for v in items):
                raise ValueError(f"--{name} takes names (got {value!r})")
            out = tuple(Path(v) for v in items) if inner is Path else tuple(str(v) for v in items)
    else:  # one number or three
        items = _items(value, name) if isinstance(value, (str, list, tuple)) else [value]
        try:
            nums = [float(v) if isinstance(v, str) else _number(v, float, name) for v in items]
        except ValueError:
            raise ValueError(f"--{name} {value!r}: give one number or three, x,y,z") from None
        if len(nums) not in (1, 3):
            raise ValueError(f"--{name} {value!r}: give one number or three, x,y,z")
        out = nums[0] if len(nums) == 1 else tuple(nums)
    _check_range(o, out)
    return out


def _check_range(o: Option, value: Any) -> None:
    """The field's range, and for every float that it is a number: NaN passes every comparison
    (NaN < lo and NaN > hi are both false), so it is refused first, with infinity (no setting
    here means "unbounded" by inf)."""
    lo, hi = o.meta.get("min"), o.meta.get("max")
    for v in (value if isinstance(value, tuple) else (value,)):
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            continue
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"--{o.flag} must be a finite number (got {v})")
        if lo is not None and (v < lo or (o.meta.get("min_open") and v == lo)):
            word = "above" if o.meta.get("min_open") else "at least"
            raise ValueError(f"--{o.flag} must be {word} {lo} (got {v})")
        if hi is not None and (v > hi or (o.meta.get("max_open") and v == hi)):
            word = "below" if o.meta.get("max_open") else "at most"
            raise ValueError(f"--{o.flag} must be {word} {hi} (got {v})")


def build(cls: type, values: dict[str, Any]) -> Any:
    """Settings dataclass cls from option values keyed by Option.key (those not given keep their
    defaults); raises ValueError naming the option for an unknown key, a missing required one,
    or a value of the wrong type or out of range (OptionError; the dataclasses' own checks run
    after and raise plain ValueErrors)."""
    opts = {o.key: o for o in options(cls)}
    unknown = [k for k in values if k not in opts]
    if unknown:
        close = difflib.get_close_matches(unknown[0], list(opts), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"{unknown[0]!r} is not an option of this command{hint}")
    missing = [o.flag for o in opts.values() if o.required and values.get(o.key) is None]
    if missing:
        raise ValueError("needs " + ", ".join(f"--{m}" for m in missing))
    tree: dict = {}
    for key, value in values.items():
        o = opts[key]
        at = tree
        for part in o.path[:-1]:
            at = at.setdefault(part, {})
        try:
            at[o.path[-1]] = convert(o, value)
        except ValueError as exc:
            raise OptionError(str(exc), key, value) from None
    return _make(cls, tree)


def _make(cls: type, tree: dict) -> Any:
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in tree:
            continue
        if f.metadata.get("nested"):
            inner = {**f.metadata["replace"], **tree[f.name]}
            kwargs[f.name] = _make(f.metadata["nested"], inner)
        else:
            kwargs[f.name] = tree[f.name]
    for f in dataclasses.fields(cls):  # nested settings given no value take their replaced defaults
        if f.metadata.get("nested") and f.name not in kwargs:
            kwargs[f.name] = f.default_factory()
    return cls(**kwargs)


def check_ranges(obj: Any) -> None:
    """The range of every field of settings dataclass obj that declares one, and the choice of
    every Literal field (its __post_init__ calls this), as the command line would check them: so
    a dataclass's own __post_init__ keeps only the rules that tie fields together."""
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        if f.metadata.get("nested"):
            continue
        value = getattr(obj, f.name)
        flag = f.metadata.get("flag") or f.name.replace("_", "-")
        tp, optional = plain_type(hints[f.name])
        if get_origin(tp) is Literal and not (value is None and optional) and value not in get_args(tp):
            raise ValueError(f"--{flag} {value!r}: choose {', '.join(map(str, get_args(tp)))}")
        floats = isinstance(value, float) or (isinstance(value, tuple) and any(isinstance(v, float) for v in value))
        if floats or f.metadata.get("min") is not None or f.metadata.get("max") is not None:
            _check_range(Option(flag.replace("-", "_"), flag, (f.name,), None, None, dict(f.metadata)), value)


@functools.cache
def _hints(cls: type) -> dict:
    return typing.get_type_hints(cls)
