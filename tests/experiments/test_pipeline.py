"""mvpdata run: pipeline files, stage order and references, skipping what is up to date,
rebuilding what changed."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from cli_helpers import write_pipeline
from click.testing import CliRunner

from mvpdata.cli import main
from mvpdata.core.manifest import read_manifest
from mvpdata.experiments.pipeline import PipelineError, load_pipeline, parse_override
from mvpdata.experiments.resolved import settings_hash
from mvpdata.experiments.runner import run_pipeline
from mvpdata.experiments.variants import reseed, resolve


def _write(tmp_path, points=2000, renders=1):
    return write_pipeline(tmp_path, points=points, renders=renders)


def test_the_file_becomes_command_lines_in_order(tmp_path):
    stages = load_pipeline(_write(tmp_path), main)
    assert [s.name for s in stages] == ["points", "views", "look"]
    assert stages[1].needs == ["points"]
    assert stages[1].argv()[:4] == ["render-views", "--points", f"{tmp_path}/points.zarr", "--out"]
    assert "--quiet" in stages[1].argv() and stages[2].argv()[:2] == ["preview", f"{tmp_path}/views.zarr"]


@pytest.mark.parametrize("text, message", [
    ('[[stage]]\nname = "a"\ncommand = "render-view"\n', "unknown command 'render-view'"),
    ('[[stage]]\nname = "a"\ncommand = "train"\n', "needs a subcommand (mae, policy)"),
    ('[[stage]]\ncommand = "preview"\n', "stage 1: needs a name"),
    ('[[stage]]\nname = "a"\ncommand = "preview"\nargs = ["${b}"]\n[[stage]]\nname = "b"\ncommand = "preview"\nout = "x"\n',
     "stage 1 (a): ${b} comes later in the file"),
    ('[[stage]]\nname = "a"\ncommand = "preview"\nargs = ["${zz}"]\n', "${zz} is not a stage of this pipeline"),
    ('[[stage]]\nname = "a"\ncommand = "preview"\nargs = ["x"]\nout = "x.png"\n[[stage]]\nname = "a"\ncommand = "preview"\n',
     "the name 'a' is used twice"),
    ('[[stage]\n', "not valid TOML"),
    ('title = "x"\n', "no [[stage]] tables"),
])
def test_bad_files_are_refused_before_anything_runs(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(PipelineError) as err:
        load_pipeline(p, main)
    assert str(p) in str(err.value) and message in str(err.value)


VARS_FILE = """
[vars]
size = 44
tag = "r8"

[variant.big]
"views.image_size" = 88

[[stage]]
name = "points"
command = "build-objaverse"
source = "builtin:pybullet"
out = "points.zarr"

[[stage]]
name = "views"
command = "render-views"
points = "${points}"
out = "views-${vars.size}-${vars.tag}.zarr"
image_size = "${vars.size}"

