"""mvpdata analyze runs (mvpdata/analyze/runs.py): the loss terms and weight changes docs/results.md reports come out right."""

import importlib

import pytest
import torch


@pytest.fixture()
def rs(script):
    return importlib.import_module("mvpdata.analyze.runs")


def test_term_means_average_the_last_steps_only(rs):
    rows = [{"step": s, "loss": float(s), "terms": {"trans": 1.0, "grip": s / 100}} for s in range(20, 1201, 20)]
    rows.append({"step": 1200, "val_loss": 9.0})  # a validation row is not a training row
    m = rs.term_means(rows, last=100)  # steps 1120 .. 1200
    assert m["loss"] == pytest.approx((1120 + 1140 + 1160 + 1180 + 1200) / 5)
    assert m["grip"] == pytest.approx(11.6) and m["trans"] == 1.0 and "rot_z" not in m
    with pytest.raises(ValueError, match="no training rows"):
        rs.term_means([{"step": 1, "val_loss": 1.0}], last=10)


def test_relative_change_splits_columns_and_skips_what_starts_at_zero(rs):
    start = {"w": torch.ones(2, 4), "b": torch.zeros(2), "steps": torch.tensor(3)}
    end = {"w": torch.cat([torch.ones(2, 2), 3 * torch.ones(2, 2)], dim=1), "b": torch.ones(2), "steps": torch.tensor(5)}
    ch = rs.relative_change(start, end, split={"w": 2})
    assert ch == {"w[:, :2]": 0.0, "w[:, 2:]": pytest.approx(2.0)}
    assert rs.relative_change(start, end)["w"] == pytest.approx(2 * 2 / (8 ** 0.5))


def test_a_folder_that_is_no_run_names_itself(rs, tmp_path, analyze):
    with pytest.raises(SystemExit, match="no log.jsonl"):
        analyze("runs", [str(tmp_path)])
