"""The three episode splits: train for demonstrations, val for every choice, test for the final
tables; disjoint seed streams, and eval and collect-demos draw from the one they are told."""

import pytest
from click.testing import CliRunner

from mvpdata import contract
from mvpdata.cli import main
from mvpdata.configs.stages import DemoParams
from mvpdata.sim.episode import episode_seed
from mvpdata.sim.plan import episode_plan
from mvpdata.sim.tasks import TASKS, get_task


def test_the_splits_are_disjoint_over_every_task_and_variation_at_100_episodes():
    assert contract.SPLITS == ("train", "val", "test")
    seeds = {}
    for split in contract.SPLITS:
        attempts = range(DemoParams().max_retries + 1) if split == "train" else range(1)  # collect-demos retries
        seeds[split] = {episode_seed(0, split, t, v, i, a) for t in TASKS for v in range(get_task(t).n_variations)
                        for i in range(100) for a in attempts}
    for a in contract.SPLITS:
        for b in contract.SPLITS:
            if a < b:
                assert not seeds[a] & seeds[b], (a, b)
    n_cells = sum(get_task(t).n_variations for t in TASKS) * 100
    assert len(seeds["val"]) == len(seeds["test"]) == n_cells  # no repeats within a split either


def test_eval_draws_its_episodes_from_the_split_it_is_told():
    val = episode_plan(["open_drawer", "turn_tap"], 4, seed=0, split="val")
    test = episode_plan(["open_drawer", "turn_tap"], 4, seed=0, split="test")
    assert [k[:2] for k in val] == [k[:2] for k in test]  # the same tasks and variations
    assert not {k[2] for k in val} & {k[2] for k in test}
    assert val[0][2] == episode_seed(0, "val", "open_drawer", 0, 0, 0)
    assert episode_plan(["open_drawer"], 4, seed=0) == episode_plan(["open_drawer"], 4, seed=0, split="test")
    with pytest.raises(ValueError, match="split 'train': eval draws from val or test"):
        episode_plan(["open_drawer"], 1, seed=0, split="train")


def test_the_commands_take_the_splits_and_refuse_others(tmp_path):
    with pytest.raises(ValueError, match="--split 'dev': choose train, val, test"):
        DemoParams(split="dev")
    r = CliRunner().invoke(main, ["eval", "--expert", "--tasks", "open_drawer", "--split", "train", "--out", str(tmp_path / "e")])
    assert r.exit_code == 2 and "'train' is not one of 'val', 'test'" in r.output
    r = CliRunner().invoke(main, ["eval", "--expert", "--tasks", "open_drawer", "--episodes", "1", "--max-steps", "1",
                                  "--split", "val", "--out", str(tmp_path / "e"), "--quiet"])
    assert r.exit_code == 0, r.output
    import json

    eps = json.loads((tmp_path / "e" / "results.json").read_text())["episodes"]
    assert eps[0]["split"] == "val" and eps[0]["seed"] == episode_seed(0, "val", "open_drawer", 0, 0, 0)
