"""mvpdata analyze evals (mvpdata/analyze/evals.py): the tables docs/results.md reports come out right."""

import importlib
import json
from pathlib import Path

import pytest


@pytest.fixture()
def ct(script):
    return importlib.import_module("mvpdata.analyze.evals")


def write_eval(folder: Path, outcomes: dict[str, list[bool]], open_only: set[tuple[str, int]] = frozenset()) -> Path:
    """results.jsonl as eval writes it; the episodes in open_only never close the gripper."""
    folder.mkdir(parents=True)

    def actions(t, i):
        shut = 0.0 if (t, i) not in open_only else 1.0
        return [[0.3, 0.0, 0.9, 0, 0, 0, 1, 1.0, 0.0], [0.3, 0.0, 0.8, 0, 0, 0, 1, shut, 0.0]]

    lines = [json.dumps({"task": t, "seed": i, "success": s, "steps": 5 if s else 25, "actions": actions(t, i)})
             for t, outs in outcomes.items() for i, s in enumerate(outs)]
    (folder / "results.jsonl").write_text("\n".join(lines) + "\n")
    return folder


def test_wilson_interval_matches_known_values(ct):
    lo, hi = ct.wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(27.75, abs=0.01)
    lo, hi = ct.wilson(29, 75)
    assert (round(lo, 1), round(hi, 1)) == (28.5, 50.0)


def test_seeds_of_a_row_are_pooled_and_listed(ct, tmp_path, monkeypatch, capsys, analyze):
    a = write_eval(tmp_path / "eval-a", {"open_drawer": [True] * 3 + [False], "turn_tap": [False] * 4},
                   open_only={("turn_tap", 1), ("turn_tap", 2), ("open_drawer", 0)})  # the last: a success
    b = write_eval(tmp_path / "eval-a-seed1", {"open_drawer": [False] * 4, "turn_tap": [True] + [False] * 3})
    c = write_eval(tmp_path / "eval-c", {"open_drawer": [True] * 2 + [False] * 2, "turn_tap": [False] * 4})
    png = tmp_path / "table.png"
    analyze("evals", [f"a={a},{b}", f"c={c}", "--png", str(png)])
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "| encoder | open_drawer | turn_tap | mean (Wilson 95%) | per seed | gripper never closed | against the first row |"
    row_a = next(line for line in out if line.startswith("| a |"))
    assert "| 3/8 | 1/8 | 4/16 = 25.0%" in row_a and row_a.endswith("| 37.5%, 12.5% | 2 of 12 | - |")
    row_c = next(line for line in out if line.startswith("| c |"))
    assert "| 2/4 | 0/4 | 2/8 = 25.0%" in row_c and row_c.endswith("| 25.0% | 0 of 6 | +0.0 points; paired episodes 0 gained, 1 lost, McNemar p = 1.00 |")
    assert png.stat().st_size > 1000


def test_a_row_against_the_first_is_a_paired_test_and_a_seed_test_not_a_pooled_z_test(ct):
    def run(outcomes):
        return [{"task": "t", "seed": i, "success": s} for i, s in enumerate(outcomes)]

    a = run([True] * 6 + [False] * 4)   # 60%
    b = run([True] * 2 + [False] * 8)   # 20%: episodes 2-5 gained, none lost
    # 4 discordant pairs all one way: exact McNemar 2 / 2**4
    assert ct.versus([a], [b]) == "+40.0 points; paired episodes 4 gained, 0 lost, McNemar p = 0.12"
    assert ct.versus([b], [a]) == "-40.0 points; paired episodes 0 gained, 4 lost, McNemar p = 0.12"
    # two seeds a row: discordant pairs summed over seed i against seed i; the seeds' means tested too
    c = run([True] * 5 + [False] * 5)
    assert ct.versus([a, c], [b, b]) == ("+35.0 points; paired episodes 7 gained, 0 lost, McNemar p = 0.02; "
                                         "seeds p = 0.33")
    # seeds: 3 against 3, all of one row above all of the other: 2 of the 20 splits are as far apart
    assert ct.seed_permutation_p([0.53, 0.44, 0.41], [0.40, 0.37, 0.19]) == pytest.approx(0.1)
    assert ct.seed_permutation_p([0.5, 0.4], [0.4, 0.5]) == pytest.approx(1.0)
    assert "seeds" not in ct.versus([a], [b, b])  # one seed: no seed test


