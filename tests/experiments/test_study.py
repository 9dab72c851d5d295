"""Variants of a pipeline file, studies of rows x seeds, their records and `mvpdata report`."""

import json
from pathlib import Path

import pytest
import tomllib
from cli_helpers import write_pipeline
from click.testing import CliRunner

from mvpdata.cli import main
from mvpdata.experiments.figures import plot_study, seed_paths
from mvpdata.experiments.pipeline import PipelineError, load_pipeline
from mvpdata.experiments.records import ISA_FLAGS, load_records
from mvpdata.experiments.report import embedded, other_evaluations, report_markdown, study_tables
from mvpdata.experiments.study import StudyError, command_line, load_study, resolve_run
from mvpdata.experiments.variants import resolve, variant_names

ROOT = Path(__file__).parents[2]

VARIANTS = """
[variant.big]
about = "more points"
"points.points" = 800

[variant.r2]
"views.renders" = 2

[variant.bare]
"look.args" = ["${points}"]
"""


def _write(tmp_path):
    return write_pipeline(tmp_path, points=500, head=VARIANTS)


def test_a_variant_renames_what_it_changes_and_what_reads_it_and_shares_what_comes_before(tmp_path):
    p = _write(tmp_path)
    r = resolve(p, main, variants=["r2"])
    outs = {s.name: s.out for s in r.stages}
    assert outs == {"points": f"{tmp_path}/points.zarr", "views": f"{tmp_path}/views-r2.zarr", "look": f"{tmp_path}/v-r2.png"}
    assert r.stages[2].args == [f"{tmp_path}/views-r2.zarr"]
    # in order, and a reseed after them; each name once
    r = resolve(p, main, variants=["big", "r2"], reseeds=[("views", 3)], sets=[("views", "image_size", 48)])
    outs = {s.name: s.out for s in r.stages}
    assert outs["points"] == f"{tmp_path}/points-big.zarr"
    assert outs["views"] == f"{tmp_path}/views-big-r2-views.imagesize48-seed3.views.zarr"
    assert r.labels["look"] == ["big", "r2", "views.imagesize48", "seed3.views"]
    # a change that changes nothing names nothing: the file's own outputs
    r = resolve(p, main, sets=[("points", "points", 500), ("views", "workers", 2), ("views", "max_failures", 3)],
                reseeds=[("views", 0)])
    assert [s.out for s in r.stages] == [f"{tmp_path}/points.zarr", f"{tmp_path}/views.zarr", f"{tmp_path}/v.png"]
    assert r.settings_sha256() == resolve(p, main).settings_sha256()  # how a stage runs enters no hash
    assert resolve(p, main).settings_sha256() == resolve(p, main, reseeds=[("views", 0)]).settings_sha256()
    assert variant_names(p) == {"big": "more points", "r2": "", "bare": ""}


def test_a_stage_nothing_reads_any_more_is_not_run(tmp_path):
    p = _write(tmp_path)
    r = resolve(p, main, variants=["bare"])
    assert [s.name for s in r.stages] == ["points", "look"] and r.dropped == ["views"]
    res = CliRunner().invoke(main, ["run", str(p), "--variant", "bare", "--dry-run"])
    assert res.exit_code == 0, res.output
    assert "not run: views" in res.output and "[views]" not in res.output


@pytest.mark.parametrize("argv, message", [
    (["--variant", "r3"], "no variant called 'r3' (did you mean 'r2'?)"),
    (["--set", "veiws.renders=2"], "names no stage called 'veiws' (did you mean 'views'?)"),
    (["--set", "views.render=2"], "'render' is not an option of stage views (mvpdata render-views) (did you mean 'renders'?)"),
    (["--reseed", "look=2"], "stage look (mvpdata preview) takes no --seed"),
    (["--reseed", "views"], "write STAGE=N"),
])
def test_unknown_variants_stages_and_options_are_refused_before_anything_runs(tmp_path, argv, message):
    p = _write(tmp_path)
    res = CliRunner().invoke(main, ["run", str(p), *argv])
    assert res.exit_code == 1 and message in res.output, res.output
    assert not (tmp_path / "points.zarr").exists()


def test_a_bad_variant_table_names_the_variant(tmp_path):
    p = _write(tmp_path)
    p.write_text(p.read_text().replace('"points.points" = 800', '"points.pionts" = 800'))
    with pytest.raises(PipelineError, match=r"variant big: 'pionts' is not an option of stage points \(mvpdata build-objaverse\) \(did you mean 'points'"):
        resolve(p, main, variants=["big"])
    load_pipeline(p, main)  # the file itself, without the variant, is fine


