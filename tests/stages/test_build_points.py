"""build-objaverse end to end: real files -> real zarr store, manifest, failures, resume, workers."""

import gzip
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import zarr
from click.testing import CliRunner
from meshes import quad, write_glb

from mvpdata import contract
from mvpdata.cli import main
from mvpdata.configs.stages import PointParams
from mvpdata.core.errors import StageError
from mvpdata.core.manifest import read_manifest
from mvpdata.core.verify import verify
from mvpdata.stages.build_points import build_points
from mvpdata.store import open_points

SMALL = PointParams(points=500, objects_per_shard=4)


def _hashes(path):
    return {k: v["sha256"] for k, v in read_manifest(path)["outputs"].items()}


@pytest.fixture(scope="module")
def built(corpus, tmp_path_factory):
    root, what = corpus
    out = tmp_path_factory.mktemp("b") / "points.zarr"
    man = build_points(str(root), out, params=SMALL, workers=1, progress=False)
    return out, man, what


def test_store_holds_every_good_object_and_reasons_for_the_bad(built):
    out, man, what = built
    items = {it["uid"]: it for it in man["items"]}
    assert set(items) == set(what)
    for uid, expect in what.items():
        assert items[uid]["status"] == expect, (uid, items[uid])
    reasons = {uid: items[uid]["reason"] for uid in what if what[uid] == "failed"}
    assert "cannot parse" in reasons["corrupt.glb"] and "corrupt.glb" in reasons["corrupt.glb"]
    assert "empty" in reasons["empty.obj"]
    assert "empty" in reasons["points_only.glb"]
    assert "non-finite" in reasons["nan.glb"]
    assert "missing texture" in reasons["missing_tex/m.obj"] and "nowhere.png" in reasons["missing_tex/m.obj"]
    pts = open_points(out)
    assert len(pts) == sum(v == "ok" for v in what.values())
    for uid, xyz, rgb in pts:
        assert what[uid] == "ok"
        assert xyz.shape == (500, 3) and xyz.dtype == np.float32 and rgb.shape == (500, 3) and rgb.dtype == np.uint8
        assert contract.in_bounds(xyz).all()
        lo, hi = xyz.min(0), xyz.max(0)
        assert np.allclose((lo + hi) / 2, contract.SCENE_CENTER, atol=1e-4)
        assert np.isclose((hi - lo).max(), 0.8, atol=1e-4)


def test_colours_survive_into_the_store(built):
    out, _, _ = built
    pts = open_points(out)
    by_uid = {uid: rgb for uid, _, rgb in pts}
    assert np.all(np.abs(by_uid["textured.glb"].astype(int) - [200, 100, 50]) <= 1)
    assert np.all(by_uid["factor.glb"] == [0, 255, 0])
    assert np.all(np.abs(by_uid["vcolor.ply"].astype(int) - [10, 200, 30]) <= 1)
    assert np.all(np.abs(by_uid["objdir/tile.obj"].astype(int) - [30, 60, 90]) <= 1)
    i = pts.uids.index("sub/box.ply")
    assert np.allclose(np.linalg.norm(pts.normals(i), axis=1), 1, atol=1e-5)


def test_gltf_is_turned_z_up(built):
    # the glb quad lies in its xy plane; y-up -> z-up turns that into the world's xz plane
    out, _, _ = built
    xyz = {uid: x for uid, x, _ in open_points(out)}["factor.glb"]
    assert np.ptp(xyz[:, 1]) < 1e-5 and np.ptp(xyz[:, 2]) > 0.7


def test_manifest_records_inputs_params_and_hashes(built):
    out, man, _ = built
    assert man["stage"] == "build-objaverse" and man["seed"] == 0 and man["params"]["points"] == 500
    files = {os.path.basename(r["path"]): r for r in man["inputs"]}
    assert {"tile.obj", "tile.mtl", "tile.png", "textured.glb"} <= set(files)
    assert all(len(r["sha256"]) == 64 and r["size"] > 0 for r in man["inputs"])
    assert set(man["outputs"]) == {"xyz", "rgb", "normals", "offsets", "status", "uids"}
    assert verify(out) == []


