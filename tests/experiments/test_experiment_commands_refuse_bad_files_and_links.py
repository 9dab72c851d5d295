"""The third round of hostile and careless use: the experiment commands (run, study, report,
analyze evals). Each case runs the real command on real files, as a user would, and asserts the
exit code, a one-line message naming the file or option, and that nothing outside the command's
own output changed (the tree's hash before and after)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mvpdata.cli import main
from mvpdata.experiments.pipeline import PipelineError
from mvpdata.experiments.study import load_study, resolve_run
from mvpdata.experiments.variants import resolve

sys.path.insert(0, str(Path(__file__).parents[1]))
from cli_helpers import invoke, tree  # noqa: E402

ROOT = Path(__file__).parents[2]

PIPE = """
[variant.more]
"points.points" = 400

[[stage]]
name = "points"
command = "build-objaverse"
source = "builtin:pybullet"
uids = "uids.txt"
out = "data/tp.zarr"
points = 300
quiet = true

[[stage]]
name = "eval"
command = "eval"
expert = true
tasks = "open_drawer"
episodes = 1
max_steps = 2
out = "runs/e"
quiet = true

[[stage]]
name = "eval-off"
command = "eval"
expert = true
tasks = "open_drawer"
episodes = 1
max_steps = 2
out = "runs/e-off"
enabled = false
quiet = true
"""

STUDY = """
[study]
name = "s"
about = "one row"
seeds = [0]
reseed = ["points"]

[[row]]
label = "a"
pipeline = "p.toml"