def test_the_run_manifest_records_the_variants_and_the_resolved_settings(tmp_path):
    p = _write(tmp_path)
    res = CliRunner().invoke(main, ["run", str(p), "--variant", "r2"])
    assert res.exit_code == 0, res.output
    man = json.loads((tmp_path / "views-r2.zarr" / "manifest.json").read_text())
    r = resolve(p, main, variants=["r2"])
    assert man["pipeline"]["variants"] == ["r2"] and man["pipeline"]["stage"] == "views"
    assert man["pipeline"]["settings_sha256"] == r.settings_sha256()
    assert {"stage": "views", "key": "renders", "value": 2, "by": "variant r2"} in man["pipeline"]["changes"]
    # the plain file's outputs are untouched and still to be made
    assert not (tmp_path / "views.zarr").exists()


TINY = """
[variant.two]
about = "two episodes a task"
"demos.episodes" = 2

[variant.again]
about = "the same as two, under another name"
"demos.episodes" = 2

[[stage]]
name = "demos"
command = "collect-demos"
tasks = "open_drawer"
episodes = 1
out = "data/demos.zarr"
seed = 0
quiet = true

[[stage]]
name = "policy"
command = "train policy"
demos = "${demos}"
arch = "small"
out = "runs/policy"
image_size = 22
patch_size = 11
augment = false
batch_size = 2
steps = 2
warmup = 1
ckpt_every = 2
log_every = 1
seed = 0
quiet = true

[[stage]]
name = "eval"
command = "eval"
policy = "${policy}"
tasks = "open_drawer"
episodes = 2
max_steps = 2
out = "runs/eval"
quiet = true
"""

STUDY = """
[study]
name = "tiny"
about = "one task, two rows"
seeds = [0, 1]
reseed = ["demos", "policy"]

[[row]]
label = "one"
pipeline = "tiny.toml"

[[row]]
label = "two"
pipeline = "tiny.toml"
variants = ["two"]
seeds = [0]

[[row]]
label = "again"
pipeline = "tiny.toml"
variants = ["again"]
seeds = [0]

[[contrast]]
a = "two"
b = "one"
"""


def test_a_records_stage_time_counts_the_killed_runs_before_a_resume():
    """stage_seconds: the last process's span (from `mvpdata run`'s start) plus the manifest's
    earlier_seconds (what killed runs before it spent up to their last kept work)."""
    from mvpdata.experiments.records import _seconds

    man = {"created": "2026-12-24T10:00:30Z", "finished": "2026-12-24T10:10:00Z",
           "pipeline": {"started": "2026-12-24T10:00:00Z"}}
    assert _seconds(man) == 600.0  # written before earlier_seconds existed: its own span
    assert _seconds({**man, "earlier_seconds": 1234.5}) == 1834.5
    for bad in (-1, float("nan"), float("inf"), "60", True, None):
        assert _seconds({**man, "earlier_seconds": bad}) == 600.0  # a hand-edited value is not added
    assert _seconds({"created": "2026-12-24T10:00:30Z"}) is None  # unfinished