def test_verify_names_a_corrupted_array(built, tmp_path):
    out, _, _ = built
    copy = tmp_path / "copy.zarr"
    shutil.copytree(out, copy)
    arr = zarr.open_group(str(copy), mode="r+")["rgb"]
    arr[3] = arr[3] + 1
    problems = verify(copy)
    assert len(problems) == 1 and problems[0].startswith("rgb:")
    res = CliRunner().invoke(main, ["manifest", "verify", str(copy)])
    assert res.exit_code == 1 and "rgb" in res.output


def test_same_bytes_for_any_worker_count_and_shards_partition(corpus, tmp_path, built):
    root, what = corpus
    ref, _, _ = built
    two = build_points(str(root), tmp_path / "w2.zarr", params=SMALL, workers=2, progress=False)
    assert _hashes(tmp_path / "w2.zarr") == _hashes(ref)
    parts = [build_points(str(root), tmp_path / f"s{i}.zarr", params=SMALL, shard=(i, 3), progress=False) for i in range(3)]
    uids = [it["uid"] for m in parts for it in m["items"]]
    assert sorted(uids) == sorted(what) and len(set(uids)) == len(uids)
    assert two["summary"] == read_manifest(ref)["summary"]


def test_rerun_is_up_to_date_and_other_settings_are_refused(corpus, built):
    root, _ = corpus
    out, man, _ = built
    again = build_points(str(root), out, params=SMALL, progress=False)
    assert again["created"] == man["created"]  # nothing rebuilt
    with pytest.raises(StageError, match="points"):
        build_points(str(root), out, params=PointParams(points=600, objects_per_shard=4), progress=False)


def test_max_failures_stops_the_build(corpus, tmp_path):
    root, _ = corpus
    with pytest.raises(RuntimeError, match="max-failures"):
        build_points(str(root), tmp_path / "mf.zarr", params=PointParams(points=100, objects_per_shard=1),
                     max_failures=0, progress=False)


