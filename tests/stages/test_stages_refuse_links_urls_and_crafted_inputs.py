"""The second round of hostile and careless use: inputs named as file:// URLs, planted links,
crafted pickles, repeated items, index lists, cluster reruns and resumes. Each case runs the
command as a user would and asserts the exit code, the message, and that nothing outside the
output changed."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from mvpdata.core.manifest import read_manifest

sys.path.insert(0, str(Path(__file__).parents[1]))
import rlbench_fixture as F  # noqa: E402
from cli_helpers import invoke, tree  # noqa: E402

ROOT = Path(__file__).parents[2]


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    """A point store of 3 objects, its views in 2 shards and merged, and a 1-episode demos store."""
    from mvpdata.configs.stages import DemoParams, PointParams, ViewParams
    from mvpdata.stages.build_points import build_points
    from mvpdata.stages.collect_demos import collect_demos
    from mvpdata.stages.merge import merge
    from mvpdata.stages.render_views import render_views_stage

    d = tmp_path_factory.mktemp("hostile")
    build_points("builtin:pybullet", d / "p.zarr", params=PointParams(points=300, objects_per_shard=2),
                 uids=["duck", "mug", "lego"], progress=False)
    for i in range(2):
        render_views_stage(d / "p.zarr", d / f"views-{i}.zarr", params=ViewParams(image_size=22), shard=(i, 2),
                           progress=False)
    merge([d / "views-0.zarr", d / "views-1.zarr"], d / "views-merged.zarr", progress=False)
    collect_demos(["close_jar"], d / "d.zarr", params=DemoParams(episodes=1, image_size=32, camera_every=40),
                  progress=False)
    return d


# ------------------------------------------------------------------------ data loss through URLs
def test_a_file_url_input_is_the_folder_it_names_for_the_in_out_check(stores, tmp_path, monkeypatch):
    work = tmp_path / "w"
    shutil.copytree(stores / "p.zarr", work / "p.zarr")
    shutil.copytree(stores / "views-merged.zarr", work / "v.zarr")
    shutil.copytree(stores / "d.zarr", work / "d.zarr")
    monkeypatch.chdir(work)
    before = tree(work)
    cases = [
        (["render-views", "--points", f"file://{work}/p.zarr", "--out", "p.zarr", "--overwrite"], "own input"),
        (["render-views", "--points", f"file://{work}/p.zarr", "--out", "p.zarr/inner.zarr"], "lies inside"),
        (["train", "mae", "--views", f"file://{work}/v.zarr", "--out", "v.zarr", "--overwrite"], "own input"),
        (["train", "mae", "--views", f"file://{work}/v.zarr", "--out", "v.zarr/run"], "lies inside"),
        (["train", "policy", "--demos", f"file://{work}/d.zarr", "--out", "d.zarr", "--overwrite"], "own input"),
        (["render-views", "--points", f"file://{work}/p.zarr", "--out", str(work)], "current directory"),
    ]
    for args, message in cases:
        code, out = invoke(*args)
        assert code == 1 and message in out, (args, out)
    assert tree(work) == before


def test_other_urls_say_what_is_missing_or_unknown_in_one_line(stores, tmp_path):
    for args, message in [
        (["render-views", "--points", "s3://bucket/p.zarr"], "reading s3:// needs s3fs (pip install 'mvpdata[cloud]')"),
        (["train", "mae", "--views", "s3://bucket/v.zarr"], "reading s3:// needs s3fs"),
        (["render-views", "--points", "http://example.invalid/p.zarr"], "reading http:// needs aiohttp"),
        (["render-views", "--points", "foo://bucket/p.zarr"], "unknown URL scheme 'foo'"),
    ]:
        pytest.importorskip("fsspec")
        if "s3://" in args[2]:
            try:
                import s3fs  # noqa: F401
                continue  # installed here: the message is for those without it
            except ImportError:
                pass
        code, out = invoke(*args, "--out", tmp_path / "x.zarr")
        assert code == 1 and message in out and "Traceback" not in out, (args, out)
        assert len(out.strip().splitlines()) == 1
    assert not (tmp_path / "x.zarr").exists()


def test_merge_takes_file_urls_and_names_a_whole_store_among_shards(stores, tmp_path):
    code, out = invoke("merge", f"file://{stores}/views-0.zarr", f"file://{stores}/views-1.zarr", "--out",
                       tmp_path / "m.zarr", "--quiet")
    assert code == 0, out
    from mvpdata.core.manifest import read_manifest

    assert read_manifest(tmp_path / "m.zarr")["outputs"] == read_manifest(stores / "views-merged.zarr")["outputs"]
    code, out = invoke("merge", stores / "views-merged.zarr", stores / "views-0.zarr", stores / "views-1.zarr",
                       "--out", tmp_path / "m2.zarr")
    assert code == 1 and f"{stores / 'views-merged.zarr'} is a whole build" in out and "2 slices:" in out
    code, out = invoke("merge", "memory://bucket/s0.zarr", "--out", tmp_path / "m3.zarr")
    assert code == 1 and "merge reads shards from a file system" in out


def _policy_file(d: Path) -> Path:
    from mvpdata.configs.models import arch_config
    from mvpdata.models.rvt import RVTMVT
    from mvpdata.policies.rvt.files import save_policy

    cfg = arch_config("small", img_size=22, num_img=5, attn_dim=32, attn_heads=2, attn_dim_head=16, im_channels=8,
                      final_dim=8)
    d.mkdir(parents=True, exist_ok=True)
    save_policy(d / "policy.pt", RVTMVT(cfg), {"image_size": 22})
    (d / "manifest.json").write_text(json.dumps({"stage": "train-policy", "mvpdata_version": "0"}))
    return d / "policy.pt"


def test_export_rvt_never_writes_over_its_source_nor_into_its_run_folder(tmp_path):
    src = _policy_file(tmp_path / "run")
    before = tree(tmp_path)
    for out in (src, tmp_path / "run" / "rvt.pth"):
        code, msg = invoke("export", "rvt", src, "--out", out)
        assert code == 1 and ("own input" in msg or "lies inside" in msg), msg
        code, msg = invoke("export", "rvt", tmp_path / "run", "--out", out)
        assert code == 1 and ("own input" in msg or "lies inside" in msg), msg
    assert tree(tmp_path) == before
    code, msg = invoke("export", "rvt", src, "--out", tmp_path / "rvt.pth")
    assert code == 0 and (tmp_path / "rvt.pth").is_file(), msg


def test_preview_refuses_to_write_into_the_store_it_shows(stores, tmp_path):
    store = tmp_path / "v.zarr"
    shutil.copytree(stores / "views-merged.zarr", store)
    before = tree(store)
    for out in (store / "rgb" / "x.png", store / "x.png", store):
        code, msg = invoke("preview", store, "--out", out)
        assert code == 1 and ("lies inside" in msg or "own input" in msg), msg
    assert tree(store) == before
    code, msg = invoke("preview", store, "--out", tmp_path / "x.png")
    assert code == 0 and (tmp_path / "x.png").is_file()


# ------------------------------------------------------------------------ planted links
def test_a_lock_file_planted_as_a_link_or_holding_other_text_is_refused_and_left_alone(stores, tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("a user's file\n")
    lock = tmp_path / ".v.zarr.lock"
    args = ("render-views", "--points", stores / "p.zarr", "--out", tmp_path / "v.zarr", "--image-size", "22", "--quiet")
    lock.symlink_to(victim)
    code, out = invoke(*args)
    assert code == 1 and "is a symbolic link where mvpdata keeps a writer lock" in out
    assert victim.read_text() == "a user's file\n" and lock.is_symlink() and not (tmp_path / "v.zarr").exists()
    lock.unlink()
    lock.symlink_to(tmp_path / "nowhere")  # dangling: nothing may be made at its target
    code, out = invoke(*args)
    assert code == 1 and "symbolic link" in out and not (tmp_path / "nowhere").exists()
    lock.unlink()
    os.link(victim, lock)  # a hard link to the user's file
    code, out = invoke(*args)
    assert code == 1 and "hard links" in out and victim.read_text() == "a user's file\n"
    lock.unlink()
    lock.write_text("notes of mine\n")
    code, out = invoke(*args)
    assert code == 1 and "holds other text than an mvpdata lock's" in out and lock.read_text() == "notes of mine\n"
    lock.write_text("pid 123 on somehost since 2026-01-01 00:00:00")  # left by a killed run: taken over
    code, out = invoke(*args)
    assert code == 0 and not lock.exists(), out


def test_files_beside_an_output_are_never_written_through_a_planted_link(stores, tmp_path):
    """The verified stamp and checkpoints go through fresh temporary names: a link waiting at the
    old fixed temporary name is not followed."""
    from mvpdata.core.checkpoint import save_checkpoint
    from mvpdata.core.files import atomic_write

    victim = tmp_path / "victim.txt"
    victim.write_text("keep\n")
    (tmp_path / "ckpt.pt.tmp").symlink_to(victim)
    save_checkpoint(tmp_path / "ckpt.pt", {"x": torch.ones(2)})
    (tmp_path / "s.json.tmp").symlink_to(victim)
    (tmp_path / "s.json").symlink_to(victim)
    atomic_write(tmp_path / "s.json", "{}")
    assert victim.read_text() == "keep\n"
    assert not (tmp_path / "s.json").is_symlink() and (tmp_path / "s.json").read_text() == "{}"
    assert torch.load(tmp_path / "ckpt.pt", weights_only=True)["x"].sum() == 2


def test_the_lock_is_an_error_where_the_file_system_takes_none_and_a_warning_where_it_is_node_local(tmp_path, monkeypatch, capsys):
    import errno
    import fcntl

    from mvpdata.core import files, locks
    from mvpdata.core.errors import StageError

    real = fcntl.flock

    def no_flock(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(locks.fcntl, "flock", no_flock)
    with pytest.raises(StageError, match="cannot be taken on this file system .*mount with -o flock"):
        locks.lock_output(tmp_path / "o.zarr")
    assert not (tmp_path / ".o.zarr.lock").exists()
    monkeypatch.setattr(locks.fcntl, "flock", real)
    monkeypatch.setattr(files, "mount_options", lambda p: ("lustre", "rw,localflock"))
    locks.lock_output(tmp_path / "o.zarr")
    locks.unlock_output(tmp_path / "o.zarr", remove=True)
    assert "localflock" in capsys.readouterr().err
    assert files.mount_options(tmp_path) is not None  # /proc/self/mountinfo names the mount


# ------------------------------------------------------------------------ import-rlbench
def _rewrite_obs(edir: Path, change) -> None:
    """Load an episode's low_dim_obs.pkl with the fixture's stand-in classes, change it, write it."""
    with F.rlbench_modules():
        demo = pickle.loads((edir / "low_dim_obs.pkl").read_bytes())
        change(demo)
        (edir / "low_dim_obs.pkl").write_bytes(pickle.dumps(demo))


class _Huge:
    """Pickles as numpy's array reconstruction asking for a 90 TiB array."""

    def __reduce__(self):
        return (np.ndarray.__reduce__(np.zeros(1))[0], (np.ndarray, (90 * 2 ** 40,), b"b"))


