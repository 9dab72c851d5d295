"""Each choice is written once: one Literal alias per choice, its tuple derived with get_args, and
the range check (check_ranges) refuses a value outside it, for every settings dataclass alike."""

from __future__ import annotations

import ast
from pathlib import Path
from typing import get_args

import pytest

from mvpdata import contract
from mvpdata.configs import commands as C
from mvpdata.configs.models import ARCHS, Arch
from mvpdata.configs.stages import CODECS, VideoCodec, ViewParams
from mvpdata.configs.train import MaeConfig, TrainConfig

PACKAGE = Path(__file__).parents[2] / "mvpdata"


def _literals(tree: ast.AST) -> list[tuple[str, ...]]:
    """The choices of every Literal[...] written in a module."""
    out = []
    for n in ast.walk(tree):
        if isinstance(n, ast.Subscript) and isinstance(n.value, (ast.Name, ast.Attribute)) and \
                (getattr(n.value, "id", None) or getattr(n.value, "attr", None)) == "Literal":
            elts = n.slice.elts if isinstance(n.slice, ast.Tuple) else [n.slice]
            out.append(tuple(e.value for e in elts if isinstance(e, ast.Constant)))
    return out


def _string_tuples(tree: ast.AST) -> list[tuple[str, ...]]:
    """Every tuple of two or more string constants written in a module outside a Literal[...]
    (a choice restated?)."""
    inside = {id(n.slice) for n in ast.walk(tree) if isinstance(n, ast.Subscript)
              and (getattr(n.value, "id", None) or getattr(n.value, "attr", None)) == "Literal"}
    return [tuple(e.value for e in n.elts) for n in ast.walk(tree)
            if isinstance(n, ast.Tuple) and id(n) not in inside and len(n.elts) > 1
            and all(isinstance(e, ast.Constant) and isinstance(e.value, str) for e in n.elts)]


def test_no_choice_is_written_twice():
    where: dict[frozenset, list[str]] = {}
    tuples: dict[frozenset, list[str]] = {}
    for p in PACKAGE.rglob("*.py"):
        tree = ast.parse(p.read_text())
        for choices in _literals(tree):
            where.setdefault(frozenset(choices), []).append(str(p.relative_to(PACKAGE)))
        for t in _string_tuples(tree):
            tuples.setdefault(frozenset(t), []).append(str(p.relative_to(PACKAGE)))
    twice = {tuple(sorted(k)): v for k, v in where.items() if len(v) > 1}
    assert twice == {}, twice
    restated = {tuple(sorted(k)): tuples[k] for k in where if k in tuples}
    assert restated == {}, restated  # a tuple of a Literal's choices: get_args instead


def test_the_derived_tuples_and_tables_match_their_literals():
    assert contract.XYZ_MODES == get_args(contract.XyzMode) == ("depth", "composite")
    assert contract.SPLITS == ("train", "val", "test") and contract.EVAL_SPLITS == ("val", "test")
    assert set(ARCHS) == set(get_args(Arch))
    assert set(CODECS) == set(get_args(VideoCodec))


@pytest.mark.parametrize("make, message", [
    (lambda: ViewParams(xyz_mode="both"), "--xyz 'both': choose depth, composite"),
    (lambda: TrainConfig(optimizer="sgd"), "--optimizer 'sgd': choose adamw, lamb"),
    (lambda: MaeConfig(masking="depth"), "--masking 'depth': choose rgb, all"),
    (lambda: C.TrainPolicy(demos="d", out=Path("o"), params=C.PolicyParams(text="bert")),
     "--text 'bert': choose hashed, context, lexicon, clip"),
])
def test_a_value_outside_a_choice_is_refused_by_the_one_check(make, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        make()


def test_one_parser_for_every_commands_tasks():
    from mvpdata.configs.indices import parse_names

    assert parse_names(" open_drawer, turn_tap ,", ["x"]) == ["open_drawer", "turn_tap"]
    assert parse_names(" all ", ["b", "a"]) == ["a", "b"]
    assert parse_names("all") == ["all"]  # an option that takes no 'all' reads it as a name
    assert parse_names(None, ["a"]) is None
