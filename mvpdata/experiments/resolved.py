"""A pipeline file as it runs (Resolved: its stages with variants, --set changes and reseeds
applied) and the hash of what a run computes (settings_hash), which every output's manifest and
every study record keep."""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path

from mvpdata.configs.commands import how_of
from mvpdata.experiments.pipeline import Stage, find_command, stage_settings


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
    return stage_settings(where, find_command(where, main, " ".join(st.command)), st.options, st.args)