def test_perturbed_change_is_against_the_same_seeds(ct, tmp_path, monkeypatch, capsys, analyze):
    base = write_eval(tmp_path / "eval-x", {"open_drawer": [True, True, False, False, True]})
    write_eval(tmp_path / "eval-x-mo_color", {"open_drawer": [True, False]})  # seeds 0, 1 of the base
    analyze("evals", [f"x={base}", "--perturbed"])
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| x | mo_color"))
    assert "1/2 = 50.0%" in row and "2/2 = 100.0%" in row and row.endswith("-50.0 points | 1, 0 (p = 1.00) |")
    # McNemar, exact: 6 lost and none gained is 2 / 2**6; 6 and 1 is 2 * 8 / 2**7
    assert ct.mcnemar_p(6, 0) == pytest.approx(2 / 64) and ct.mcnemar_p(1, 6) == pytest.approx(16 / 128)
    assert ct.mcnemar_p(0, 0) == 1.0 and ct.mcnemar_p(3, 3) == 1.0
    # a second row, against the first on the same perturbed episodes
    other = write_eval(tmp_path / "eval-y", {"open_drawer": [False, True, False, False, True]})
    write_eval(tmp_path / "eval-y-mo_color", {"open_drawer": [False, True]})
    analyze("evals", [f"x={base}", f"y={other}", "--perturbed"])
    out = capsys.readouterr().out.splitlines()
    assert "| y | none | 0, 1 (p = 1.00) |" in out  # seed 0: x solved it, y did not
    assert "| y | mo_color | 1, 1 (p = 1.00) |" in out and "| y | the factors pooled | 1, 1 (p = 1.00) |" in out


def test_a_folder_without_results_names_itself(ct, tmp_path, monkeypatch, analyze):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit, match="empty: no results.jsonl"):
        analyze("evals", [f"x={tmp_path / 'empty'}"])


def test_a_glob_takes_the_seed_folders_in_seed_order(ct, tmp_path):
    for name in ("eval-x", "eval-x-seed1", "eval-x-seed10", "eval-x-seed2", "eval-x-seed2-mo_color", "eval-y-seed1"):
        write_eval(tmp_path / name, {"open_drawer": [True]})
    got = ct.folders(f"{tmp_path}/eval-x,{tmp_path}/eval-x-seed*")
    assert [d.name for d in got] == ["eval-x", "eval-x-seed1", "eval-x-seed2", "eval-x-seed10"]
    assert [d.name for d in ct.folders(f"{tmp_path}/eval-x-seed1,{tmp_path}/eval-x-seed?")] == ["eval-x-seed1", "eval-x-seed2"]
    with pytest.raises(ValueError, match="eval-z-seed.: matches no folder"):
        ct.folders(f"{tmp_path}/eval-z-seed*")


def test_by_variation_pools_seeds_per_task_and_variation(ct, tmp_path, monkeypatch, capsys, analyze):
    a = write_eval(tmp_path / "eval-a", {"turn_tap": [True, False, True, True]})
    b = write_eval(tmp_path / "eval-a-seed1", {"turn_tap": [False, False, True, False]})
    for folder in (a, b):  # eval's plan: variation i % 2
        eps = [json.loads(line) for line in (folder / "results.jsonl").read_text().splitlines()]
        (folder / "results.jsonl").write_text("".join(json.dumps({**e, "variation": e["seed"] % 2}) + "\n" for e in eps))
    analyze("evals", ["--by-variation", f"a={a},{b}"])
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "| row | turn_tap 0 | turn_tap 1 |" and out[2] == "| a | 3/4 | 1/4 |"
