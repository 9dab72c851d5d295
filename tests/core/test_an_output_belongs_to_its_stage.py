"""No command replaces an output another command made, with or without --overwrite: a site
written over an eval folder or a views store, a point build over a demos store. Through the real
CLI: exit 1, one line naming what is there, the tree unchanged; `run --dry-run` says so first."""

from __future__ import annotations

import pytest
from cli_helpers import invoke, tree


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    d = tmp_path_factory.mktemp("own")
    (d / "uids.txt").write_text("duck\nmug\n")
    (d / "one.txt").write_text("lego\n")
    code, text = invoke("build-objaverse", "--source", "builtin:pybullet", "--uids", d / "uids.txt", "--points", 300,
                        "--out", d / "p.zarr", "--quiet")
    assert code == 0, text
    code, text = invoke("render-views", "--points", d / "p.zarr", "--out", d / "v.zarr", "--image-size", 22, "--quiet")
    assert code == 0, text
    return d


@pytest.mark.parametrize("args,held", [
    (["browse", "{d}/p.zarr", "--out", "{d}/v.zarr"], "render-views"),
    (["browse", "{d}/p.zarr", "--out", "{d}/v.zarr", "--overwrite"], "render-views"),
    (["build-objaverse", "--source", "builtin:pybullet", "--uids", "{d}/one.txt", "--points", "200", "--out", "{d}/v.zarr",
      "--overwrite"], "render-views"),
    (["render-views", "--points", "{d}/p.zarr", "--out", "{d}/p2.zarr", "--image-size", "33", "--overwrite"],
     "build-objaverse"),
])
def test_another_stages_output_is_never_replaced(made, args, held):
    import shutil

    if "{d}/p2.zarr" in " ".join(args) and not (made / "p2.zarr").exists():
        shutil.copytree(made / "p.zarr", made / "p2.zarr")
    before = tree(made)
    code, text = invoke(*[a.format(d=made) for a in args])
    assert code == 1, text
    line = text.strip().splitlines()[-1]
    assert line.startswith("mvpdata: error:") and f"holds the output of {held}" in line, text
    assert tree(made) == before


def test_dry_run_says_a_stage_would_be_refused(made, tmp_path):
    p = tmp_path / "p.toml"
    p.write_text(f'[[stage]]\nname = "site"\ncommand = "browse"\nargs = ["{made}/p.zarr"]\nout = "{made}/v.zarr"\n')
    before = tree(made)
    code, text = invoke("run", p, "--dry-run")
    assert code == 0 and f"refused: {made}/v.zarr holds the output of render-views" in text, text
    assert tree(made) == before


@pytest.mark.parametrize("how", ["dangling out", "dangling parent", "linked out"])
def test_an_out_through_a_link_is_refused_and_nothing_is_made_at_its_target(tmp_path, how):
    target = tmp_path / "elsewhere" / "deep"
    work = tmp_path / "work"
    work.mkdir()
    if how == "dangling out":
        (work / "out").symlink_to(target)
        out = work / "out"
    elif how == "dangling parent":
        (work / "d").symlink_to(target)
        out = work / "d" / "sub" / "out"
    else:
        target.mkdir(parents=True)
        (work / "out").symlink_to(target)
        out = work / "out"
    before = tree(tmp_path)
    code, text = invoke("build-objaverse", "--source", "builtin:pybullet", "--points", 100, "--out", out, "--quiet")
    assert code == 1 and "symbolic link" in text and len(text.strip().splitlines()) == 1, text
    assert tree(tmp_path) == before
    assert not (tmp_path / "elsewhere").exists() or how == "linked out"
    if how == "linked out":
        assert not any(target.iterdir())
