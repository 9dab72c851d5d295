"""Nothing lost, nothing run, nothing silently wrong: each failure found by trying mvpdata as a
careless or hostile user would, reproduced on real small data and pinned. Each case asserts the
exit code, the message, and that nothing outside the output changed."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from click.testing import CliRunner

from mvpdata.cli import main
from mvpdata.core.errors import StageError

PY = sys.executable


def run(*args, cwd=None):
    """The real command in a subprocess: exit code and stderr + stdout."""
    p = subprocess.run([PY, "-m", "mvpdata", *map(str, args)], capture_output=True, text=True, cwd=cwd,
                       env={**os.environ, "PYTHONWARNINGS": "ignore"})
    return p.returncode, p.stderr + p.stdout


def invoke(*args):
    r = CliRunner().invoke(main, [str(a) for a in args])
    return r.exit_code, r.output


def tree(root: Path) -> dict:
    """Every file below root with its size and mtime: what a refused command must leave alone."""
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(root.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    from mvpdata.configs.stages import PointParams, ViewParams
    from mvpdata.stages.build_points import build_points
    from mvpdata.stages.render_views import render_views_stage

    d = tmp_path_factory.mktemp("stores")
    build_points("builtin:pybullet", d / "p.zarr", params=PointParams(points=500, objects_per_shard=2),
                 uids=["duck", "mug", "lego"], progress=False)
    render_views_stage(d / "p.zarr", d / "v.zarr", params=ViewParams(image_size=22, samples_per_shard=2), progress=False)
    return d


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


# ---------------------------------------------------------------------------------- data loss
def test_overwrite_never_deletes_a_folder_mvpdata_did_not_write(stores, tmp_path):
    mine = tmp_path / "thesis"
    mine.mkdir()
    (mine / "chapter1.tex").write_text("years of work")
    before = tree(tmp_path)
    code, out = invoke("render-views", "--points", stores / "p.zarr", "--out", mine, "--overwrite", "--image-size", 22)
    assert code == 1 and "no manifest.json" in out and "will not delete it" in out
    assert tree(tmp_path) == before
    # without --overwrite the refusal does not steer into it
    code, out = invoke("render-views", "--points", stores / "p.zarr", "--out", mine, "--image-size", 22)
    assert code == 1 and "not an mvpdata output" in out and "--overwrite" not in out


def test_overwrite_refuses_the_current_directory_and_the_commands_own_input(stores, tmp_path):
    p = _copy(stores / "p.zarr", tmp_path / "p.zarr")
    before = tree(tmp_path)
    code, out = run("render-views", "--points", p, "--out", p, "--overwrite", "--image-size", 22)
    assert code == 1 and "is the command's own input" in out
    code, out = run("render-views", "--points", p, "--out", ".", "--overwrite", "--image-size", 22, cwd=tmp_path)
    assert code == 1 and "current directory" in out
    code, out = run("render-views", "--points", p, "--out", "..", "--overwrite", "--image-size", 22, cwd=p)
    assert code == 1 and ("current directory" in out or "contains the command's input" in out)
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    import trimesh

    trimesh.creation.box().export(meshes / "box.obj")
    before = tree(tmp_path)
    code, out = run("build-objaverse", "--source", meshes, "--out", meshes, "--overwrite", "--points", 100)
    assert code == 1 and "is the command's own input" in out
    code, out = run("build-objaverse", "--source", meshes, "--out", meshes / "points.zarr", "--points", 100)
    assert code == 1 and "lies inside the command's input" in out
    assert tree(tmp_path) == before


def test_overwrite_replaces_an_mvpdata_output(stores, tmp_path):
    v = _copy(stores / "v.zarr", tmp_path / "v.zarr")
    code, out = invoke("render-views", "--points", stores / "p.zarr", "--out", v, "--overwrite", "--image-size", 22,
                       "--renders", 2, "--quiet")
    assert code == 0, out
    assert "6 samples ok" in out


def test_a_pipeline_refuses_two_stages_with_one_output_and_typos_before_running(stores, tmp_path):
    from mvpdata.experiments.pipeline import PipelineError, load_pipeline

    base = f'''[[stage]]
name = "a"
command = "render-views"
points = "{stores / 'p.zarr'}"
out = "{tmp_path / 'v.zarr'}"
image_size = 22
'''
    cases = {
        base + base.replace('name = "a"', 'name = "b"'): "both write",
        base.replace("image_size", "pionts"): "'pionts' is not an option of this command (did you mean 'points'?)",
        base + "[[stge]]\nname = \"x\"\n": "unknown top-level key(s) stge",
        "title = 'x'\n" + base: "unknown top-level key(s) title",
        base.replace("image_size = 22", "image_size = \"big\""): "image_size = 'big'",
        base.replace("image_size = 22", "xyz = \"zzz\""): "xyz = 'zzz'",
        base + '''[[stage]]
name = "mae"
command = "train mae"
views = "${a}"
out = "runs/mae"
arch = "3dmvp"
''': "do not divide into --arch 3dmvp's 10 px patches",
    }
    for text, message in cases.items():
        f = tmp_path / "p.toml"
        f.write_text(text)
        with pytest.raises(PipelineError, match=None) as exc:
            load_pipeline(f, main)
        assert message in str(exc.value), (message, str(exc.value))
        code, out = invoke("run", f, "--dry-run")
        assert code == 1 and message in out
    assert not (tmp_path / "v.zarr").exists()
    code, out = invoke("run", tmp_path)
    assert code == 1 and "is a folder, not a pipeline file" in out


# ---------------------------------------------------------------------------------- code execution
def test_a_truncated_or_foreign_model_file_is_a_clear_error(tmp_path):
    torch.save({"weights": torch.zeros(3)}, tmp_path / "foreign.pt")
    code, out = invoke("eval", "--policy", tmp_path / "foreign.pt", "--tasks", "close_jar", "--out", tmp_path / "e")
    assert code == 1 and "foreign.pt: not a mvpdata.policy file" in out
    raw = (tmp_path / "foreign.pt").read_bytes()
    (tmp_path / "cut.pt").write_bytes(raw[: len(raw) // 2])
    code, out = invoke("eval", "--policy", tmp_path / "cut.pt", "--tasks", "close_jar", "--out", tmp_path / "e2")
    assert code == 1 and "cut.pt: cannot be read as a model file" in out


# ---------------------------------------------------------------------------------- damaged inputs
def _chunk_files(store: Path, array: str) -> list[Path]:
    return sorted(p for p in (store / array).rglob("*") if p.is_file() and p.name != "zarr.json")


def test_a_consumer_never_reads_damage_as_data_and_a_rebuild_repairs_it(stores, tmp_path):
    p = _copy(stores / "p.zarr", tmp_path / "p.zarr")
    _chunk_files(p, "xyz")[0].unlink()  # a deleted chunk reads as zeros in zarr
    code, out = run("render-views", "--points", p, "--out", tmp_path / "v.zarr", "--image-size", 22)
    assert code == 1 and "p.zarr: the point store is damaged (xyz: content hash" in out
    assert not (tmp_path / "v.zarr").exists()
    # a rerun of the build that made it finds the damage and rebuilds
    code, out = run("build-objaverse", "--source", "builtin:pybullet", "--out", p, "--points", 500,
                    "--objects-per-shard", 2, "--uids", _uids_file(tmp_path, ["duck", "mug", "lego"]))
    assert code == 0 and "damaged" in out, out
    assert invoke("manifest", "verify", p)[0] == 0
    # a flipped byte is damage too (in the points' coordinates: a flip inside a run of one colour
    # can decompress to the same bytes, which is no damage)
    f = _chunk_files(p, "xyz")[0]
    raw = bytearray(f.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    f.write_bytes(bytes(raw))
    code, out = run("render-views", "--points", p, "--out", tmp_path / "v.zarr", "--image-size", 22)
    assert code == 1 and "damaged" in out and "xyz" in out
    # a store whose zarr.json is gone: named, no raw FileNotFoundError
    v = _copy(stores / "v.zarr", tmp_path / "v2.zarr")
    (v / "zarr.json").unlink()
    from mvpdata.store.common import StoreReadError
    from mvpdata.store.views import open_views

    with pytest.raises(StoreReadError, match="v2.zarr: not a readable views store"):
        open_views(v)
    code, out = invoke("train", "mae", "--views", v, "--out", tmp_path / "run", "--steps", 1)
    assert code == 1 and "v2.zarr" in out and "Traceback" not in out


def _age(store: Path, seconds: float = 60) -> None:
    """Date every file of a store as if it had been written that many seconds ago."""
    import os
    import time

    ns = time.time_ns() - int(seconds * 1e9)
    for f in store.rglob("*"):
        if f.is_file():
            os.utime(f, ns=(ns, ns))


def test_an_unchanged_store_is_trusted_without_rehashing_and_a_changed_one_is_not(stores, tmp_path, monkeypatch):
    import mvpdata.core.outputs as parallel
    import mvpdata.core.verify as verify

    p = _copy(stores / "p.zarr", tmp_path / "p.zarr")
    build = ("build-objaverse", "--source", "builtin:pybullet", "--out", p, "--points", 500,
             "--objects-per-shard", 2, "--uids", _uids_file(tmp_path, ["duck", "mug", "lego"]))
    hashed = []  # one entry a block read and hashed
    real = verify.block_digest
    monkeypatch.setattr(verify, "block_digest", lambda *a, **k: hashed.append(1) or real(*a, **k))
    blocks = 3 * 2 + 3  # xyz, rgb, normals: 2 groups of 2 objects; offsets, status, uids: 1 each

    def fresh_check():
        parallel._VERIFIED.clear()  # as a new process
        parallel.check_input(p, "point store")

    _age(p, 0)  # written just now (copytree keeps the fixture's older mtimes)
    assert invoke(*build)[0] == 0 and len(hashed) == blocks  # the first up-to-date check rehashes...
    fresh_check()
    assert len(hashed) == 2 * blocks  # ...but its files were written within the last 2 s: racily clean, not trusted
    _age(p)
    assert invoke(*build)[0] == 0 and len(hashed) == 3 * blocks  # rehashed, and now recorded
    fresh_check()
    assert invoke(*build)[0] == 0 and len(hashed) == 3 * blocks  # trusted twice without a hash
    # a changed chunk (new mtime) sends its block, and only its block, back to be hashed
    f = _chunk_files(p, "xyz")[0]
    raw = bytearray(f.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    f.write_bytes(bytes(raw))
    os.utime(f, ns=(1, 1))  # old, but not the mtime the stamp recorded
    with pytest.raises(StageError, match="point store is damaged"):
        fresh_check()
    assert len(hashed) == 3 * blocks + 1
    assert invoke(*build)[0] == 0 and invoke("manifest", "verify", p)[0] == 0  # rebuilt
    _age(p)
    assert invoke(*build)[0] == 0
    n = len(hashed)
    (p / "stray.bin").write_bytes(b"x")  # a file beside the arrays: checked again array by array, none changed
    fresh_check()
    assert len(hashed) == n
    (p / "stray.bin").unlink()
    # `manifest verify --full` rehashes every block, whatever was recorded
    n = len(hashed)
    assert invoke("manifest", "verify", p, "--full")[0] == 0 and len(hashed) == n + blocks
    # --overwrite forgets the record with the store; the rebuild is stamped anew by its writer
    stamp = p.parent / ".p.zarr.verified.json"
    before = json.loads(stamp.read_text())["taken_ns"]
    assert invoke(*build, "--overwrite")[0] == 0
    assert json.loads(stamp.read_text())["taken_ns"] > before


def _uids_file(tmp: Path, uids: list[str]) -> Path:
    f = tmp / "uids.txt"
    f.write_text("\n".join(uids) + "\n")
    return f


def test_a_damaged_sample_read_directly_names_the_store_and_the_sample(stores, tmp_path):
    from mvpdata.store.common import StoreReadError
    from mvpdata.store.views import open_views

    v = _copy(stores / "v.zarr", tmp_path / "v.zarr")
    for f in _chunk_files(v, "rgb"):
        f.write_bytes(b"\0" * 7)  # truncated: not a valid blosc frame
    with pytest.raises(StoreReadError, match=r"v.zarr: sample 0 \(duck\) cannot be read"):
        open_views(v)[0]


# ---------------------------------------------------------------------------------- two writers
LOCKER = """
import sys, time
from pathlib import Path
from mvpdata.core.locks import lock_output
lock_output(Path(sys.argv[1]))
print("locked", flush=True)
time.sleep(120)
"""


def test_one_writer_per_output_and_the_lock_dies_with_its_process(stores, tmp_path):
    out = tmp_path / "v.zarr"
    holder = subprocess.Popen([PY, "-c", LOCKER, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        code, msg = run("render-views", "--points", stores / "p.zarr", "--out", out, "--image-size", 22)
        assert code == 1 and f"another mvpdata process is writing it (pid {holder.pid}" in msg
        assert not out.exists()
    finally:
        holder.send_signal(signal.SIGKILL)  # kill -9: the kernel drops the lock
        holder.wait()
    code, msg = run("render-views", "--points", stores / "p.zarr", "--out", out, "--image-size", 22)
    assert code == 0, msg


def test_two_real_trainings_on_one_run_folder(stores, tmp_path):
    out = tmp_path / "run"
    args = ["train", "mae", "--views", stores / "v.zarr", "--out", out, "--arch", "small", "--steps", 60,
            "--batch-size", 1, "--workers", 0, "--decoder-dim", 32, "--decoder-depth", 1, "--quiet"]
    # 22 px views do not fit an 11 px patch grid? they do: 2 x 2 patches
    first = subprocess.Popen([PY, "-m", "mvpdata", *map(str, args)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not any(out.parent.glob(".run.lock")) and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    code, msg = run(*args)
    first_out = first.communicate(timeout=300)
    assert first.returncode == 0, first_out
    if code != 0:  # the second start fell inside the first's run: told who holds it
        assert "another mvpdata process is writing it" in msg
    rows = (out / "log.jsonl").read_text().splitlines()
    steps = [int(r.split('"step": ')[1].split(",")[0].rstrip("}")) for r in rows if '"loss"' in r]
    assert steps == sorted(set(steps))  # one writer: each step logged once, in order


# ---------------------------------------------------------------------------------- bad settings
BAD = [
    (["build-objaverse", "--source", "builtin:pybullet", "--out", "{t}/o", "--points", 0], 2, "--points"),
    (["build-objaverse", "--source", "builtin:pybullet", "--out", "{t}/o", "--objects-per-shard", 0], 2, "--objects-per-shard"),
    (["build-objaverse", "--source", "builtin:pybullet", "--out", "{t}/o", "--voxel-size", -0.1], 2, "--voxel-size"),
    (["build-objaverse", "--source", "builtin:pybullet", "--out", "{t}/o", "--fill", 0], 2, "--fill"),
    (["render-views", "--points", "{p}", "--out", "{t}/o", "--image-size", 0], 2, "--image-size"),
    (["render-views", "--points", "{p}", "--out", "{t}/o", "--samples-per-shard", 0], 2, "--samples-per-shard"),
    (["render-views", "--points", "{p}", "--out", "{t}/o", "--views", "top,frnt"], 1, "unknown view(s) ['frnt']"),
    (["render-views", "--points", "{p}", "--out", "{t}/o", "--scale-min", 1.2, "--scale-max", 0.8], 1, "--scale-min"),
    (["render-views", "--points", "{p}", "--out", "{t}/o", "--renders", 0], 2, "--renders"),
    (["render-views", "--points", "{p}", "--out", "{t}/o", "--renders", -1], 2, "--renders"),
    (["render-views", "--points", "{p}", "--out", "{t}/o", "--limit", -3], 2, "--limit"),
    (["render-views", "--points", "{p}", "--out", "{t}/o", "--scenes", 0], 2, "--scenes"),
    (["collect-demos", "--tasks", "close_jar", "--out", "{t}/o", "--camera-every", 0], 2, "--camera-every"),
    (["collect-demos", "--tasks", "close_jar,close_jar", "--out", "{t}/o"], 1, "close_jar more than once"),
    (["collect-demos", "--tasks", "close_jar", "--out", "{t}/o", "--split", "tset"], 2, "--split"),
    (["train", "mae", "--views", "{v}", "--out", "{t}/o", "--device", "cuda"], 1, "no CUDA device is available"),
    (["train", "mae", "--views", "{v}", "--out", "{t}/o", "--device", "tpu9"], 1, "--device"),
    (["preview", "{v}", "--index", -1, "--out", "{t}/x.png"], 2, "--index"),
    (["eval", "--expert", "--tasks", "close_jar,close_jar", "--out", "{t}/o"], 1, "more than once"),
]


@pytest.mark.parametrize("args,code,message", BAD, ids=[" ".join(map(str, b[0][:1] + b[0][-2:])) for b in BAD])
def test_bad_settings_fail_fast_with_the_option_named(stores, tmp_path, args, code, message):
    args = [str(a).format(t=tmp_path, p=stores / "p.zarr", v=stores / "v.zarr") for a in args]
    before = tree(stores)
    got, out = invoke(*args)
    assert got == code and message in out and "Traceback" not in out, out
    assert tree(stores) == before and not (tmp_path / "o").exists()


def test_a_stage_whose_every_unit_failed_exits_non_zero(tmp_path):
    bad = tmp_path / "meshes"
    bad.mkdir()
    (bad / "a.obj").write_text("this is not a mesh\n")
    (bad / "b.stl").write_bytes(b"\0" * 10)
    code, out = invoke("build-objaverse", "--source", bad, "--out", tmp_path / "p.zarr", "--points", 100, "--quiet")
    assert code == 1 and "every object failed" in out and "manifest show" in out
    assert (tmp_path / "p.zarr" / "manifest.json").is_file()  # the reasons are recorded


def test_a_linked_folder_of_a_mesh_source_is_read(tmp_path):
    import trimesh

    from mvpdata.sources.base import walk_meshes

    real = tmp_path / "elsewhere"
    real.mkdir()
    trimesh.creation.box().export(real / "box.obj")
    src = tmp_path / "src"
    src.mkdir()
    (src / "linked").symlink_to(real, target_is_directory=True)
    (src / "loop").symlink_to(src, target_is_directory=True)  # a link back up: visited once
    assert [p.relative_to(src).as_posix() for p in walk_meshes(src)] == ["linked/box.obj"]


def test_files_written_atomically_get_the_mode_a_plain_write_would(tmp_path):
    import os

    from mvpdata.core.files import atomic_write

    old = os.umask(0o022)
    try:
        atomic_write(tmp_path / "m.json", "{}")
        assert (tmp_path / "m.json").stat().st_mode & 0o777 == 0o644  # not mkstemp's 0600: shared data sets stay readable
        os.umask(0o077)
        atomic_write(tmp_path / "m.json", "{}")
        assert (tmp_path / "m.json").stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)
