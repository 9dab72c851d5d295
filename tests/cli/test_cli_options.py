"""The command line is generated from the settings dataclasses (mvpdata.configs): every option of
every command is one field, with the field's flag, type, default and range; no option, argument or
default is written by hand in mvpdata/cli/; a pipeline file's stage is the same settings."""

from __future__ import annotations

import ast
import dataclasses
import re
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from mvpdata.cli import main
from mvpdata.configs import commands as C
from mvpdata.configs.fields import build, kind, options
from mvpdata.configs.stages import ViewParams

ROOT = Path(__file__).parents[2]


def _leaves(group: click.Group, prefix: str = ""):
    for name, cmd in sorted(group.commands.items()):
        if isinstance(cmd, click.Group):
            yield from _leaves(cmd, f"{prefix}{name} ")
        else:
            yield f"{prefix}{name}", cmd


def test_every_command_has_settings_and_each_option_is_one_field():
    for name, cmd in _leaves(main):
        assert getattr(cmd, "settings", None) is not None, f"{name}: its options are not generated from settings"
        opts = {o.key: o for o in options(cmd.settings)}
        params = {p.name: p for p in cmd.params}
        assert set(params) == set(opts), (name, set(params) ^ set(opts))
        for key, p in params.items():
            o = opts[key]
            assert p.required == o.required, (name, key)
            if isinstance(p, click.Argument):
                assert o.positional, (name, key)
                continue
            assert f"--{o.flag}" in p.opts, (name, key, p.opts)
            if o.meta.get("repeat"):
                assert p.multiple, (name, key)
            elif kind(o.type) == "bool":
                assert p.secondary_opts == [f"--no-{o.flag}"] and p.default is o.default, (name, key)
            elif not o.required:
                shown = ",".join(map(str, o.default)) if isinstance(o.default, tuple) else o.default
                assert p.default == shown, (name, key, p.default, o.default)
            lo = o.meta.get("min")
            if lo is not None and kind(o.type) in ("int", "float"):
                assert p.type.min == lo, (name, key)


def test_the_pipeline_commands_are_the_command_lines_commands():
    commands = dict(_leaves(main))
    for name, settings in C.COMMANDS.items():
        assert commands[name].settings is settings, name


def test_no_option_argument_or_default_is_written_by_hand_in_the_cli():
    for path in (ROOT / "mvpdata" / "cli").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and \
                    isinstance(node.func.value, ast.Name) and node.func.value.id == "click":
                if node.func.attr in ("option", "argument"):
                    pytest.fail(f"{path.name}:{node.lineno}: click.{node.func.attr} written by hand")
                assert not any(k.arg == "default" and isinstance(k.value, ast.Constant) and k.value.value is not None
                               for k in node.keywords), f"{path.name}:{node.lineno}: a literal default"


#: what a user types and gets, written out by hand for two commands: a renamed flag or a changed
#: default fails here (and says which), whatever the dataclasses say
EXPECTED = {
    "render-views": {"--image-size": 220, "--views": "top,front,back,left,right", "--renders": 1, "--seed": 0,
                     "--objects-per-scene": 1, "--yaw": True, "--scale-min": 0.75, "--scale-max": 1.0,
                     "--table-points": 20000, "--xyz": "depth", "--samples-per-shard": None, "--keep-pose": False,
                     "--scenes": None, "--limit": None, "--shard": None, "--workers": 1, "--max-failures": None,
                     "--overwrite": False, "--quiet": False},
    "train policy": {"--steps": None, "--batch-size": 3, "--lr": 1e-4, "--min-lr": 1e-6, "--warmup": 2000,
                     "--weight-decay": 1e-6, "--grad-clip": 0.0, "--optimizer": "lamb", "--lr-scale": "per_sample",
                     "--cosine-span": "total", "--seed": 0, "--ckpt-every": 100, "--log-every": 10,
                     "--precision": "fp32", "--encoder-lr-scale": 1.0, "--arch": "rvt", "--image-size": 220,
                     "--augment": True, "--aug-yaw": 45.0, "--aug-translation": 0.125, "--text": "hashed",
                     "--time": True, "--epochs": None, "--workers": 2, "--device": "cpu"},
}