[[stage]]
name = "policy"
command = "train policy"
demos = "demos.zarr"
out = "runs/p"
image_size = "${vars.size}"
"""


def test_a_vars_value_is_written_once_and_read_by_every_stage_as_its_own_type(tmp_path):
    from mvpdata.experiments.variants import resolve

    p = tmp_path / "vars.toml"
    p.write_text(VARS_FILE)
    literal = tmp_path / "literal.toml"
    literal.write_text(VARS_FILE.split("[variant.big]")[0].replace("[vars]\nsize = 44\ntag = \"r8\"\n", "")
                       + "[variant.big]" + VARS_FILE.split("[variant.big]")[1]
                       .replace('"${vars.size}"', "44").replace("${vars.size}-${vars.tag}", "44-r8"))
    by_name = {s.name: s for s in load_pipeline(p, main)}
    assert by_name["views"].options["image_size"] == 44 and by_name["policy"].settings.params.image_size == 44
    assert by_name["views"].out == "views-44-r8.zarr"
    # the same run as the file with the literals written in: the same settings, the same hash
    assert resolve(p, main).settings() == resolve(literal, main).settings()
    assert resolve(p, main).settings_sha256() == resolve(literal, main).settings_sha256()
    # a variant changes a stage's option, and renames what it changes, as ever
    big = resolve(p, main, variants=["big"])
    assert big.stages[1].options["image_size"] == 88 and big.stages[1].out == "views-44-r8-big.zarr"
    assert big.stages[2].options["image_size"] == 44


@pytest.mark.parametrize("vars_text, message", [
    ("[vars]\nsize = [1, 2]\n", "[vars] size = [1, 2]: a string, a number, true or false"),
    ('[vars]\n"9x" = 1\n', "[vars] '9x': a name is a letter"),
    ("vars = 3\n", "vars = 3: write a [vars] table"),
    ("[vars]\nother = 1\n", "${vars.size}: no such value in its [vars] table (its values: other)"),
])
def test_a_bad_vars_table_is_refused_naming_the_file(tmp_path, vars_text, message):
    p = tmp_path / "bad.toml"
    p.write_text(vars_text + VARS_FILE.split("[variant.big]", 1)[1].split("\n", 2)[2])
    with pytest.raises(PipelineError) as err:
        load_pipeline(p, main)
    assert str(p) in str(err.value) and message in str(err.value)


def test_a_second_run_skips_everything_and_a_change_rebuilds_what_follows(tmp_path):
    p = _write(tmp_path)
    runs = run_pipeline(p, main, echo=lambda *_: None)
    assert [(r.name, r.status) for r in runs] == [("points", "built"), ("views", "built"), ("look", "ran")]
    first = read_manifest(tmp_path / "views.zarr")
    assert first["command"][:3] == ["mvpdata", "render-views", "--points"]  # the stage's own command line
    runs = run_pipeline(p, main, echo=lambda *_: None)
    assert [r.status for r in runs] == ["up to date", "up to date", "ran"]
    assert read_manifest(tmp_path / "views.zarr") == first  # not rewritten
    # another setting upstream: without --rebuild-changed the run stops at the first stage it changes
    p = _write(tmp_path, points=1500)
    runs = run_pipeline(p, main, echo=lambda *_: None)
    assert [r.status for r in runs] == ["failed", "skipped", "skipped"]
    runs = run_pipeline(p, main, rebuild_changed=True, echo=lambda *_: None)
    assert [r.status for r in runs] == ["built", "built", "ran"]  # views follow their new points
    assert read_manifest(tmp_path / "views.zarr")["inputs"] != first["inputs"]
    assert read_manifest(tmp_path / "points.zarr")["summary"]["points"] == 2 * 1500
    runs = run_pipeline(p, main, only=["look"], echo=lambda *_: None)
    assert [r.status for r in runs] == ["skipped", "skipped", "ran"]


def test_cli_run_reports_each_stage_and_fails_with_the_failing_stage(tmp_path):
    p = _write(tmp_path)
    r = CliRunner().invoke(main, ["run", str(p), "--dry-run"])
    assert r.exit_code == 0 and "[views] mvpdata render-views --points" in r.output
    assert not (tmp_path / "points.zarr").exists()
    r = CliRunner().invoke(main, ["run", str(p)])
    assert r.exit_code == 0, r.output
    assert "points" in r.output and "built" in r.output
    bad = tmp_path / "bad.toml"
    bad.write_text(p.read_text().replace('args = ["${views}"]', 'args = ["/no/such/store"]'))
    r = CliRunner().invoke(main, ["run", str(bad)])
    assert r.exit_code == 1 and "failed" in r.output


def test_set_changes_a_stage_for_one_run_and_references_follow_its_new_out(tmp_path):
    p = _write(tmp_path)
    assert parse_override("views.image-size=48") == ("views", "image_size", 48)
    assert parse_override("views.out=runs/v-seed4.zarr") == ("views", "out", "runs/v-seed4.zarr")
    assert parse_override("views.quiet=false") == ("views", "quiet", False)
    assert parse_override("policy.tasks=open_drawer,turn_tap") == ("policy", "tasks", "open_drawer,turn_tap")
    stages = load_pipeline(p, main, overrides={"views": {"image_size": 48, "out": f"{tmp_path}/v2.zarr", "quiet": False}})
    views = stages[1].argv()
    assert views[views.index("--image-size") + 1] == "48" and "--quiet" not in views
    assert stages[2].argv()[:2] == ["preview", f"{tmp_path}/v2.zarr"]  # ${views} follows
    plain = load_pipeline(p, main)[1].argv()  # the file itself is unchanged
    assert plain[plain.index("--image-size") + 1] == "32" and "--quiet" in plain
    with pytest.raises(PipelineError, match="no stage called veiws"):
        load_pipeline(p, main, overrides={"veiws": {"renders": 2}})
    with pytest.raises(PipelineError, match="'render' is not an option of this command .did you mean 'renders'"):
        load_pipeline(p, main, overrides={"views": {"render": 2}})
    with pytest.raises(PipelineError, match="renders = 'two'"):
        load_pipeline(p, main, overrides={"views": {"renders": "two"}})
    for bad in ("seed=4", "policy.command=eval", "policy.seed"):
        with pytest.raises(PipelineError, match="--set"):
            parse_override(bad)
    r = CliRunner().invoke(main, ["run", str(p), "--dry-run", "--set", "views.renders=3", "--set", f"views.out={tmp_path}/v3.zarr"])
    assert r.exit_code == 0, r.output
    assert "--renders 3" in r.output and f"[look] mvpdata preview {tmp_path}/v3.zarr" in r.output
    r = CliRunner().invoke(main, ["run", str(p), "--dry-run", "--set", "views.renders"])
    assert r.exit_code != 0 and "STAGE.OPTION=VALUE" in r.output


def test_reseed_renames_the_stage_and_what_reads_it_and_shares_what_comes_before(tmp_path):
    p = _write(tmp_path)
    overrides, touched = reseed(p, main, "views", 3)
    assert touched == ["views", "look"]
    assert overrides == {"views": {"seed": 3, "out": f"{tmp_path}/views-seed3.views.zarr"},
                         "look": {"out": f"{tmp_path}/v-seed3.views.png"}}
    assert reseed(p, main, "views", 0) == ({}, ["views", "look"])  # render-views' own seed: the file as committed
    with pytest.raises(PipelineError, match="no stage called policy"):
        reseed(p, main, "policy", 3)
    with pytest.raises(PipelineError, match="stage look .mvpdata preview. takes no --seed"):
        reseed(p, main, "look", 3)
    r = CliRunner().invoke(main, ["run", str(p), "--dry-run", "--reseed", "views=3"])
    assert r.exit_code == 0, r.output
    assert f"--out {tmp_path}/points.zarr" in r.output and f"--out {tmp_path}/views-seed3.views.zarr" in r.output
    assert "--seed 3" in r.output and f"preview {tmp_path}/views-seed3.views.zarr --out {tmp_path}/v-seed3.views.png" in r.output


def test_the_slurm_seeds_job_runs_the_reseeded_stages_only(tmp_path):
    p = _write(tmp_path)
    job = Path(__file__).parents[2] / "scripts" / "slurm" / "seeds.sbatch"
    env = dict(os.environ, MVP=f"{sys.executable} -m mvpdata", MVP_PY=sys.executable, STAGE="views", SLURM_ARRAY_TASK_ID="4")
    r = subprocess.run(["bash", str(job), str(p), "--dry-run"], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = [line for line in r.stdout.splitlines() if line.startswith("[")]
    assert [line.split("]")[0] for line in lines] == ["[views", "[look"]  # points: the first job's
    assert f"--out {tmp_path}/views-seed4.views.zarr" in lines[0] and "--seed 4" in lines[0]
    env.pop("SLURM_ARRAY_TASK_ID")  # not an array task: the whole file as committed
    r = subprocess.run(["bash", str(job), str(p), "--dry-run"], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert [line.split("]")[0] for line in r.stdout.splitlines() if line.startswith("[")] == ["[points", "[views", "[look"]
    assert "seed4" not in r.stdout


PIPELINES = sorted(p.name for p in (Path(__file__).parents[2] / "pipelines").glob("*.toml"))


@pytest.mark.parametrize("name", PIPELINES)
def test_the_committed_pipelines_are_valid(name):
    stages = load_pipeline(Path(__file__).parents[2] / "pipelines" / name, main)
    assert stages and all(s.argv() for s in stages)


def shrink(text: str, tmp_path: Path) -> str:
    """A committed pipeline at a size that runs in seconds: the same stages, commands and
    references, with few objects, episodes and steps (and no comparison with committed manifests,
    which describe the full size)."""
    import re

    import tomllib

    uids = tmp_path / "uids.txt"
    uids.write_text("duck\nmug\nlego\nteddy\n")
    doc = tomllib.loads(text)
    small = {"points": 500, "renders": 1, "episodes": 1, "steps": 2, "batch_size": 2, "warmup": 1, "ckpt_every": 1,
             "log_every": 1, "eval_every": 1, "max_steps": 3}
    out = []
    for st in doc["stage"]:
        st = dict(st)
        for k, v in small.items():
            if k in st and not isinstance(st[k], str):
                st[k] = v
        if st["command"] == "build-objaverse":
            st["uids"] = str(uids)
            st["source"] = "builtin:pybullet"  # the paper's pipeline names a local Objaverse root
        if st["command"] == "eval":
            st["max_steps"] = 3  # a 2-step policy fails every episode: three actions show the loop runs
        if st["command"] in ("render-views", "train policy"):
            st["image_size"] = 44  # 220 px (the default) made a 2-step policy take 20 s on 2 cores
            if "patch_size" in st:
                st["patch_size"] = 11
        if st["command"].startswith("train"):
            st.pop("epochs", None)
            st["steps"] = 2
            if st.get("arch") == "3dmvp":
                st["arch"] = "small"
        if st.get("device") == "cuda":
            st["device"] = "cpu"
        if st.get("tasks") == "all":
            st["tasks"] = "close_jar,push_buttons"
        if "workers" in st:
            st["workers"] = min(int(st["workers"]), 2)
        if "snapshots" in st:
            st["snapshots"] = "1"
        st.pop("against", None)
        lines = ["[[stage]]"]
        for k, v in st.items():
            if isinstance(v, str):
                v = re.sub(r"/policy-\d+\.pt", "/policy-1.pt", v)
            lines.append(f"{k} = {json.dumps(v)}")
        out.append("\n".join(lines))
    return "\n\n".join(out) + "\n"


@pytest.fixture(scope="module")
def shared_folder(tmp_path_factory):
    """One working folder for every tiny pipeline: the stages that two committed files share
    (the same demonstrations, the same pretraining, under the same output names and with the
    same settings) are made by the first and found up to date, verified against their manifests,
    by the others, as `mvpdata run` does for a user with both files; an output of one name and
    other settings is rebuilt (--rebuild-changed)."""
    return tmp_path_factory.mktemp("pipelines")


@pytest.mark.heavy
@pytest.mark.parametrize("name", PIPELINES)
def test_a_tiny_version_of_each_committed_pipeline_runs_end_to_end(name, shared_folder, monkeypatch):
    src = Path(__file__).parents[2] / "pipelines" / name
    tiny = shared_folder / name
    tiny.write_text(shrink(src.read_text(), shared_folder))
    monkeypatch.chdir(shared_folder)
    r = CliRunner().invoke(main, ["run", str(tiny), "--rebuild-changed"])
    assert r.exit_code == 0, r.output[-3000:]
    for st in resolve(tiny, main).stages:  # the stages a plain run runs (not those nothing reads)
        if st.out and st.command[0] != "preview":
            # made under its own name, or an equal output another file made was taken up
            assert ((shared_folder / st.out / "manifest.json").is_file() or (shared_folder / st.out).is_file()
                    or f"[{st.name}] reusing " in r.output), st.name


def _files(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _run_variant(p: Path, variant: str, **kw):
    """[(stage, status)] of `mvpdata run p --variant VARIANT`, and the run as it ran (its outs)."""
    resolved = resolve(p, main, variants=[variant], sets=[], reseeds=[])
    runs = run_pipeline(p, main, resolved=resolved, echo=lambda *_: None, **kw)
    return [(r.name, r.status) for r in runs], resolved


def _statuses(p: Path, variant: str) -> list[str]:
    return [status for _, status in _run_variant(p, variant)[0]]


def test_an_equal_output_under_another_name_is_taken_up_not_computed_again(tmp_path):
    # two variants that set the same thing name their outputs apart (points-a, points-b): the
    # second run takes up the first's outputs instead of computing them again under its own names
    p = write_pipeline(tmp_path, points=300, head='[variant.a]\n"points.points" = 500\n'
                                                  '[variant.b]\n"points.points" = 500\n')

    assert _run_variant(p, "a")[0] == [("points", "built"), ("views", "built"), ("look", "ran")]
    a_points, a_views = _files(tmp_path / "points-a.zarr"), _files(tmp_path / "views-a.zarr")
    r = CliRunner().invoke(main, ["run", str(p), "--variant", "b", "--dry-run"])
    assert r.exit_code == 0 and f"an equal output: {tmp_path}/views-a.zarr, taken up if up to date" in r.output
    r = CliRunner().invoke(main, ["run", str(p), "--variant", "b", "--dry-run", "--no-reuse"])
    assert r.exit_code == 0 and "an equal output" not in r.output
    stale = tmp_path / ".points-a.zarr.lock"  # left by an earlier writer killed after it finished
    stale.write_text("pid 999999 on elsewhere since 2026-01-01 00:00:00")
    statuses, resolved = _run_variant(p, "b")
    assert statuses == [("points", "reused"), ("views", "reused"), ("look", "ran")]
    # the look at an output to take up writes nothing beside it: the lock file is as it was
    assert stale.read_text() == "pid 999999 on elsewhere since 2026-01-01 00:00:00"
    assert not (tmp_path / "points-b.zarr").exists() and not (tmp_path / "views-b.zarr").exists()
    # what reads them reads the outputs taken up; a record of the run names them
    assert [s.out for s in resolved.stages[:2]] == [f"{tmp_path}/points-a.zarr", f"{tmp_path}/views-a.zarr"]
    assert str(resolved.stages[1].settings.points) == f"{tmp_path}/points-a.zarr"
    assert resolved.stages[2].args == [f"{tmp_path}/views-a.zarr"] and (tmp_path / "v-b.png").is_file()
    assert _files(tmp_path / "points-a.zarr") == a_points and _files(tmp_path / "views-a.zarr") == a_views
    assert read_manifest(tmp_path / "points-a.zarr")["pipeline"]["stage_sha256"] == resolved.stage_sha256("points")
    shown = CliRunner().invoke(main, ["manifest", "show", str(tmp_path / "points-a.zarr")]).output
    assert f"pipeline     {p}, stage points, variants a; stage sha256 {resolved.stage_sha256('points')[:16]}" in shown
    # --no-reuse: computed again under its own name, to the same bytes
    assert _run_variant(p, "b", reuse=False)[0] == [("points", "built"), ("views", "built"), ("look", "ran")]
    assert _files(tmp_path / "points-b.zarr") == a_points | {"manifest.json": (tmp_path / "points-b.zarr/manifest.json").read_bytes()}


def test_an_equal_output_made_from_other_inputs_damaged_or_linked_is_not_taken_up(tmp_path):
    p = write_pipeline(tmp_path, points=300, head="".join(f'[variant.{v}]\n"points.points" = 500\n' for v in "abcd"))

    assert _statuses(p, "a") == ["built", "built", "ran"]
    # the same settings, but an input file changed since: the stage's own identity check refuses it
    uids = tmp_path / "uids.txt"
    uids.write_text("duck\n")
    assert _statuses(p, "d") == ["built", "built", "ran"]
    assert read_manifest(tmp_path / "points-d.zarr")["summary"]["ok"] == 1
    uids.write_text("duck\nmug\n")
    # damaged since it was made: its own stage would rebuild it, so it is nobody's to take up
    chunk = next(f for f in sorted((tmp_path / "points-a.zarr" / "xyz").iterdir()) if f.name.startswith("c"))
    chunk.write_bytes(b"\0" * chunk.stat().st_size)
    damaged = _files(tmp_path / "points-a.zarr")
    assert _statuses(p, "b") == ["built", "built", "ran"]
    assert _files(tmp_path / "points-a.zarr") == damaged  # not repaired, not removed: not this run's
    # an equal output that is a link planted beside the out (to one made elsewhere) is passed over
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "points-b.zarr").rename(elsewhere / "points-b.zarr")
    (tmp_path / "views-b.zarr").rename(elsewhere / "views-b.zarr")
    (tmp_path / "points-b.zarr").symlink_to(elsewhere / "points-b.zarr")
    (tmp_path / "views-b.zarr").symlink_to(elsewhere / "views-b.zarr")
    shutil.rmtree(tmp_path / "points-a.zarr")
    assert _statuses(p, "c") == ["built", "built", "ran"]
    assert (tmp_path / "points-c.zarr").is_dir() and not (tmp_path / "points-c.zarr").is_symlink()


def test_a_manifest_copied_onto_another_store_is_not_taken_up(tmp_path):
    """Manifests are unsigned: a store of other objects whose manifest carries the identity and
    stage_sha256 of an equal output verifies against its own hashes, but its stored uids are not
    the objects the identity names, so it is not taken up."""
    from mvpdata.configs.stages import PointParams
    from mvpdata.stages.build_points import build_points

    p = write_pipeline(tmp_path, points=300, head="".join(f'[variant.{v}]\n"points.points" = 500\n' for v in "ab"))
    assert _statuses(p, "a") == ["built", "built", "ran"]
    real = read_manifest(tmp_path / "points-a.zarr")
    forged = tmp_path / "points-x.zarr"
    build_points("builtin:pybullet", forged, params=PointParams(points=500), uids=["lego", "teddy"], progress=False)
    man = read_manifest(forged)
    man["identity"], man["pipeline"] = real["identity"], real["pipeline"]
    (forged / "manifest.json").write_text(json.dumps(man, indent=1) + "\n")
    shutil.rmtree(tmp_path / "points-a.zarr")
    shutil.rmtree(tmp_path / "views-a.zarr")
    assert _statuses(p, "b") == ["built", "built", "ran"]
    assert read_manifest(tmp_path / "points-b.zarr")["summary"]["ok"] == 2


def test_an_equal_output_another_process_is_writing_is_not_taken_up(tmp_path):
    p = write_pipeline(tmp_path, points=300, head="".join(f'[variant.{v}]\n"points.points" = 500\n' for v in "ab"))

    assert _statuses(p, "a") == ["built", "built", "ran"]
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from pathlib import Path; "
                               "from mvpdata.core.locks import lock_output; lock_output(Path(sys.argv[1])); "
                               "print('locked', flush=True); time.sleep(120)", str(tmp_path / "points-a.zarr")],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        # points-a is being written (its lock is held): b computes its own, and its views from
        # it (a stage's identity names the store it read)
        assert _statuses(p, "b") == ["built", "built", "ran"]
    finally:
        holder.kill()
        holder.wait()
    assert (tmp_path / "points-b.zarr" / "manifest.json").is_file()
    assert (tmp_path / ".points-a.zarr.lock").is_file()  # the holder's lock file, left as it was


def test_the_settings_hash_writes_back_an_out_only_where_a_value_names_it():
    def settings(out_a: str, reads: str) -> dict:
        return {"a": {"command": "build-objaverse", "args": [], "options": {"out": out_a}},
                "b": {"command": "render-views", "args": [], "options": {"points": reads, "out": "data/v.zarr"}}}

    # b reads a folder elsewhere whose path merely ends like a's out: a plain path, whatever a's out
    assert settings_hash(settings("runs/x", "/data/runs/x")) == settings_hash(settings("runs/y", "/data/runs/x"))
    # b reads a's out, whole, inside it, or in a comma list: "${a}" whatever a's out is called
    for reads in ("{}", "{}/encoder.pt", "data/p.zarr,{}"):
        assert (settings_hash(settings("runs/x", reads.format("runs/x")))
                == settings_hash(settings("runs/y", reads.format("runs/y")))), reads
    assert settings_hash(settings("runs/x", "runs/x-seed1")) != settings_hash(settings("runs/y", "runs/y-seed1"))