def test_kill_minus_nine_then_resume_gives_the_same_hashes(tmp_path):
    src = tmp_path / "many"
    src.mkdir()
    v, f, uv = quad()
    for i in range(40):
        write_glb(src / f"q{i:02d}.glb", vertices=v * (1 + i), faces=f, factor=(i / 40, 0.5, 0.2, 1.0))
    args = ["build-objaverse", "--source", str(src), "--points", "20000", "--objects-per-shard", "1", "--quiet"]
    ref = tmp_path / "ref.zarr"
    assert CliRunner().invoke(main, args + ["--out", str(ref)]).exit_code == 0
    out = tmp_path / "killed.zarr"
    proc = subprocess.Popen([sys.executable, "-m", "mvpdata.cli", *args, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ledger = out / contract.LEDGER_DIR
    deadline = time.time() + 60
    while time.time() < deadline and not (ledger.is_dir() and len(list(ledger.glob("*.json"))) >= 5):
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / contract.MANIFEST_NAME).exists(), "build finished before the kill; make it longer"
    with pytest.raises(ValueError, match="not finished"):
        open_points(out)
    # the killed process's time up to its last kept shard waits in the clock file
    from mvpdata.core.outputs import CLOCK_FILE

    kept = json.loads((out / CLOCK_FILE).read_text())["kept_s"]
    assert kept > 0
    res = CliRunner().invoke(main, args + ["--out", str(out)])
    assert res.exit_code == 0, res.output
    assert _hashes(out) == _hashes(ref)
    assert verify(out) == []
    # and the resumed manifest counts it (a run in one process counts nothing earlier)
    assert read_manifest(out)["earlier_seconds"] == kept and read_manifest(ref)["earlier_seconds"] == 0
    assert not (out / CLOCK_FILE).exists()


def test_objaverse_layout_with_licences_and_missing_objects(tmp_path):
    base = tmp_path / "objaverse" / "hf-objaverse-v1"
    v, f, _ = quad()
    paths, ann = {}, {}
    for i, lic in enumerate(["by", "by-nc", "cc0"]):
        uid = f"{i:032x}"
        rel = f"glbs/000-000/{uid}.glb"
        (base / "glbs" / "000-000").mkdir(parents=True, exist_ok=True)
        write_glb(base / rel, vertices=v, faces=f, factor=(1, 1, 1, 1))
        paths[uid] = rel
        ann[uid] = {"name": f"obj{i}", "license": lic}
    paths["f" * 32] = "glbs/000-001/" + "f" * 32 + ".glb"  # listed but never downloaded
    (base / "metadata").mkdir()
    with gzip.open(base / "object-paths.json.gz", "wt") as fh:
        json.dump(paths, fh)
    with gzip.open(base / "metadata" / "000-000.json.gz", "wt") as fh:
        json.dump(ann, fh)
    man = build_points(str(tmp_path / "objaverse"), tmp_path / "o.zarr", params=SMALL, licenses=["by", "cc0"], progress=False)
    assert [it["uid"] for it in man["items"]] == [f"{0:032x}", f"{2:032x}"]
    assert {r["license"] for r in man["inputs"]} == {"by", "cc0"}
    uids = tmp_path / "uids.txt"
    uids.write_text(f"{1:032x}\n" + "f" * 32 + "\n")
    res = CliRunner().invoke(main, ["build-objaverse", "--source", str(tmp_path / "objaverse"), "--out",
                                    str(tmp_path / "u.zarr"), "--points", "200", "--uids", str(uids), "--quiet"])
    assert res.exit_code == 0, res.output
    items = {it["uid"]: it for it in read_manifest(tmp_path / "u.zarr")["items"]}
    assert items[f"{1:032x}"]["status"] == "ok"
    assert items["f" * 32]["status"] == "failed" and "not found" in items["f" * 32]["reason"]


def test_the_textured_builtin_source_dresses_each_object_the_same_way_everywhere(tmp_path):
    """builtin:pybullet-textured: the same uids as builtin:pybullet, each under a texture of
    pybullet_data chosen by its uid; a one-colour object gets patterns, and the texture image is
    among the object's recorded inputs."""
    from mvpdata.sources import builtin

    assert builtin.dressing("mug") == builtin.dressing("mug") != builtin.dressing("duck")
    assert all((builtin.data_path() / t).is_file() for t in builtin.TEXTURES)
    uids = tmp_path / "uids.txt"
    uids.write_text("mug\nrandom_urdfs/000\n")
    for src, name in (("builtin:pybullet", "plain"), ("builtin:pybullet-textured", "dressed")):
        res = CliRunner().invoke(main, ["build-objaverse", "--source", src, "--out", str(tmp_path / f"{name}.zarr"),
                                        "--points", "2000", "--uids", str(uids), "--quiet"])
        assert res.exit_code == 0, res.output
    plain = {uid: c for uid, _, c in open_points(tmp_path / "plain.zarr")}
    dressed = {uid: (x, c) for uid, x, c in open_points(tmp_path / "dressed.zarr")}
    assert set(plain) == set(dressed) == {"mug", "random_urdfs/000"}
    assert plain["mug"].std(0).max() < 5 and dressed["mug"][1].std(0).max() > 10  # one red, then a pattern
    assert np.array_equal(dressed["mug"][0], next(x for u, x, _ in open_points(tmp_path / "plain.zarr") if u == "mug"))
    tex = builtin.dressing("mug")["texture"]
    inputs = read_manifest(tmp_path / "dressed.zarr")["inputs"]
    assert any(r["uid"] == "mug" and r["path"] == tex for r in inputs), inputs


def test_builtin_pybullet_slice(tmp_path):
    uids = tmp_path / "uids.txt"
    uids.write_text("duck\nmug\nrandom_urdfs/000\nrandom_urdfs/168\nno_such_thing\n")
    res = CliRunner().invoke(main, ["build-objaverse", "--source", "builtin:pybullet", "--out", str(tmp_path / "b.zarr"),
                                    "--points", "2000", "--uids", str(uids), "--workers", "2", "--quiet"])
    assert res.exit_code == 0, res.output
    man = read_manifest(tmp_path / "b.zarr")
    status = {it["uid"]: it["status"] for it in man["items"]}
    assert status == {"duck": "ok", "mug": "ok", "random_urdfs/000": "ok", "random_urdfs/168": "failed",
                      "no_such_thing": "failed"}  # a uid the source lacks is recorded, not dropped
    reason = {it["uid"]: it.get("reason", "") for it in man["items"]}["no_such_thing"]
    assert "not found in builtin:pybullet" in reason
    rgb = {uid: c for uid, _, c in open_points(tmp_path / "b.zarr")}
    assert np.median(rgb["mug"], axis=0).tolist() == [255, 51, 51]  # the URDF colour, rgba 1 0.2 0.2
    assert rgb["random_urdfs/000"][:, 2].mean() > 200  # its URDF colours it blue
    assert len(np.unique(rgb["duck"], axis=0)) > 20  # textured
    res = CliRunner().invoke(main, ["manifest", "show", str(tmp_path / "b.zarr")])
    assert res.exit_code == 0 and "random_urdfs/168" in res.output and "non-finite" in res.output


def test_cli_lists_the_stages():
    res = CliRunner().invoke(main, ["--help"])
    assert res.exit_code == 0 and "build-objaverse" in res.output and "manifest" in res.output


def test_verify_against_a_committed_manifest(built, tmp_path, corpus):
    out, man, _ = built
    ref = tmp_path / "ref.json"
    ref.write_text(json.dumps(man))
    assert CliRunner().invoke(main, ["manifest", "verify", str(out), "--against", str(ref)]).exit_code == 0
    man["outputs"]["xyz"]["sha256"] = "0" * 64
    ref.write_text(json.dumps(man))
    res = CliRunner().invoke(main, ["manifest", "verify", str(out), "--against", str(ref)])
    assert res.exit_code == 1 and "xyz: differs from the reference" in res.output


def _annotated_root(tmp_path, n=12):
    """An Objaverse root in the objaverse package's layout: object-paths, metadata shards with
    Sketchfab's annotation fields, lvis-annotations; objects 0..n-1 on disk as GLBs."""
    base = tmp_path / "objaverse" / "hf-objaverse-v1"
    v, f, _ = quad()
    paths, ann = {}, {}
    for i in range(n):
        uid = f"{i:032x}"
        rel = f"glbs/000-00{i % 2}/{uid}.glb"
        (base / rel).parent.mkdir(parents=True, exist_ok=True)
        write_glb(base / rel, vertices=v, faces=f, factor=(1, 1, 1, 1))
        paths[uid] = rel
        ann[uid] = {"name": f"obj{i}", "license": "by" if i % 3 else "by-nc", "faceCount": 100 * i,
                    "vertexCount": 60 * i, "likeCount": i, "viewCount": 10 * i,
                    "staffpickedAt": "2021-01-01T00:00:00" if i % 4 == 0 else None}
    (base / "metadata").mkdir()
    for shard in (0, 1):
        with gzip.open(base / "metadata" / f"000-00{shard}.json.gz", "wt") as fh:
            json.dump({u: a for j, (u, a) in enumerate(ann.items()) if j % 2 == shard}, fh)
    with gzip.open(base / "object-paths.json.gz", "wt") as fh:
        json.dump(paths, fh)
    with gzip.open(base / "lvis-annotations.json.gz", "wt") as fh:
        json.dump({"mug": [f"{i:032x}" for i in (1, 2, 3, 5, 8)], "chair": [f"{i:032x}" for i in (9, 10)]}, fh)
    return tmp_path / "objaverse"


def test_selection_by_annotations(tmp_path):
    from mvpdata.configs.stages import Selection
    from mvpdata.sources.objaverse import items

    root = _annotated_root(tmp_path)
    uid = lambda i: f"{i:032x}"  # noqa: E731
    rep = {}
    got = [it.uid for it in items(root, selection=Selection(min_faces=200, max_faces=900, min_likes=3), report=rep)]
    assert got == [uid(i) for i in range(3, 10)]
    assert rep["considered"] == 12 and rep["kept"] == 7 and rep["dropped"] == {"faces": 4, "likes": 1}
    assert [it.uid for it in items(root, selection=Selection(staff_picks=True))] == [uid(0), uid(4), uid(8)]
    assert [it.uid for it in items(root, selection=Selection(lvis=("chair",)))] == [uid(9), uid(10)]
    assert len(items(root, selection=Selection(lvis=()))) == 7
    q = tmp_path / "quality.csv"
    q.write_text("uid,score\n" + "".join(f"{uid(i)},{i / 10}\n" for i in range(12)))
    assert [it.uid for it in items(root, selection=Selection(quality=str(q), min_quality=0.95))] == [uid(10), uid(11)]
    a = [it.uid for it in items(root, selection=Selection(limit=5, seed=1))]
    assert len(a) == 5 and a == sorted(a) and a == [it.uid for it in items(root, selection=Selection(limit=5, seed=1))]
    assert a != [it.uid for it in items(root, selection=Selection(limit=5, seed=2))]
    with pytest.raises(Exception, match="no LVIS category sofa"):
        items(root, selection=Selection(lvis=("sofa",)))


def test_build_objaverse_records_the_selection_and_shards_keep_it(tmp_path):
    root = _annotated_root(tmp_path)
    args = ["build-objaverse", "--source", str(root), "--points", "200", "--min-views", "20", "--limit", "6", "--quiet"]
    res = CliRunner().invoke(main, args + ["--out", str(tmp_path / "all.zarr")])
    assert res.exit_code == 0, res.output
    assert "selected 6 of 12 annotated objects (dropped: views 2, limit 4)" in res.output
    man = read_manifest(tmp_path / "all.zarr")
    assert man["selection"]["kept"] == 6 and man["identity"]["selection"]["limit"] == 6
    shards = []
    for i in range(2):
        res = CliRunner().invoke(main, args + ["--out", str(tmp_path / f"s{i}.zarr"), "--shard", f"{i}/2"])
        assert res.exit_code == 0, res.output
        shards += [it["uid"] for it in read_manifest(tmp_path / f"s{i}.zarr")["items"]]
    assert sorted(shards) == [it["uid"] for it in man["items"]]  # the sample is drawn before slicing


def test_two_forked_workers_give_the_bytes_of_one_process(tmp_path):
    """`mvpdata build-objaverse --workers 2` in its own process (no torch loaded, so the workers
    are forked, as a user's command forks them) writes what one process writes."""
    import subprocess
    import sys

    uids = tmp_path / "uids.txt"
    uids.write_text("\n".join(["duck", "mug", "lego", "teddy"] + [f"random_urdfs/{i:03d}" for i in range(8)]))
    args = ["--source", "builtin:pybullet", "--points", "500", "--uids", str(uids), "--objects-per-shard", "2", "--quiet"]
    r = subprocess.run([sys.executable, "-m", "mvpdata", "build-objaverse", "--out", str(tmp_path / "two.zarr"),
                        "--workers", "2", *args], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    res = CliRunner().invoke(main, ["build-objaverse", "--out", str(tmp_path / "one.zarr"), "--workers", "1", *args])
    assert res.exit_code == 0, res.output
    assert read_manifest(tmp_path / "two.zarr")["outputs"] == read_manifest(tmp_path / "one.zarr")["outputs"]


def _red_and_green(tmp_path):
    """A folder of two quads, a.glb red and b.glb green; with the quad's vertices and faces."""
    src = tmp_path / "meshes"
    src.mkdir()
    v, f, _ = quad()
    write_glb(src / "a.glb", vertices=v, faces=f, factor=(1, 0, 0, 1))
    write_glb(src / "b.glb", vertices=v, faces=f, factor=(0, 1, 0, 1))
    return src, v, f


def test_a_rewritten_mesh_makes_its_build_stale(tmp_path):
    """The identity covers the bytes of every file a build read: a mesh rewritten under the same
    name (same size or not) is found, a file only touched is not, through the real CLI."""
    import os

    from cli_helpers import invoke

    src, v, f = _red_and_green(tmp_path)
    out = tmp_path / "p.zarr"
    args = ["build-objaverse", "--source", src, "--out", out, "--points", 300, "--quiet"]
    assert invoke(*args)[0] == 0
    before = _hashes(out)
    st = os.stat(src / "b.glb")
    os.utime(src / "b.glb", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # touched, bytes the same
    code, text = invoke(*args)
    assert code == 0 and _hashes(out) == before, text
    write_glb(src / "b.glb", vertices=v, faces=f, factor=(0, 0, 1, 1))  # same size, other colour
    assert (src / "b.glb").stat().st_size == st.st_size
    code, text = invoke(*args)
    assert code == 1 and "b.glb: rewritten since it was built" in text and "--overwrite" in text
    assert len(text.strip().splitlines()) == 1 and _hashes(out) == before
    code, text = invoke(*args, "--overwrite")
    assert code == 0, text
    rgb = {uid: c for uid, _, c in open_points(out)}
    assert (rgb["b.glb"] == [0, 0, 255]).all()
    assert invoke(*args)[0] == 0  # the rebuilt store is up to date


def test_a_pipeline_rebuilds_a_build_whose_mesh_was_rewritten_when_asked(tmp_path):
    from cli_helpers import invoke

    src, v, f = _red_and_green(tmp_path)
    pipe = tmp_path / "p.toml"
    pipe.write_text(f'[[stage]]\nname = "points"\ncommand = "build-objaverse"\nsource = "{src}"\n'
                    f'out = "{tmp_path}/p.zarr"\npoints = 300\n')
    assert invoke("run", pipe)[0] == 0
    code, text = invoke("run", pipe)
    assert code == 0 and "up to date" in text
    write_glb(src / "b.glb", vertices=v, faces=f, factor=(0, 0, 1, 1))
    code, text = invoke("run", pipe)  # refused, as an output of other settings is
    assert code == 1 and "b.glb: rewritten since it was built" in text
    code, text = invoke("run", pipe, "--rebuild-changed")
    assert code == 0 and "built" in text, text
    assert (dict((u, c) for u, _, c in open_points(tmp_path / "p.zarr"))["b.glb"] == [0, 0, 255]).all()


def test_a_shard_task_lists_its_own_slice_and_reads_annotations_only_for_a_rule(tmp_path):
    """`--shard I/N` on an Objaverse root: each task lists only its slice, before a file is
    looked at (a missing object of another slice is not even noticed), and the slices are the
    whole; the annotations (77 GB in memory at 10M objects) are read only when a rule needs them."""
    from mvpdata.configs.stages import Selection
    from mvpdata.core.parallel import slice_of
    from mvpdata.sources.base import LoadError
    from mvpdata.sources.objaverse import items

    root = _annotated_root(tmp_path)
    whole = [it.uid for it in items(root)]
    parts = [[it.uid for it in items(root, shard=(i, 3))] for i in range(3)]
    assert sorted(u for p in parts for u in p) == whole and all(p for p in parts)
    assert all(slice_of(u, (i, 3)) for i, p in enumerate(parts) for u in p)
    a = [it.uid for it in items(root, selection=Selection(limit=6, seed=2))]  # a --limit draws from the whole pool
    assert sorted(u for i in range(3) for u in (it.uid for it in items(root, selection=Selection(limit=6, seed=2), shard=(i, 3)))) == a
    for shard in (root / "hf-objaverse-v1" / "metadata").glob("*.json.gz"):
        shard.write_bytes(b"not gzip")  # unreadable annotations: a build with no rule never opens them
    assert [it.uid for it in items(root, shard=(1, 3))] == parts[1]
    assert all(it.license is None for it in items(root))
    with pytest.raises(LoadError, match="metadata/000-000.json.gz: not a gzipped JSON annotation shard"):
        items(root, licenses=["by"])


def test_a_selection_written_once_builds_in_shards_into_the_one_machine_build(tmp_path):
    """--select-to writes the chosen objects once; each task of an array builds its slice from
    that file alone (the annotations and the path index deleted after selecting), and the merged
    shards equal the one-machine build with the same rule, hash for hash."""
    from mvpdata.core.manifest import read_manifest

    root = _annotated_root(tmp_path, n=16)
    sel = tmp_path / "sel.parquet"
    run = lambda *a: CliRunner().invoke(main, [str(x) for x in a])  # noqa: E731
    res = run("build-objaverse", "--source", root, "--select-to", sel, "--min-likes", 3)
    assert res.exit_code == 0 and "13 objects selected" in res.output, res.output
    res = run("build-objaverse", "--source", root, "--out", tmp_path / "whole.zarr", "--points", 200, "--min-likes", 3,
              "--quiet")
    assert res.exit_code == 0, res.output
    res = run("build-objaverse", "--source", root, "--select-to", sel, "--min-likes", 5)
    assert res.exit_code != 0 and "holds another selection" in res.output  # never replaced unasked
    res = run("build-objaverse", "--source", root, "--points", 200)
    assert res.exit_code != 0 and "--out is required" in res.output
    base = root / "hf-objaverse-v1"
    (base / "object-paths.json.gz").unlink()
    shutil.rmtree(base / "metadata")
    for i in range(3):
        res = run("build-objaverse", "--source", root, "--out", tmp_path / f"p-{i}.zarr", "--points", 200,
                  "--uids", sel, "--shard", f"{i}/3", "--quiet")
        assert res.exit_code == 0, res.output
    res = run("merge", *(tmp_path / f"p-{i}.zarr" for i in range(3)), "--out", tmp_path / "merged.zarr", "--quiet")
    assert res.exit_code == 0, res.output
    whole, merged = read_manifest(tmp_path / "whole.zarr"), read_manifest(tmp_path / "merged.zarr")
    assert {k: v["sha256"] for k, v in merged["outputs"].items()} == {k: v["sha256"] for k, v in whole["outputs"].items()}
    assert [it["uid"] for it in merged["items"]] == [it["uid"] for it in whole["items"]]
    assert {r["license"] for r in merged["inputs"]} <= {"by", "by-nc"}  # the licence travels in the selection


def test_an_edited_or_foreign_selection_file_is_refused_by_name(tmp_path):
    from mvpdata.core import records
    from mvpdata.sources.base import LoadError
    from mvpdata.sources.objaverse import selection_items
    from mvpdata.stages.build_points import select_objects

    root = _annotated_root(tmp_path, n=6)
    sel = tmp_path / "sel.parquet"
    select_objects(str(root), sel)
    assert [it.uid for it in selection_items(sel, root)] == [f"{i:032x}" for i in range(6)]
    rows = records.read_records(sel)
    rows[2]["uid"] = "f" * 32  # its slice key is another uid's now
    (tmp_path / "edited.parquet").write_bytes(records.to_parquet(rows))
    with pytest.raises(LoadError, match="edited.parquet: row for 'f{32}' has a slice key"):
        selection_items(tmp_path / "edited.parquet", root)
    (tmp_path / "other.parquet").write_bytes(records.to_parquet([{"uid": "a"}]))
    with pytest.raises(LoadError, match="other.parquet: not a selection file"):
        selection_items(tmp_path / "other.parquet", root)


def test_a_link_planted_at_the_selection_name_is_refused_and_its_target_kept(tmp_path):
    root = _annotated_root(tmp_path, n=4)
    target = tmp_path / "elsewhere.parquet"
    target.write_bytes(b"not yours")
    sel = tmp_path / "sel.parquet"
    sel.symlink_to(target)
    res = CliRunner().invoke(main, ["build-objaverse", "--source", str(root), "--select-to", str(sel)])
    assert res.exit_code != 0 and "sel.parquet: not a plain file" in res.output
    assert len(res.output.strip().splitlines()) == 1 and "Traceback" not in res.output
    assert target.read_bytes() == b"not yours" and sel.is_symlink()
    res = CliRunner().invoke(main, ["build-objaverse", "--source", str(root), "--select-to", str(tmp_path / "sel.txt")])
    assert res.exit_code != 0 and "sel.txt: a selection file is a .parquet file" in res.output