@pytest.mark.parametrize("command", sorted(EXPECTED))
def test_the_flags_and_defaults_a_user_relies_on(command):
    cmd = dict(_leaves(main))[command]
    got = {}
    for p in cmd.params:
        if isinstance(p, click.Option):
            got[p.opts[0]] = p.default
    want = {flag: (",".join(v) if isinstance(v, tuple) else v) for flag, v in EXPECTED[command].items()}
    assert {f: got.get(f, "absent") for f in want} == want


def _handed(monkeypatch, module, name: str, argv: list[str]) -> dict:
    """The keyword arguments the command argv hands module.name (replaced by a recorder)."""
    seen = {}

    def record(src, out, **kw):
        seen.update(kw)
        raise SystemExit(0)

    monkeypatch.setattr(module, name, record)
    CliRunner().invoke(main, argv)
    return seen


def test_train_policy_from_python_trains_as_the_command_does(monkeypatch, tmp_path):
    # the command hands train_policy exactly train_policy's own default settings: one default
    import inspect

    import mvpdata.train.policy as tp
    from mvpdata.configs.train import POLICY_TRAIN, TrainConfig

    defaults = inspect.signature(tp.train_policy).parameters
    seen = _handed(monkeypatch, tp, "train_policy", ["train", "policy", "--demos", "d.zarr", "--out", str(tmp_path)])
    assert seen["train"] == defaults["train"].default == TrainConfig(**POLICY_TRAIN)
    assert seen["params"] == defaults["params"].default
    assert seen["train"].steps is None and seen["train"].optimizer == "lamb"  # RVT's schedule and optimiser


def test_train_mae_from_python_trains_as_the_command_does(monkeypatch, tmp_path):
    import inspect

    import mvpdata.train.mae as tm
    from mvpdata.configs.train import TrainConfig

    defaults = inspect.signature(tm.train_mae).parameters
    seen = _handed(monkeypatch, tm, "train_mae", ["train", "mae", "--views", "v.zarr", "--out", str(tmp_path)])
    assert seen["train"] == defaults["train"].default == TrainConfig()


def test_build_reads_a_pipeline_table_and_a_command_line_alike():
    from_file = build(C.RenderViews, {"points": "p.zarr", "out": "v.zarr", "views": ["top", "front"], "yaw": False,
                                      "renders": 2})
    from_cli = build(C.RenderViews, {"points": "p.zarr", "out": "v.zarr", "views": "top,front", "yaw": False,
                                     "renders": 2})
    assert from_file == from_cli
    assert from_file.params == dataclasses.replace(ViewParams(), views=("top", "front"), yaw=False, renders=2)
    assert build(C.TrainPolicy, {"demos": "d", "out": "o", "aug_translation": "0.1,0.2,0"}).params.aug_translation \
        == (0.1, 0.2, 0.0)


@pytest.mark.parametrize("values, message", [
    ({"renders": 2.5}, "--renders takes a whole number"),
    ({"renders": True}, "--renders takes a value, not true or false"),
    ({"renders": 0}, "--renders must be at least 1"),
    ({"yaw": "no"}, "--yaw is true or false"),
    ({"xyz": "both"}, "--xyz 'both': choose depth, composite"),
    ({"rendres": 2}, "'rendres' is not an option of this command (did you mean 'renders'?)"),
    ({"views": "top,top"}, "give each view once"),
])
def test_build_refuses_what_the_command_line_refuses(values, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        build(C.RenderViews, {"points": "p.zarr", "out": "v.zarr", **values})
    with pytest.raises(ValueError, match="needs --points"):
        build(C.RenderViews, {"out": "v.zarr"})


def values_of(settings) -> dict:
    """{option key: value} of a settings instance (what build takes back)."""
    out = {}
    for o in options(type(settings)):
        v = settings
        for part in o.path:
            v = getattr(v, part)
        out[o.key] = v
    return out


def test_a_positive_flag_reads_both_ways_on_the_command_line(tmp_path):
    seen = {}
    cmd = click.Command("x", params=[p for p in main.commands["render-views"].params],
                        callback=lambda **v: seen.update(v))
    CliRunner().invoke(cmd, ["--points", "p", "--out", "o", "--no-yaw", "--views", "top"], catch_exceptions=False)
    s = build(C.RenderViews, seen)
    assert s.params.yaw is False and s.params.views == ("top",)
    assert build(C.RenderViews, values_of(s)) == s