@pytest.fixture(scope="module")
def rl_dataset(tmp_path_factory):
    return F.write_dataset(tmp_path_factory.mktemp("rl") / "train")


def _import(root: Path, out: Path, *extra):
    code, msg = invoke("import-rlbench", root, "--out", out, "--quiet", *extra)
    man = read_manifest(out) if (out / "manifest.json").is_file() else None
    return code, msg, man


def _reasons(man) -> dict:
    return {i["uid"]: i["reason"] for i in man["items"] if i["status"] != "ok"}


def test_links_out_of_the_data_set_are_left_out_unless_asked_for(rl_dataset, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(rl_dataset / "close_jar", root / "close_jar")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    png = root / "close_jar/variation0/episodes/episode0/front_rgb/3.png"
    shutil.move(png, elsewhere / "3.png")
    png.symlink_to(elsewhere / "3.png")
    shutil.move(root / "close_jar/variation1/episodes/episode0", elsewhere / "ep")
    (root / "close_jar/variation1/episodes/episode0").symlink_to(elsewhere / "ep")
    inside = root / "close_jar/variation0/episodes/episode1/front_rgb/5.png"  # a link within DIR is fine
    shutil.move(inside, root / "close_jar/f5.png")
    inside.symlink_to(root / "close_jar/f5.png")
    before = tree(elsewhere)
    code, msg, man = _import(root, tmp_path / "a.zarr")
    assert code == 0
    r = _reasons(man)
    assert set(r) == {"close_jar/variation0/episode0", "close_jar/variation1/episode0"}
    assert "front_rgb/3.png: a link to" in r["close_jar/variation0/episode0"] and "--follow-symlinks" in msg
    assert "outside the data set" in r["close_jar/variation1/episode0"]
    code, msg, man = _import(root, tmp_path / "b.zarr", "--follow-symlinks")
    assert code == 0 and man["summary"]["ok"] == 3 and not _reasons(man)
    assert tree(elsewhere) == before


def test_a_pickle_asking_for_a_huge_array_leaves_its_episode_out(rl_dataset, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(rl_dataset / "close_jar", root / "close_jar")
    (root / "close_jar/variation0/episodes/episode1/low_dim_obs.pkl").write_bytes(pickle.dumps([_Huge()]))
    code, msg, man = _import(root, tmp_path / "o.zarr")
    assert code == 0 and man["summary"]["ok"] == 2
    reason = _reasons(man)["close_jar/variation0/episode1"]
    assert "low_dim_obs.pkl" in reason and "more than the" in reason and "byte file holds" in reason


def test_bad_fields_cameras_and_short_episodes_are_left_out_with_their_file_named(rl_dataset, tmp_path):
    root = tmp_path / "data"
    for k in range(6):
        shutil.copytree(rl_dataset / "close_jar/variation0/episodes/episode0",
                        root / f"close_jar/variation0/episodes/episode{k}")
    shutil.copy(rl_dataset / "close_jar/variation0/variation_descriptions.pkl", root / "close_jar/variation0")
    ep = root / "close_jar/variation0/episodes"

    def joints(d):
        d._observations[4].joint_positions = "abcdefg"

    def ignore(d):
        d._observations[2].ignore_collisions = np.zeros(3)

    def nan_k(d):
        d._observations[0].misc["front_camera_intrinsics"] = np.full((3, 3), np.nan)

    def near_far(d):
        d._observations[0].misc["front_camera_near"] = 5.0

    def one(d):
        d._observations = d._observations[:1]

    for k, change in enumerate((joints, ignore, nan_k, near_far, one), start=1):
        _rewrite_obs(ep / f"episode{k}", change)
    code, msg, man = _import(root, tmp_path / "o.zarr", "--cameras", "front")
    assert code == 0, msg
    r = _reasons(man)
    u = "close_jar/variation0/episode{}".format
    assert set(r) == {u(k) for k in range(1, 6)} and man["summary"]["ok"] == 1
    assert "low_dim_obs.pkl: observation 4: joint_positions is not numbers" in r[u(1)]
    assert "observation 2: ignore_collisions must be one number" in r[u(2)]
    assert "NaN or infinity" in r[u(3)]
    assert "need 0 <= near < far" in r[u(4)]
    assert "no keyframe" in r[u(5)]
    assert all(str(ep) in r[u(k)] for k in range(1, 6))
    from mvpdata.store.demos import open_demos

    assert [e["index"] for e in open_demos(tmp_path / "o.zarr").episodes] == [0]


def test_two_spellings_of_one_episode_and_a_task_folder_not_in_utf8(rl_dataset, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(rl_dataset / "close_jar", root / "close_jar")
    shutil.copytree(root / "close_jar/variation0/episodes/episode1", root / "close_jar/variation0/episodes/episode01")
    os.mkdir(os.fsencode(root) + b"/bad\xff_task")
    shutil.copytree(rl_dataset / "close_jar/variation1", os.fsdecode(os.fsencode(root) + b"/bad\xff_task/variation0"))
    code, msg, man = _import(root, tmp_path / "o.zarr")
    assert code == 0, msg
    uids = [i["uid"] for i in man["items"] if i["status"] == "ok"]
    assert len(uids) == len(set(uids)) == 3
    skipped = {i["uid"]: i["reason"] for i in man["items"] if i["status"] == "skipped"}
    assert "close_jar/variation0/episodes/episode01" in skipped
    assert "RLBench reads episode1" in skipped["close_jar/variation0/episodes/episode01"]
    assert any("not UTF-8" in why for why in skipped.values()) and "bad\\xff_task" in msg
    code, msg, _ = _import(root, tmp_path / "o.zarr")  # a rerun is up to date, not an error
    assert code == 0


# ------------------------------------------------------------------------ silently wrong exports
def test_export_lerobot_refuses_repeated_cameras_and_reads_index_lists_strictly(stores, tmp_path):
    d = stores / "d.zarr"
    for args, message in [
        (["--cameras", "front,front"], "--cameras names front more than once"),
        (["--episodes", "0,0"], "index 0 is named more than once"),
        (["--episodes", "0-"], "'0-' is not an index or a range"),
        (["--episodes", "5-2"], "the range '5-2' runs backwards"),
        (["--episodes", "-1"], "'-1' is not an index"),
        (["--episodes", "0,,3"], "'' is not an index"),
        (["--episodes", "a"], "'a' is not an index"),
        (["--episodes", "1.0"], "'1.0' is not an index"),
    ]:
        code, out = invoke("export", "lerobot", d, "--out", tmp_path / "le", *args)
        # a value the option cannot take is a usage error (2, as click's own), one the settings refuse 1
        assert code == (2 if args[0] == "--episodes" else 1), (args, out)
        assert message in out and "--" + args[0][2:] in out and "invalid literal" not in out, (args, out)
        assert len(out.strip().splitlines()) == 1
    assert not (tmp_path / "le").exists()
    from mvpdata.cli import parse_indices

    assert parse_indices("0,3,5-7", "--episodes") == (0, 3, 5, 6, 7)


# ------------------------------------------------------------------------ readers
def test_readers_take_globs_and_lists_and_refuse_a_store_and_its_own_shards(stores):
    from mvpdata.store.points import open_points
    from mvpdata.store.views import open_views

    one = open_points(stores / "p.zarr")
    many = open_points([stores / "p.zarr"])
    assert many.uids == one.uids
    assert open_points(str(stores / "p*.zarr")).uids == one.uids
    assert (open_points(str(stores / "p*.zarr"))[1][1] == one[1][1]).all()
    shards = open_views(str(stores / "views-[01].zarr"))
    assert sorted(shards.uids) == sorted(open_views(stores / "views-merged.zarr").uids)
    with pytest.raises(ValueError, match=r"views-merged\.zarr and .*views-[01]\.zarr both hold"):
        open_views(str(stores / "views-*.zarr"))
    code, out = invoke("train", "mae", "--views", str(stores / "views-*.zarr"), "--out", stores / "never")
    assert code == 1 and "both hold" in out and "merged store and its own shards" in out
    assert not (stores / "never").exists()
    points_copy = stores / "p-copy.zarr"
    shutil.copytree(stores / "p.zarr", points_copy)
    try:
        with pytest.raises(ValueError, match="both hold 'duck'"):
            open_points([stores / "p.zarr", points_copy])
    finally:
        shutil.rmtree(points_copy)


def test_every_shard_option_says_i_counts_from_zero():
    for cmd in ("build-objaverse", "build-3dfront", "build-scenes", "collect-demos", "render-views"):
        code, out = invoke(cmd, "--help")
        assert code == 0 and "I counting from 0: 0 <= I < N" in " ".join(out.split()), cmd


# ------------------------------------------------------------------------ cluster
def _fake_bin(tmp_path: Path) -> dict:
    """srun and scontrol that print what they were given; an env that finds them first."""
    b = tmp_path / "bin"
    b.mkdir()
    (b / "srun").write_text('#!/bin/sh\necho "srun $* SRUN_CPUS_PER_TASK=$SRUN_CPUS_PER_TASK"\n')
    (b / "scontrol").write_text('#!/bin/sh\necho node-a; echo node-b\n')
    for f in b.iterdir():
        f.chmod(0o755)
    return {"PATH": f"{b}:{os.environ['PATH']}", "HOME": str(tmp_path)}


def test_a_failed_shard_reruns_alone_with_the_builds_own_n(tmp_path):
    script = ROOT / "scripts/slurm/build-shards.sbatch"
    env = {**_fake_bin(tmp_path), "MVP": "echo mvpdata", "SLURM_CPUS_PER_TASK": "4"}
    for task, count in (("7", "1"), ("31", "32")):  # --array=7 alone; the last of --array=0-31
        r = subprocess.run(["bash", str(script), "builtin:pybullet", str(tmp_path / "d"), "32"], capture_output=True,
                           text=True, env={**env, "SLURM_ARRAY_TASK_ID": task, "SLURM_ARRAY_TASK_COUNT": count})
        assert r.returncode == 0, r.stderr
        assert f"--shard {task}/32" in r.stdout and f"points-{task}.zarr" in r.stdout
        assert "--samples-per-shard" not in r.stdout  # unset: render-views sizes shards by the store
    r = subprocess.run(["bash", str(script), "builtin:pybullet", str(tmp_path / "d"), "32"], capture_output=True,
                       text=True, env={**env, "SLURM_ARRAY_TASK_ID": "32"})
    assert r.returncode == 2 and "not a slice of 32" in r.stderr
    r = subprocess.run(["bash", str(script), "builtin:pybullet", str(tmp_path / "d")], capture_output=True, text=True,
                       env={**env, "SLURM_ARRAY_TASK_ID": "3"})
    assert r.returncode != 0 and "number of shards" in r.stderr
    # with a selection file (written once by --select-to) and shards of 1024 samples
    r = subprocess.run(["bash", str(script), "/shared/objaverse", str(tmp_path / "d"), "100", "/shared/sel.parquet"],
                       capture_output=True, text=True,
                       env={**env, "SLURM_ARRAY_TASK_ID": "42", "SAMPLES_PER_SHARD": "1024"})
    assert r.returncode == 0, r.stderr
    assert "--uids /shared/sel.parquet" in r.stdout and "--shard 42/100" in r.stdout
    assert "--samples-per-shard 1024" in r.stdout


def test_the_torchrun_job_keeps_the_global_batch_passes_cpus_to_srun_and_has_a_port_of_its_own(tmp_path):
    script = ROOT / "scripts/slurm/train-torchrun.sbatch"
    env = {**_fake_bin(tmp_path), "SLURM_NNODES": "2", "SLURM_CPUS_PER_TASK": "64", "SLURM_JOB_NODELIST": "node-[a-b]"}
    out = []
    for job, nodes in (("1234", "2"), ("1235", "6")):
        r = subprocess.run(["bash", str(script), "/shared/mvp"], capture_output=True, text=True,
                           env={**env, "SLURM_JOB_ID": job, "SLURM_NNODES": nodes})
        assert r.returncode == 0, r.stderr
        out.append(r.stdout)
    assert "--cpus-per-task 64" in out[0] and "SRUN_CPUS_PER_TASK=64" in out[0]
    assert "node-a:21234" in out[0] and "node-a:21235" in out[1]
    assert "--batch-size 3 " in out[0] and "--batch-size 1 " in out[1]
    text = script.read_text()
    assert "#SBATCH --mem=" in text
    r = subprocess.run(["bash", str(script), "/shared/mvp"], capture_output=True, text=True,
                       env={**env, "SLURM_JOB_ID": "1", "SLURM_NNODES": "5"})
    assert r.returncode == 2 and "does not split over 40 processes" in r.stderr


def test_the_seeds_job_refuses_a_cuda_run_without_a_gpu(tmp_path):
    script = ROOT / "scripts/slurm/seeds.sbatch"
    env = {"PATH": os.environ["PATH"], "SLURM_ARRAY_TASK_ID": "3", "MVP": "echo mvpdata", "MVP_PY": "false"}
    r = subprocess.run(["bash", str(script), "pipelines/default.toml", "--set", "policy.device=cuda"],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 2 and "sbatch --gpus=1" in r.stderr


def test_a_resume_under_another_global_batch_is_refused_and_the_same_one_is_not(stores, tmp_path):
    """A run killed at 1 x batch 4 may resume as any W x B = 4 (the same samples, the same rates);
    another global batch is refused, naming both."""
    import mvpdata.configs.models as rvt
    from mvpdata.configs.train import MaeConfig, MaeParams, TrainConfig
    from mvpdata.train.loop import CKPT_NAME
    from mvpdata.train.mae import train_mae
    from mvpdata.train.optim import train_identity

    small = rvt.arch_config("small", attn_dim=32, attn_heads=2, attn_dim_head=16, im_channels=8, final_dim=8)
    old = rvt.ARCHS["small"]
    rvt.ARCHS["small"] = small
    try:
        kw = dict(params=MaeParams(mae=MaeConfig(decoder_dim=16, decoder_heads=2, decoder_depth=1), val_fraction=0.0),
                  workers=0, progress=False)
        cfg = TrainConfig(steps=4, batch_size=2, warmup=1, ckpt_every=1)
        assert train_mae(stores / "views-merged.zarr", tmp_path / "r", train=cfg, stop_after=2, **kw) is None
        ck = torch.load(tmp_path / "r" / CKPT_NAME, weights_only=True)
        assert ck["processes"] == 1 and ck["train_config"]["batch_size"] == 2
        ck["processes"] = 2  # as a 2-process run of batch 2 (global 4) leaves it
        torch.save(ck, tmp_path / "r" / CKPT_NAME)
        with pytest.raises(ValueError, match=r"global batch of 4 \(2 process\(es\) x --batch-size 2\); resuming as "
                                             r"1 x 2 = 2 would change the training"):
            train_mae(stores / "views-merged.zarr", tmp_path / "r", train=cfg, **kw)
    finally:
        rvt.ARCHS["small"] = old
    # the identity names the global batch, so 2 x 2 and 1 x 4 are one run
    os.environ["WORLD_SIZE"] = "2"
    try:
        two = train_identity(TrainConfig(batch_size=2))
    finally:
        del os.environ["WORLD_SIZE"]
    assert two == train_identity(TrainConfig(batch_size=4))


def test_epochs_count_global_batches():
    from mvpdata.configs.train import TrainConfig, rvt_steps
    from mvpdata.train.optim import with_epochs

    assert with_epochs(TrainConfig(batch_size=3), 15, 300, processes=1).steps == 1500
    assert with_epochs(TrainConfig(batch_size=3), 15, 300, processes=4).steps == 375
    assert rvt_steps(3, 4) * 4 == rvt_steps(3, 1) or abs(rvt_steps(3, 4) * 4 - rvt_steps(3, 1)) < 4 * 100


def test_eval_saves_no_rollout_frames_through_a_link_planted_at_its_frames_folder(tmp_path):
    """eval --save-frames writes out/frames/*.png: a link planted at frames is refused in one line
    naming it, before any episode runs, and the folder it points to is left as it was."""
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "keep.png").write_bytes(b"keep")
    before = tree(outside)
    from mvpdata.core.outputs import BUILD_FILE

    out = tmp_path / "eval"
    args = ("eval", "--expert", "--tasks", "open_drawer", "--episodes", "1", "--save-frames", "1", "--out", out, "--quiet")
    assert invoke(*args)[0] == 0 and any((out / "frames").iterdir())
    # as a run killed before its manifest leaves it, with a link planted where its frames go
    man = json.loads((out / "manifest.json").read_text())
    (out / BUILD_FILE).write_text(json.dumps(man["identity"]))
    (out / "manifest.json").unlink()
    shutil.rmtree(out / "frames")
    (out / "frames").symlink_to(outside, target_is_directory=True)
    code, text = invoke(*args)
    assert code == 1 and len(text.strip().splitlines()) == 1, text
    assert "frames" in text and "link" in text and "Traceback" not in text
    assert tree(outside) == before


def test_eval_writes_no_rollout_file_through_a_link_planted_at_its_name(tmp_path):
    """A link planted where a kept rollout's picture and record go (frames/<task>-<seed>.png, .npz)
    is replaced by the file, never written through: the files it points to are left as they were."""
    from mvpdata.core.outputs import BUILD_FILE

    outside = tmp_path / "outside"
    outside.mkdir()
    out = tmp_path / "eval"
    args = ("eval", "--expert", "--tasks", "open_drawer", "--episodes", "1", "--save-frames", "1", "--out", out, "--quiet")
    assert invoke(*args)[0] == 0
    names = sorted(p.name for p in (out / "frames").iterdir())
    assert [n.rsplit(".", 1)[1] for n in names] == ["npz", "png"]
    man = json.loads((out / "manifest.json").read_text())
    (out / BUILD_FILE).write_text(json.dumps(man["identity"]))  # as a run killed before its first episode
    (out / "manifest.json").unlink()
    (out / "results.jsonl").unlink()
    for n in names:
        (outside / n).write_bytes(b"keep")
        (out / "frames" / n).unlink()
        (out / "frames" / n).symlink_to(outside / n)
    before = tree(outside)
    assert invoke(*args)[0] == 0
    assert tree(outside) == before
    assert all((out / "frames" / n).is_file() and not (out / "frames" / n).is_symlink() for n in names)