[[row]]
label = "b"
pipeline = "p.toml"
variants = ["more"]
"""


def one_line_error(code: int, output: str, *names: str) -> None:
    """A refusal: exit status 1 (2 for click's own usage errors), no traceback, the message on one
    line naming what it is about."""
    assert code in (1, 2), output
    assert "Traceback" not in output, output
    lines = [line for line in output.splitlines() if "error" in line.lower()]
    assert lines, output
    for name in names:
        assert name in lines[-1], (name, output)


@pytest.fixture
def work(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("uids.txt").write_text("duck\nmug\n")
    Path("p.toml").write_text(PIPE)
    Path("s.toml").write_text(STUDY)
    return tmp_path


def _made_record(row="a", seed=0, **change):
    """A record of row a seed 0 of s.toml with the settings the study resolves to (made up: no run)."""
    st = load_study("s.toml")
    settings = resolve_run(st, st.row(row), seed, main).settings()
    rec = {"record_version": 1, "study": "s", "row": row, "seed": seed,
           "pipeline": {"settings_sha256": "x"}, "settings": settings,
           "measure": {"stage": "eval", "suite": 3, "episodes": [
               {"task": "open_drawer", "variation": 0, "seed": 1, "split": "test", "success": True, "steps": 3,
                "error": None}]}}
    rec.update(change)
    return rec


# ------------------------------------------------------------------------------------ data loss
@pytest.mark.parametrize("record, why", [
    ("p.toml", "a record is a .json file"),
    ("uids.json", "exists and is not a study record"),
    ("data/tp.zarr/zarr.json", "lies inside the store or output"),
    ("runs/e/seed-0.json", "an input or output of the run"),
])
def test_a_record_that_would_overwrite_an_input_or_land_in_a_store_is_refused_before_any_stage(work, record, why):
    Path("uids.json").write_text('["duck"]')  # someone's data, not a record
    if record.startswith("data/"):
        assert invoke("run", "p.toml", "--only", "points")[0] == 0
    before = tree(work)
    code, out = invoke("run", "p.toml", "--record", record)
    one_line_error(code, out, record, why)
    assert tree(work) == before  # nothing ran: the eval's folder was not made either


def test_a_replaced_zarr_json_is_damage_that_verify_and_run_find(work):
    assert invoke("run", "p.toml", "--only", "points")[0] == 0
    meta = Path("data/tp.zarr/zarr.json")
    meta.write_text(json.dumps({"record_version": 1}))
    code, out = invoke("manifest", "verify", "data/tp.zarr")
    assert code == 1 and "zarr.json: metadata differs from the manifest" in out, out
    code, out = invoke("run", "p.toml", "--only", "points")
    assert code == 0 and "damaged" in out, out
    assert json.loads(meta.read_text())["node_type"] == "group"
    assert invoke("manifest", "verify", "data/tp.zarr")[0] == 0
    # a manifest written before it kept the metadata still finds a zarr.json that is not zarr's
    man = json.loads(Path("data/tp.zarr/manifest.json").read_text())
    man.pop("metadata")
    Path("data/tp.zarr/manifest.json").write_text(json.dumps(man))
    meta.write_text("[]")
    code, out = invoke("manifest", "verify", "data/tp.zarr")
    assert code == 1 and "zarr.json: not zarr v3 metadata" in out, out


def _outs(r) -> dict:
    return {s.name: s.out for s in r.stages}


def test_different_settings_never_share_an_output_name(work):
    pairs = [
        (dict(sets=[("points", "seed", -3)]), dict(reseeds=[("points", 3)])),
        (dict(sets=[("eval", "clip_weights", "runs/mae_1")]), dict(sets=[("eval", "clip_weights", "runs/mae-1")])),
        (dict(sets=[("points", "points", 500)]), dict(sets=[("eval", "episodes", 500)])),
    ]
    for a, b in pairs:
        ra, rb = resolve("p.toml", main, **a), resolve("p.toml", main, **b)
        assert ra.settings_sha256() != rb.settings_sha256()
        shared = {n for n in _outs(ra) if n in _outs(rb) and _outs(ra)[n] == _outs(rb)[n]}
        for n in shared:  # a shared output is one whose own settings, and its inputs', are the same
            assert ra.stage_sha256(n) == rb.stage_sha256(n), (a, b, n, _outs(ra)[n])


def test_over_the_committed_variants_and_studies_an_output_name_has_one_meaning(monkeypatch):
    """Every committed variant alone, the variants of every committed study row with each of its
    seeds, and the reseeds that name one stage alone (the collisions once seen: seed 1 of the MAE
    and seed 1 of the policy both named runs/compare-seed1): no output name stands for two
    different settings."""
    from mvpdata.experiments.variants import variant_names

    monkeypatch.chdir(ROOT)
    runs = []
    for pipe in sorted(Path("pipelines").glob("*.toml")):
        runs.append((pipe, {}))
        for v in variant_names(pipe):
            runs.append((pipe, dict(variants=[v])))
    for pipe, stage in [("pipelines/compare.toml", s) for s in ("demos", "mae", "policy")]:
        runs += [(Path(pipe), dict(reseeds=[(stage, 1)])), (Path(pipe), dict(variants=["scratch"], reseeds=[(stage, 1)]))]
    resolved = [resolve(p, main, **kw) for p, kw in runs]
    for f in sorted(Path("studies").glob("*.toml")):
        st = load_study(f)
        resolved += [resolve_run(st, row, seed, main) for row, seed in st.runs()]
    meaning: dict[str, str] = {}
    for r in resolved:
        for st in r.stages:
            if st.out is None:
                continue
            key = str(Path(st.out))
            lin = r.stage_sha256(st.name)
            assert meaning.setdefault(key, lin) == lin, f"{key}: two settings ({r.path}, {r.variants}, {r.changes})"
    assert len(meaning) > 50


def test_how_a_stage_runs_enters_no_settings_hash_and_the_committed_records_stay_current(monkeypatch):
    monkeypatch.chdir(ROOT)
    st = load_study("studies/table1.toml")
    row = st.row("rvt-scratch")
    plain = resolve_run(st, row, 0, main)
    gpu = resolve_run(st, row, 0, main, how=[("policy", "device", "cuda"), ("eval", "workers", 1)])
    assert plain.settings_sha256() == gpu.settings_sha256()
    assert plain.settings_sha256() != resolve_run(st, row, 0, main, how=[("policy", "steps", 10)]).settings_sha256()
    code, out = invoke("study", "studies/table1.toml", "--dry-run", "--set", "policy.device=cuda")
    assert code == 0 and out.count(" done ") == 8 and "stale" not in out and "missing" not in out, out
    code, out = invoke("study", "studies/table1.toml", "--dry-run", "--set", "policy.steps=10")
    one_line_error(code, out, "--set policy.steps", "only how a stage runs")


# -------------------------------------------------------------------------------------- links
def test_pictures_and_pages_are_never_written_through_a_planted_link(work):
    outside = work / "outside.txt"
    outside.write_text("keep me\n")
    rec_dir = Path("results/s/a")
    rec_dir.mkdir(parents=True)
    (rec_dir / "seed-0.json").write_text(json.dumps(_made_record()))
    Path("img").mkdir()
    (Path("img") / "s.png").symlink_to(outside)
    code, out = invoke("report", "s.toml", "--png", "img")
    assert code == 0, out
    assert outside.read_text() == "keep me\n" and not Path("img/s.png").is_symlink()
    # --write-into a page that is a link: refused, the page it points to unchanged
    Path("page.md").write_text("<!-- report s.toml -->\nold\n<!-- end report -->\n")
    Path("linked.md").symlink_to("page.md")
    before = tree(work)
    code, out = invoke("report", "s.toml", "--write-into", "linked.md")
    one_line_error(code, out, "linked.md", "symbolic link")
    assert tree(work) == before
    # analyze evals --png through a link
    Path("ev").mkdir()
    Path("ev/results.jsonl").write_text(json.dumps({"task": "open_drawer", "seed": 1, "variation": 0,
                                                    "success": True, "steps": 2}) + "\n")
    Path("t.png").symlink_to(outside)
    code, out = invoke("analyze", "evals", "x=ev", "--png", "t.png")
    assert code == 0, out
    assert outside.read_text() == "keep me\n" and not Path("t.png").is_symlink()
    # preview's picture
    assert invoke("run", "p.toml", "--only", "points")[0] == 0
    Path("pv.png").symlink_to(outside)
    code, out = invoke("preview", "data/tp.zarr", "--out", "pv.png")
    assert code == 0, out
    assert outside.read_text() == "keep me\n"


def test_a_study_writes_no_record_through_a_linked_row_folder(work):
    elsewhere = work / "elsewhere"
    elsewhere.mkdir()
    Path("results/s").mkdir(parents=True)
    Path("results/s/a").symlink_to(elsewhere)
    code, out = invoke("study", "s.toml", "--rows", "a")
    one_line_error(code, out, "results/s/a", "symbolic link")
    assert list(elsewhere.iterdir()) == []
    code, out = invoke("run", "p.toml", "--record", "results/s/a/seed-0.json")
    one_line_error(code, out, "results/s/a", "symbolic link")
    assert list(elsewhere.iterdir()) == []
    # a link planted at the record's own name
    Path("results/s/a").unlink()
    Path("results/s/a").mkdir()
    outside = work / "outside.json"
    outside.write_text('{"record_version": 1}')
    Path("results/s/a/seed-0.json").symlink_to(outside)
    before = tree(work)
    for argv in (["study", "s.toml", "--rows", "a"], ["run", "p.toml", "--record", "results/s/a/seed-0.json"]):
        one_line_error(*invoke(*argv), "results/s/a/seed-0.json", "symbolic link")
    assert tree(work) == before


def test_an_eval_resumed_with_a_link_planted_in_its_ledger_is_refused(work):
    outside = work / "outside.txt"
    outside.write_text("keep me\n")
    code, out = invoke("eval", "--expert", "--tasks", "open_drawer", "--episodes", "2", "--max-steps", "2",
                       "--out", "ev2", "--quiet")
    assert code == 0, out
    man = Path("ev2/manifest.json")
    identity = json.loads(man.read_text())["identity"]
    man.unlink()  # unfinished, as a killed run leaves it: its build file, no manifest
    Path("ev2/_build.json").write_text(json.dumps(identity, indent=1))
    Path("ev2/results.jsonl").unlink()
    Path("ev2/results.jsonl").symlink_to(outside)
    code, out = invoke("eval", "--expert", "--tasks", "open_drawer", "--episodes", "2", "--max-steps", "2",
                       "--out", "ev2", "--quiet")
    one_line_error(code, out, "ev2/results.jsonl")
    assert outside.read_text() == "keep me\n"


def test_a_clock_planted_in_an_unfinished_output_is_neither_read_through_a_link_nor_written_through(work):
    """A resumed stage's earlier_seconds comes from its own _clock.json: a link planted there (to a
    file claiming hours, or to /dev/zero) is not read, and is replaced, never written through."""
    from mvpdata.core.outputs import CLOCK_FILE

    outside = work / "outside.json"
    outside.write_text('{"kept_s": 99999}')
    args = ["eval", "--expert", "--tasks", "open_drawer", "--episodes", "2", "--max-steps", "2", "--out", "ev3", "--quiet"]
    code, out = invoke(*args)
    assert code == 0, out
    identity = json.loads(Path("ev3/manifest.json").read_text())["identity"]
    for target in (outside, Path("/dev/zero")):
        Path("ev3/manifest.json").unlink(missing_ok=True)  # unfinished, as a killed run leaves it
        Path("ev3/_build.json").write_text(json.dumps(identity, indent=1))
        Path("ev3/results.jsonl").unlink(missing_ok=True)
        Path("ev3", CLOCK_FILE).symlink_to(target)
        code, out = invoke(*args)
        assert code == 0, out
        assert json.loads(Path("ev3/manifest.json").read_text())["earlier_seconds"] == 0
        assert not Path("ev3", CLOCK_FILE).exists() and not Path("ev3", CLOCK_FILE).is_symlink()
    assert outside.read_text() == '{"kept_s": 99999}'


# --------------------------------------------------------------------------- tracebacks -> one line
@pytest.mark.parametrize("change", [
    ('[[contrast]]\na = "a"\nb = "b"', '[contrast]\na = "a"\nb = "b"'),
    ("[[row]]\nlabel = \"a\"", "row = 5\n[[row]]\nlabel = \"a\""),
    ("[study]", "row = [1]\n[study]"),
    ("[study]", "contrast = 5\n[study]"),
    ("[study]", "contrast = [1]\n[study]"),
    ("[study]", "reference = 7\n[study]"),
    ("[study]", "reference = [1]\n[study]"),
])
def test_a_study_file_of_the_wrong_shape_is_one_line(work, change):
    text = STUDY + '\n[[contrast]]\na = "a"\nb = "b"\n'
    Path("bad.toml").write_text(text.replace(*change, 1))
    code, out = invoke("study", "bad.toml", "--dry-run")
    one_line_error(code, out, "bad.toml")


@pytest.mark.parametrize("record, why", [
    ([], "not a record"),
    ({"measure": "x"}, "measure"),
    ({"pipeline": None}, "pipeline"),
    ({"measure": {"episodes": []}}, "has no episodes"),
    ({"measure": {"episodes": [{"variation": 0, "seed": 1, "success": True}]}}, "task"),
    ({"measure": {"episodes": [5]}}, "episode 1"),
    ({"measure": {"episodes": [{"task": "t", "variation": 0, "seed": 1, "success": "false"}]}}, "success"),
])
def test_a_record_that_does_not_fit_the_schema_is_named(work, record, why):
    Path("results/s/a").mkdir(parents=True)
    rec = record if isinstance(record, list) else _made_record(**record)
    if isinstance(record, dict) and record.get("pipeline", 0) is None:
        rec.pop("pipeline")
    Path("results/s/a/seed-0.json").write_text(json.dumps(rec))
    for cmd in (["report", "s.toml"], ["study", "s.toml", "--dry-run"]):
        code, out = invoke(*cmd)
        one_line_error(code, out, "results/s/a/seed-0.json", why)


@pytest.mark.parametrize("text, argv, why", [
    (PIPE, ["--reseed", "points=²"], "write STAGE=N"),
    ("stage = [1]\n", [], "not a table"),
    ('stage = ["a"]\n', [], "not a table"),
    ('[[stage]]\nname = ["e"]\ncommand = "eval"\n', [], "name"),
    ('[variant.v]\n"s.seed" = 1\n[[stage]]\nname = "s"\nout = "x"\n', ["--variant", "v"], "needs a command"),
    ('[[stage]]\nname = "s"\nout = "x"\n', ["--set", "s.seed=1"], "needs a command"),
])
def test_bad_pipelines_and_reseeds_are_one_line(work, text, argv, why):
    Path("bad.toml").write_text(text)
    code, out = invoke("run", "bad.toml", "--dry-run", *argv)
    one_line_error(code, out, why)


@pytest.mark.parametrize("content, argv, why", [
    (None, ["ev"], "NAME=EVAL_DIR"),
    ("[]\n", ["x=ev"], "not an episode"),
    ("", ["x=ev"], "holds no episodes"),
])
def test_analyze_evals_names_a_bad_row_or_results_file(work, content, argv, why):
    Path("ev").mkdir()
    if content is not None:
        Path("ev/results.jsonl").write_text(content)
    code, out = invoke("analyze", "evals", *argv)
    one_line_error(code, out, why)


# ----------------------------------------------------------------------- silently wrong -> refused
@pytest.mark.parametrize("change, why", [
    (('label = "b"\npipeline = "p.toml"\nvariants = ["more"]', 'label = "b"\npipeline = "p.toml"\nvariants = ["mroe"]'),
     "no variant called 'mroe'"),
    (('label = "b"\npipeline = "p.toml"\n', 'label = "b"\npipeline = "p.toml"\nset = ["points.points=abc"]\n'),
     "points = 'abc'"),
    (("seeds = [0]", 'seeds = [0]\nmeasure = "nope"'), "has no stage 'nope'"),
    (("seeds = [0]", 'seeds = [0]\nmeasure = "points"'), "is mvpdata build-objaverse"),
    (("seeds = [0]", 'seeds = [0]\nalso = ["eval-off"]'), "no stage 'eval-off' that runs"),
    (('reseed = ["points"]', 'reseed = ["points", "zzz"]'), "reseed names zzz"),
    (('label = "b"\npipeline = "p.toml"\n', 'label = "b"\npipeline = "p.toml"\nset = ["points.uids=a\\nb"]\n'),
     "control characters"),
    (("seeds = [0]", "seeds = []"), "no seeds"),
    (("seeds = [0]", 'seeds = [0]\n[[contrast]]\na = "a"\nb = "b"\n[[contrast]]\na = "b"\nb = "a"\n[study.x]'),
     "declared twice"),
])
def test_print_commands_resolves_every_run_before_printing_a_line(work, change, why):
    Path("bad.toml").write_text(STUDY.replace(*change, 1).replace("[study.x]", ""))
    code, out = invoke("study", "bad.toml", "--print-commands")
    one_line_error(code, out, why)
    assert "mvpdata run" not in out


def test_a_reference_mean_must_be_a_percentage_and_seeds_and_rows_declared_ones(work):
    Path("bad.toml").write_text(STUDY + '[[reference]]\nlabel = "x"\nvalues = { t = 1.0 }\nmean = 1e400\n')
    one_line_error(*invoke("study", "bad.toml", "--dry-run"), "reference 1", "a percentage")
    one_line_error(*invoke("study", "s.toml", "--seeds", "5", "--dry-run"), "seed 5 is declared for none")
    one_line_error(*invoke("study", "s.toml", "--rows", "a,a", "--dry-run"), "--rows names a more than once")


@pytest.mark.parametrize("argv, why", [
    (["--set", "points.points=1e9"], "a whole number"),
    (["--set", "points.points=2.5"], "a whole number"),
    (["--set", "points.points=true"], "not true or false"),
    (["--set", 'eval.args=["x"]'], "positional argument"),
    (["--reseed", "points=3,points=4"], "given twice"),
    (["--set", "points.points=5", "--set", "points.points=6"], "given twice"),
])
def test_a_value_the_stage_would_refuse_is_refused_before_any_stage_runs(work, argv, why):
    before = tree(work)
    code, out = invoke("run", "p.toml", *argv)
    one_line_error(code, out, why)
    assert tree(work) == before


def test_an_explicit_out_is_taken_as_given_even_when_it_is_the_files_own(work):
    r = resolve("p.toml", main, sets=[("points", "out", "data/tp.zarr")], reseeds=[("points", 3)])
    assert _outs(r)["points"] == "data/tp.zarr"
    assert _outs(resolve("p.toml", main, reseeds=[("points", 3)]))["points"] == "data/tp-seed3.points.zarr"


def test_report_counts_no_string_as_a_success_and_refuses_odd_names_and_pages(work):
    Path("results/s/a").mkdir(parents=True)
    Path("results/s/a/seed-0.json").write_text(json.dumps(_made_record()))
    Path("results/s/a/seed-00.json").write_text(json.dumps(_made_record()))
    one_line_error(*invoke("report", "s.toml"), "results/s/a/seed-00.json", "leading zeros")
    Path("results/s/a/seed-00.json").unlink()
    code, text = invoke("report", "s.toml")
    assert code == 0 and "| a | 1 of 1 | 100.0 |" in text, text
    block = "<!-- report s.toml -->\nold\n<!-- end report -->\n"
    Path("two.md").write_text(block + "between\n" + block)
    before = tree(work)
    for opt in ("--write-into", "--check"):
        one_line_error(*invoke("report", "s.toml", opt, "two.md"), "two.md", "2 '<!-- report s.toml -->' blocks")
    assert tree(work) == before
    Path("m.toml").write_text(STUDY.replace('about = "one row"', 'about = "a <!-- end report --> b"'))
    Path("page.md").write_text(block.replace("s.toml", "m.toml"))
    one_line_error(*invoke("report", "m.toml", "--write-into", "page.md"), "m.toml", "report marker")
    assert Path("page.md").read_text() == block.replace("s.toml", "m.toml")


def test_eval_and_collect_demos_read_perturb_with_one_parser(work):
    from mvpdata.configs.stages import EvalParams
    from mvpdata.stages.eval import evaluate

    for cmd in (["eval", "--expert", "--tasks", "open_drawer", "--out", "x"], ["collect-demos", "--tasks", "open_drawer",
                                                                              "--out", "y.zarr"]):
        code, out = invoke(*cmd, "--perturb", "bogus")
        one_line_error(code, out, "--perturb", "unknown perturbation 'bogus'")
    with pytest.raises(ValueError, match="unknown perturbation 'bogus'"):
        evaluate(None, "x", tasks=["open_drawer"], expert=True, params=EvalParams(perturb="bogus"))
    assert not Path("x").exists() and not Path("y.zarr").exists()


def test_analyze_evals_refuses_a_repeated_row_and_a_picture_not_named_png(work):
    Path("ev").mkdir()
    Path("ev/results.jsonl").write_text(json.dumps({"task": "t", "seed": 1, "variation": 0, "success": True}) + "\n")
    one_line_error(*invoke("analyze", "evals", "x=ev", "x=ev"), "x: names two rows")
    one_line_error(*invoke("analyze", "evals", "x=ev", "--png", "runs/feval"), "runs/feval", ".png")
    assert not Path("runs").exists()


def test_the_study_job_without_an_array_id_keeps_its_options(work):
    env = {k: v for k, v in os.environ.items() if k != "SLURM_ARRAY_TASK_ID"}
    env["MVP"] = f"{sys.executable} -m mvpdata"
    job = ROOT / "scripts" / "slurm" / "study.sbatch"
    r = subprocess.run(["bash", str(job), "s.toml", "--dry-run", "--set", "eval.workers=1"], env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "missing" in r.stdout and not Path("data").exists()  # a dry run: nothing was made
    r = subprocess.run(["bash", str(job), "s.toml", "--set", "points.points=9"], env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "only how a stage runs" in r.stderr and not Path("data").exists()


def test_a_control_character_in_a_set_or_variant_value_is_refused_before_any_stage_runs(work):
    Path("v.toml").write_text('[variant.nl]\n"points.uids" = "a\\nb"\n' + PIPE.replace("[variant.more]", "[variant.m]"))
    before = tree(work)
    for argv in (["p.toml", "--set", "points.uids=a\nb"], ["v.toml", "--variant", "nl"], ["p.toml", "--set", "eval.tasks=open_drawer\tturn_tap"]):
        code, out = invoke("run", *argv)
        one_line_error(code, out, "control characters")
    assert tree(work) == before
    with pytest.raises(PipelineError, match="control characters"):
        resolve("p.toml", main, sets=[("points", "uids", "a\nb")])


def test_records_are_read_through_no_planted_results_link_and_no_fifo(work):
    """report, browse and study --dry-run read records as carefully as study writes them: a
    results/<study> that is a link, or a FIFO at a record's name, is one line naming it, and
    nothing hangs or changes."""
    import os
    import subprocess
    import sys

    elsewhere = work / "elsewhere"
    (elsewhere / "a").mkdir(parents=True)
    (elsewhere / "a" / "seed-0.json").write_text(json.dumps(_made_record()))
    Path("results").mkdir()
    Path("results/s").symlink_to(elsewhere)
    before = tree(work)
    for argv in (["report", "s.toml"], ["study", "s.toml", "--dry-run"]):
        one_line_error(*invoke(*argv), "results/s", "symbolic link")
    code, out = invoke("browse", "s.toml", "--out", "site")
    assert "results/s" in out and "symbolic link" in out and "Traceback" not in out, out
    assert {k: v for k, v in tree(work).items() if not k.startswith(("site", ".site"))} == before
    Path("results/s").unlink()
    Path("results/s/a").mkdir(parents=True)
    os.mkfifo("results/s/a/seed-0.json")
    for argv in (["report", "s.toml"], ["study", "s.toml", "--dry-run"]):
        # in a child process with a deadline: a read that blocked on the FIFO would hang here
        r = subprocess.run([sys.executable, "-m", "mvpdata.cli", *argv], capture_output=True, text=True, timeout=60)
        one_line_error(r.returncode, r.stderr + r.stdout, "results/s/a/seed-0.json", "not a regular file")
