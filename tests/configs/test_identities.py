"""The identities the stages' settings give are the committed manifests' own: the default
pipeline's stage tables, built into their commands' settings as `mvpdata run` builds them, give the
identity its stores were made with, so a renamed field or option cannot make a committed store
(or a user's) look made with other settings without IDENTITY_VERSION saying so."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mvpdata.cli import main
from mvpdata.configs import stages
from mvpdata.experiments.pipeline import load_pipeline, stage_settings

ROOT = Path(__file__).parents[2]


@pytest.mark.parametrize("stage, manifest", [("points", "builtin-pybullet-points.json"),
                                             ("views", "builtin-pybullet-views.json")])
def test_the_default_pipelines_settings_give_the_committed_stores_identity(stage, manifest, monkeypatch):
    monkeypatch.chdir(ROOT)
    st = {s.name: s for s in load_pipeline("pipelines/default.toml", main)}[stage]
    cmd = main.commands[st.command[0]]
    settings = stage_settings(stage, cmd, st.options, st.args)
    committed = json.loads((ROOT / "manifests" / manifest).read_text())["identity"]
    mine = settings.params.identity()
    assert mine == {k: committed[k] for k in mine}, stages.IDENTITY_VERSION


def test_every_stage_settings_identity_is_json_and_round_trips():
    for cls in (stages.PointParams, stages.ViewParams, stages.DemoParams, stages.ImportParams, stages.ExportParams):
        ident = cls().identity()
        assert json.loads(json.dumps(ident)) == ident, cls.__name__
        restored = cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in ident.items()})
        assert restored.identity() == ident, cls.__name__
