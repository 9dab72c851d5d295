"""NaN passes every range check written as comparisons (NaN < lo and NaN > hi are both false):
every float setting refuses NaN and infinity, from the command line and from a pipeline file,
before anything is written."""

from __future__ import annotations

import pytest
from cli_helpers import invoke, tree


@pytest.mark.parametrize("args,flag", [
    (["build-objaverse", "--source", "builtin:pybullet", "--fill", "nan"], "--fill"),
    (["build-objaverse", "--source", "builtin:pybullet", "--fill", "inf"], "--fill"),
    (["build-objaverse", "--source", "builtin:pybullet", "--voxel-size", "nan"], "--voxel-size"),
    (["render-views", "--points", "p.zarr", "--scale-max", "inf"], "--scale-max"),
    (["train", "mae", "--views", "v.zarr", "--val-fraction", "nan"], "--val-fraction"),
    (["train", "mae", "--views", "v.zarr", "--min-lr", "nan"], "--min-lr"),
    (["train", "mae", "--views", "v.zarr", "--epochs", "inf"], "--epochs"),
])
def test_nan_and_infinity_are_refused_on_the_command_line(tmp_path, monkeypatch, args, flag):
    monkeypatch.chdir(tmp_path)
    before = tree(tmp_path)
    code, text = invoke(*args, "--out", tmp_path / "o")
    assert code != 0
    # ours, or click's own range check where the field has a maximum
    assert f"{flag} must be a finite number" in text or f"Invalid value for '{flag}'" in text, text
    assert "Traceback" not in text
    assert tree(tmp_path) == before


def test_nan_in_a_pipeline_file_is_refused(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text(f'[[stage]]\nname = "points"\ncommand = "build-objaverse"\nsource = "builtin:pybullet"\n'
                 f'out = "{tmp_path}/p.zarr"\nfill = nan\n')
    code, text = invoke("run", p, "--dry-run")
    assert code == 1 and "finite" in text and "fill" in text, text
    assert not (tmp_path / "p.zarr").exists()