@pytest.mark.heavy
def test_a_study_runs_what_is_missing_leaves_records_and_the_report_reads_them(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("tiny.toml").write_text(TINY)
    Path("tiny-study.toml").write_text(STUDY)
    res = CliRunner().invoke(main, ["study", "tiny-study.toml", "--print-commands"])
    assert res.exit_code == 0, res.output
    assert res.output.splitlines() == [
        "mvpdata run tiny.toml --reseed demos=0,policy=0 --record results/tiny/one/seed-0.json",
        "mvpdata run tiny.toml --reseed demos=1,policy=1 --record results/tiny/one/seed-1.json",
        "mvpdata run tiny.toml --variant two --reseed demos=0,policy=0 --record results/tiny/two/seed-0.json",
        "mvpdata run tiny.toml --variant again --reseed demos=0,policy=0 --record results/tiny/again/seed-0.json"]
    res = CliRunner().invoke(main, ["study", "tiny-study.toml", "--rows", "one", "--seeds", "1"])
    assert res.exit_code == 0, res.output
    rec = json.loads(Path("results/tiny/one/seed-1.json").read_text())
    assert (rec["study"], rec["row"], rec["seed"]) == ("tiny", "one", 1)
    assert rec["settings"]["policy"]["options"]["seed"] == 1 and rec["settings"]["demos"]["options"]["seed"] == 1
    assert rec["settings"]["policy"]["options"]["out"] == "runs/policy-seed1.demos+policy"
    eps = rec["measure"]["episodes"]
    assert len(eps) == 2 and set(eps[0]) == {"task", "variation", "seed", "split", "success", "steps", "error"}
    assert {e["split"] for e in eps} == {"test"} and rec["machine"]["cores"] >= 1
    # the vector units that set a run's speed are named (hosts of one model name differ 3-5x by them)
    flags = next((set(line.split(":", 1)[1].split()) for line in Path("/proc/cpuinfo").read_text().splitlines()
                  if line.startswith("flags")), set()) if Path("/proc/cpuinfo").is_file() else set()
    assert rec["machine"]["isa"] == [f for f in ISA_FLAGS if f in flags] and "avx2" in ISA_FLAGS
    # each stage's wall time, from its manifest's second-resolution times: a tiny stage on a fast
    # host takes under a second and records 0, so the test asks for the number, not its size
    assert {"demos", "policy", "eval"} <= set(rec["stage_seconds"])
    assert all(isinstance(v, (int, float)) and v >= 0 for v in rec["stage_seconds"].values())
    assert len(Path("results/tiny/one/seed-1.json").read_bytes()) < 20_000
    # the same line as `mvpdata run` gives the same record's settings; a finished run is skipped
    res = CliRunner().invoke(main, ["study", "tiny-study.toml", "--rows", "one", "--seeds", "1", "--dry-run"])
    assert res.exit_code == 0 and "done" in res.output, res.output
    res = CliRunner().invoke(main, ["study", "tiny-study.toml"])
    assert res.exit_code == 0, res.output
    st = load_study("tiny-study.toml")
    recs = load_records(st)
    assert sorted(recs) == [("again", 0), ("one", 0), ("one", 1), ("two", 0)]
    # row `again` computes what row `two` computed, under other names: it takes up two's outputs,
    # and its record names them and keeps their episodes
    assert "[demos] reusing data/demos-two.zarr" in res.output and "[eval] reusing runs/eval-two" in res.output
    again, two = recs[("again", 0)], recs[("two", 0)]
    assert [again["settings"][s]["options"]["out"] for s in ("demos", "policy", "eval")] == \
        [two["settings"][s]["options"]["out"] for s in ("demos", "policy", "eval")]
    assert again["measure"] == two["measure"] and not Path("runs/eval-again").exists()
    assert all(r["pipeline"]["settings_sha256"] == resolve_run(st, st.row(k[0]), k[1], main).settings_sha256()
               for k, r in recs.items())
    res = CliRunner().invoke(main, ["report", "tiny-study.toml", "--png", "img"])
    assert res.exit_code == 0, res.output
    assert "| one | 2 of 2 |" in res.output and "| two vs one | 1 |" in res.output and Path("img/tiny.png").is_file()
    # a record whose settings the study no longer resolves to is marked stale
    Path("tiny.toml").write_text(TINY.replace("steps = 2", "steps = 3"))
    text = report_markdown(load_study("tiny-study.toml"), main)
    assert "Stale, left out of the tables" in text and "one seed 0, one seed 1" in text
    assert "| one | 0 of 2 | not run |" in text  # a stale record counts in no table or test


def test_the_slurm_study_job_runs_line_i_of_the_studys_commands(tmp_path, monkeypatch):
    import os
    import subprocess
    import sys

    monkeypatch.chdir(tmp_path)
    Path("tiny.toml").write_text(TINY)
    Path("tiny-study.toml").write_text(STUDY)
    job = ROOT / "scripts" / "slurm" / "study.sbatch"
    env = dict(os.environ, MVP=f"{sys.executable} -m mvpdata", SLURM_ARRAY_TASK_ID="1")
    r = subprocess.run(["bash", str(job), "tiny-study.toml", "--dry-run"], env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert "--out data/demos-seed1.demos.zarr --seed 1" in r.stdout and "runs/eval-seed1.demos+policy" in r.stdout
    env["SLURM_ARRAY_TASK_ID"] = "4"  # the study has four runs: 0 to 3
    r = subprocess.run(["bash", str(job), "tiny-study.toml"], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "fewer runs (4)" in r.stderr


def _record(study, row, seed, outcomes):
    return {"record_version": 1, "study": study, "row": row, "seed": seed, "pipeline": {"settings_sha256": "x"},
            "settings": {},
            "measure": {"episodes": [{"task": t, "variation": 0, "seed": i, "split": "test", "success": s, "steps": 1,
                                      "error": None} for i, (t, s) in enumerate(outcomes)]}}


def test_the_report_tables_from_made_up_records(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("p.toml").write_text("[[stage]]\nname='eval'\ncommand='eval'\nexpert=true\ntasks='open_drawer'\nout='e'\n")
    Path("s.toml").write_text(STUDY.replace("tiny.toml", "p.toml").replace('reseed = ["demos", "policy"]', "reseed = []")
                              .replace('variants = ["two"]\n', ""))
    st = load_study("s.toml")
    recs = {("one", 0): _record("tiny", "one", 0, [("a", True), ("a", False), ("b", False), ("b", False)]),
            ("one", 1): _record("tiny", "one", 1, [("a", True), ("a", True), ("b", False), ("b", False)]),
            ("two", 0): _record("tiny", "two", 0, [("a", True), ("a", True), ("b", True), ("b", False)])}
    text = study_tables(st, recs)
    assert "| one | 2 of 2 | 25.0, 50.0 | 37.5 | -121.3 to 196.3 | 37.5 (13.7 to 69.4) | 8 |" in text
    # the figure joins a seed's runs across the rows in declared order; seed 1 has one run, a dot
    assert seed_paths(st, recs) == {0: [(0, 25.0), (1, 75.0)], 1: [(0, 50.0)]}
    assert plot_study(st, recs, tmp_path / "tiny.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| two | 1 of 1 | 75.0 | 75.0 | n/a | 75.0 (30.1 to 95.4) | 4 |" in text
    # per task: a at 50% and 100% -> 75 (3 of 4 pooled), b 0 of 4; a line a task, a column a row
    assert "| task | one | two |" in text and "| a | 75.0 (30-95) | 100.0 (34-100) |" in text
    assert "| b | 0.0 (0-49) | 50.0 (9-91) |" in text and "| mean over tasks | 37.5 | 75.0 |" in text
    # two vs one on seed 0: episodes 1 and 2 gained, none lost; 50 points
    assert "| two vs one | 1 | +50.0 | n/a | 1.000 (1.000) | 2 / 0 | 0.500 (0.500) | s0: 2/0, 0.500 |" in text


def test_the_report_sets_references_beside_the_rows_and_tables_the_grounding_and_the_time_input(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("p.toml").write_text("[[stage]]\nname='eval'\ncommand='eval'\nexpert=true\ntasks='open_drawer'\nout='e'\n"
                              "[[stage]]\nname='eval-swapped'\ncommand='eval'\nexpert=true\ntasks='open_drawer'\n"
                              "instruction='swapped'\nout='s'\n")
    Path("s.toml").write_text(STUDY.replace("tiny.toml", "p.toml")
                              .replace('reseed = ["demos", "policy"]', 'reseed = []\nalso = ["eval-swapped"]')
                              .replace('variants = ["two"]\n', "")
                              + '[[reference]]\nlabel = "RVT-1"\nsource = "a paper"\nvalues = { a = 52.0 }\nmean = 62.9\n')
    st = load_study("s.toml")
    assert st.also == ["eval-swapped"] and st.references[0].values == {"a": 52.0}
    rec = _record("tiny", "one", 0, [("a", True), ("a", True), ("b", True), ("b", False)])
    told = _record("tiny", "one", 0, [("a", False), ("a", True), ("b", True), ("b", False)])["measure"]
    rec["also"] = {"eval-swapped": {**told, "instruction": "swapped"}}
    text = study_tables(st, {("one", 0): rec})
    assert "| task | one | RVT-1 |" in text and "| a | 100.0 (34-100) | 52.0 |" in text and "| b | 50.0 (9-91) |  |" in text
    assert "| mean over tasks | 75.0 | 62.9 |" in text
    # told another variation's words: a falls from 2 of 2 to 1 of 2, b stays at 1 of 2
    assert "| a | 100, 50 (n=2) |" in text and "| b | 50, 50 (n=2) |" in text and "| all | 75.0, 50.0 (n=4) |" in text
    assert "--also eval-swapped" in command_line(st, st.rows[0], 0, main)
    # the time input held at 0 on the same episodes: its own table, beside the grounding's
    zeroed = _record("tiny", "one", 0, [("a", True), ("a", False), ("b", False), ("b", False)])["measure"]
    rec["also"]["eval-notime"] = {**zeroed, "time": "zero"}
    text = study_tables(st, {("one", 0): rec})
    timed = text[text.index("The time input"):]
    assert "| task | one: own, time 0 |" in timed and "| a | 100, 50 (n=2) |" in timed and "| all | 75.0, 25.0 (n=4) |" in timed
    assert "Other evaluations" not in text  # the grounding and the time input have their own tables
    # an also stage no ablation marks (a policy kept at an earlier step): a line under the measure's
    early = _record("tiny", "one", 0, [("a", True), ("a", False), ("b", False), ("b", False)])["measure"]
    rec["also"]["eval-1800"] = early
    text = study_tables(st, {("one", 0): rec})
    other = text[text.index("Other evaluations"):]
    assert "| stage | one |" in other and "| eval (the measure) | 75.0 (3 of 4) |" in other
    assert "| eval-1800 | 25.0 (1 of 4) |" in other and "eval-notime |" not in other
    Path("bad.toml").write_text(Path("s.toml").read_text().replace("a = 52.0", "a = 152.0"))
    with pytest.raises(StudyError, match="percentages"):
        load_study("bad.toml")


def test_a_pilots_checkpoints_read_in_their_declared_order_and_the_figure_draws_them(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("p.toml").write_text("".join(f"[[stage]]\nname='{n}'\ncommand='eval'\nexpert=true\ntasks='open_drawer'\nout='{n}'\n"
                                      for n in ("eval", "eval-900", "eval-1800")))
    # declared out of alphabetical order: the curve must follow the declaration, not the names
    Path("s.toml").write_text(STUDY.replace("tiny.toml", "p.toml").replace('variants = ["two"]\n', "")
                              .replace('reseed = ["demos", "policy"]', 'reseed = []\nalso = ["eval-900", "eval-1800"]'))
    st = load_study("s.toml")
    rec = _record("tiny", "one", 0, [("a", True), ("a", True), ("b", True), ("b", False)])
    rec["also"] = {"eval-1800": _record("tiny", "one", 0, [("a", True), ("a", False), ("b", True), ("b", False)])["measure"],
                   "eval-900": _record("tiny", "one", 0, [("a", False), ("a", False), ("b", True), ("b", False)])["measure"]}
    found = other_evaluations(st, {("one", 0): rec})
    assert list(found) == ["eval-900", "eval-1800"] and found["eval-900"] == {"one": [False, False, True, False]}
    out = plot_study(st, {("one", 0): rec}, tmp_path / "img" / "pilot.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plot_study(st, {("one", 0): rec}, tmp_path / "again.png").read_bytes() == out.read_bytes()


def test_a_study_file_is_checked_before_anything_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("tiny.toml").write_text(TINY)
    for bad, message in [(STUDY.replace('b = "one"', 'b = "three"'), "'three' is not a row"),
                         (STUDY.replace('pipeline = "tiny.toml"\nvariants', 'pipeline = "no.toml"\nvariants'), "no pipeline file no.toml"),
                         (STUDY.replace('label = "two"', 'label = "one"'), "a row label is used twice"),
                         (STUDY.replace("[study]", "[studdy]"), "unknown top-level key"),
                         (STUDY.replace('label = "two"', 'label = "a b"'), "label: letters")]:
        Path("s.toml").write_text(bad)
        with pytest.raises(StudyError, match=message):
            load_study("s.toml")
    Path("s.toml").write_text(STUDY.replace('variants = ["two"]', 'variants = ["three"]'))
    res = CliRunner().invoke(main, ["study", "s.toml", "--dry-run"])
    assert res.exit_code == 1 and "no variant called 'three'" in res.output


STUDIES = sorted((ROOT / "studies").glob("*.toml"))


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.name)
def test_every_committed_study_row_resolves_and_prints_its_commands(path, monkeypatch):
    monkeypatch.chdir(ROOT)
    st = load_study(path.relative_to(ROOT))
    runs = st.runs()
    for row, seed in runs:
        resolve_run(st, row, seed, main)
    res = CliRunner().invoke(main, ["study", str(path.relative_to(ROOT)), "--print-commands"])
    assert res.exit_code == 0 and len(res.output.splitlines()) == len(runs), res.output
    load_records(st)  # every committed record belongs to a declared run


PIPELINES = sorted((ROOT / "pipelines").glob("*.toml"))


@pytest.mark.parametrize("path", PIPELINES, ids=lambda p: p.name)
def test_every_variant_of_every_committed_pipeline_resolves(path):
    base = resolve(path, main)
    for name in variant_names(path):
        r = resolve(path, main, variants=[name])  # the dry run's resolution
        assert r.settings_sha256() != base.settings_sha256(), f"variant {name} changes nothing"
        changed = {c.stage for c in r.changes if c.key != "enabled"}
        assert all(name in r.labels[s] for s in changed if s in r.labels), name


def test_each_study_page_holds_exactly_what_the_report_prints_from_the_committed_records(monkeypatch):
    """docs/results/<study>.md embeds its study's report block, equal to what `mvpdata report`
    prints from the committed records; docs/results.md keeps the verdicts under 200 lines and
    links every study's page."""
    monkeypatch.chdir(ROOT)
    index = (ROOT / "docs" / "results.md").read_text()
    assert index.count("\n") < 200 and embedded(index, "studies/table1.toml") is None
    for path in STUDIES:
        rel = path.relative_to(ROOT)
        page = ROOT / "docs" / "results" / f"{path.stem}.md"
        assert f"(results/{path.stem}.md)" in index, f"docs/results.md links no page of {rel}"
        block = embedded(page.read_text(), rel)
        assert block is not None, f"{page} embeds no report block of {rel}"
        assert block == report_markdown(load_study(rel), main), f"mvpdata report {rel} --write-into {page}"


def test_study_toml_is_valid_toml_for_every_committed_study():
    for path in STUDIES:
        assert "study" in tomllib.loads(path.read_text())


def test_the_report_tables_colosseum_factors_beside_the_unperturbed_episodes(tmp_path, monkeypatch):
    """also stages whose record names a COLOSSEUM factor: a line a row, a column a factor (mean
    over seeds), the measure's own outcomes on the same episodes as 'no perturbation', the mean
    over factors, and the fixed-sequence test, not tested while the first contrast is not rejected."""
    from mvpdata.experiments.figures import plot_colosseum

    monkeypatch.chdir(tmp_path)
    Path("p.toml").write_text("[[stage]]\nname='eval'\ncommand='eval'\nexpert=true\ntasks='open_drawer'\nout='e'\n")
    Path("s.toml").write_text(STUDY.replace("tiny.toml", "p.toml").replace('reseed = ["demos", "policy"]', "reseed = []")
                              .replace('variants = ["two"]\n', ""))
    st = load_study("s.toml")

    def perturbed(factor, outcomes):  # episodes 0 and 2 of the measure, under a factor
        return {"stage": factor, "perturb": factor, "suite": 3, "instruction": "own", "time": "own", "episodes": [
            {"task": t, "variation": 0, "seed": i, "split": "test", "success": s, "steps": 1, "error": None}
            for i, t, s in outcomes]}

    one = _record("tiny", "one", 0, [("a", True), ("a", False), ("b", False), ("b", False)])
    one["also"] = {"eval-c-mo_color": perturbed("mo_color", [(0, "a", False), (2, "b", False)]),
                   "eval-c-distractor": perturbed("distractor", [(0, "a", True), (2, "b", False)])}
    two = _record("tiny", "two", 0, [("a", True), ("a", True), ("b", True), ("b", False)])
    two["also"] = {"eval-c-mo_color": perturbed("mo_color", [(0, "a", True), (2, "b", True)]),
                   "eval-c-distractor": perturbed("distractor", [(0, "a", True), (2, "b", False)])}
    recs = {("one", 0): one, ("two", 0): two}
    text = study_tables(st, recs)
    table = text[text.index("COLOSSEUM"):]
    assert "| row | no perturbation | distractor | mo_color | mean over factors |" in table
    assert "| one | 50.0 (1) | 50.0 (1) | 0.0 (1) | 25.0 (1) |" in table
    assert "| two | 100.0 (1) | 50.0 (1) | 100.0 (1) | 75.0 (1) |" in table
    assert "difference of means +50.0 points; not tested: the fixed sequence stops at the first contrast (p = 1.000)" in table
    # a record written before parts named their factor: the stage's own setting in the record says it
    for rec in recs.values():
        for name, part in rec["also"].items():
            rec["settings"][name] = {"command": ["eval"], "args": [], "options": {"perturb": part.pop("perturb")}}
    assert study_tables(st, recs) == text
    assert plot_colosseum(st, recs, tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert plot_colosseum(st, {k: {**v, "also": {}} for k, v in recs.items()}, tmp_path / "n.png") is None
