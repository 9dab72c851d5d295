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
    man = json.loads((ROOT / "manifests" / manifest).read_text())
    committed, params = man["identity"], settings.params
    if stage == "views":  # the shard size resolves from the store's sample count (2,026: 16)
        params = params.for_samples(man["summary"]["samples"])
    mine = params.identity()
    assert mine == {k: committed[k] for k in mine}, stages.IDENTITY_VERSION


def test_every_stage_settings_identity_is_json_and_round_trips():
    for cls in (stages.PointParams, stages.ViewParams, stages.DemoParams, stages.ImportParams, stages.ExportParams):
        ident = cls().identity()
        assert json.loads(json.dumps(ident)) == ident, cls.__name__
        restored = cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in ident.items()})
        assert restored.identity() == ident, cls.__name__


def test_the_default_shard_size_is_16_for_small_stores_and_bounds_files_and_folders_at_scale():
    # what a user relies on: stores up to 8,192 samples keep the layout (and identity) they had;
    # past it, at most 0.05 files a sample (3 shard files with xyz) and ~10K files a folder to 10M
    for n in (1, 2026, 8104, 8192):
        assert stages.ViewParams().for_samples(n).samples_per_shard == 16
    for n in (8193, 16_000, 200_000, 800_000, 10_000_000):
        b = stages.ViewParams().for_samples(n).samples_per_shard
        assert b & (b - 1) == 0 and 3 / b <= 0.05 and -(-n // b) <= 10_240, (n, b)
    assert stages.ViewParams(samples_per_shard=4).for_samples(10**6).samples_per_shard == 4
