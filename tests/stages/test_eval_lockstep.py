"""eval --batch: episodes in lockstep with one forward for all give, for a given batch, the same
results.json whatever runs beside them, the number of workers or a resumption."""

import json

import numpy as np
import pytest
import torch

from mvpdata.configs.models import arch_config
from mvpdata.configs.stages import DemoParams, EvalParams
from mvpdata.configs.train import PolicyParams, rvt_train_config
from mvpdata.policies.rvt.actor import PolicyActor
from mvpdata.policies.rvt.files import build_policy
from mvpdata.sim.rollout import LiveEpisode
from mvpdata.stages.collect_demos import collect_demos
from mvpdata.stages.eval import evaluate
from mvpdata.train.policy import train_policy

S = 44


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    root = tmp_path_factory.mktemp("lockstep")
    collect_demos(["close_jar"], root / "demos.zarr", params=DemoParams(episodes=2, image_size=64, camera_every=20),
                  progress=False)
    train_policy(root / "demos.zarr", root / "pol", params=PolicyParams(arch="small", image_size=S),
                 train=rvt_train_config(steps=2, batch_size=2, warmup=1, ckpt_every=2, log_every=1), workers=0,
                 progress=False)
    return root / "pol"


def _episodes(folder):
    return json.loads((folder / "results.json").read_text())["episodes"]


def test_a_row_of_a_padded_forward_depends_on_its_own_observation_alone():
    """PolicyActor pads every forward to `rows`: an observation's action is the same bits beside
    any others, at any place, and alone; the CPU kernels differ in the last bits between row
    counts, which is why rows is fixed (and why batch is part of an evaluation's identity)."""
    torch.manual_seed(0)
    model = build_policy(arch_config("small", img_size=S))
    rng = np.random.default_rng(0)

    def obs(i):
        pts = rng.uniform([-0.3, -0.5, 0.6], [0.7, 0.5, 1.6], (4, 16, 16, 3)).astype(np.float32)
        return {"rgb": rng.integers(0, 255, (4, 16, 16, 3), dtype=np.uint8), "points": pts,
                "depth": np.ones((4, 16, 16), np.float32), "proprio": np.array([1, 0.04, 0.04, i / 10], np.float32),
                "instruction": ["open the drawer", "close the jar", "turn the tap"][i % 3]}

    o = [obs(i) for i in range(4)]
    actor = PolicyActor(model, S, rows=4)
    alone = actor.act_batch([o[0]], [0])[0]
    assert alone.shape == (9,)
    assert np.array_equal(actor.act_batch(o[:3], [0, 0, 0])[0], alone)
    assert np.array_equal(actor.act_batch([o[3], o[2], o[0]], [0, 0, 0])[2], alone)
    assert np.array_equal(actor(o[0], 0), alone)
    with pytest.raises(ValueError, match="5 observations for a forward of 4 rows"):
        actor.act_batch(o + o[:1], [0] * 5)


def test_lockstep_results_are_the_same_for_any_workers_neighbours_and_resumption(policy, tmp_path, monkeypatch):
    kw = dict(params=EvalParams(episodes=2, max_steps=3), progress=False)
    two_tasks = ["close_jar", "push_buttons"]
    man = evaluate(policy, tmp_path / "b3", tasks=two_tasks, batch=3, **kw)
    assert man["identity"]["batch"] == 3
    assert "batch" not in evaluate(policy, tmp_path / "b1", tasks=two_tasks, **kw)["identity"]
    evaluate(policy, tmp_path / "b3w2", tasks=two_tasks, batch=3, workers=2, **kw)
    assert (tmp_path / "b3" / "results.json").read_bytes() == (tmp_path / "b3w2" / "results.json").read_bytes()
    # push_buttons' episodes beside close_jar's, or alone: the same actions
    alone = evaluate(policy, tmp_path / "alone", tasks=["push_buttons"], batch=3, **kw)
    assert alone["summary"]["table"]["push_buttons"] == man["summary"]["table"]["push_buttons"]
    assert _episodes(tmp_path / "alone") == [e for e in _episodes(tmp_path / "b3") if e["task"] == "push_buttons"]
    b1 = _episodes(tmp_path / "b1")
    assert [(e["task"], e["seed"]) for e in b1] == [(e["task"], e["seed"]) for e in _episodes(tmp_path / "b3")]
    # killed after two actions have been executed, then resumed: the uninterrupted bytes
    real, acted = LiveEpisode.act, []

    def killed(self, a):
        if len(acted) == 2:
            raise KeyboardInterrupt
        acted.append(1)
        return real(self, a)

    monkeypatch.setattr(LiveEpisode, "act", killed)
    with pytest.raises(KeyboardInterrupt):
        evaluate(policy, tmp_path / "killed", tasks=two_tasks, batch=3, **kw)
    monkeypatch.setattr(LiveEpisode, "act", real)
    evaluate(policy, tmp_path / "killed", tasks=two_tasks, batch=3, **kw)
    assert (tmp_path / "killed" / "results.json").read_bytes() == (tmp_path / "b3" / "results.json").read_bytes()
    with pytest.raises(Exception, match="other settings"):
        evaluate(policy, tmp_path / "b3", tasks=two_tasks, batch=2, **kw)


def test_the_experts_ignore_batch(tmp_path):
    man = evaluate(None, tmp_path / "ev", tasks=["close_jar"], params=EvalParams(episodes=1), expert=True, batch=4,
                   progress=False)
    assert "batch" not in man["identity"] and man["summary"]["table"]["close_jar"]["success_rate"] == 100.0


def test_time_zero_feeds_the_policy_no_time_step_and_is_its_own_evaluation(policy, tmp_path, monkeypatch):
    """eval --time zero (the time-input ablation of the studies) holds the time column at 0 in
    every forward of a policy trained with it; own feeds it; the two are different evaluations."""
    import mvpdata.policies.rvt.actor as actor_mod
    from mvpdata import contract
    from mvpdata.policies.rvt.inputs import model_proprio

    seen: list[float] = []

    def spy(prop, time_input=True):
        out = model_proprio(prop, time_input)
        seen.extend(out[..., contract.PROPRIO_TIME].flatten().tolist())
        return out

    monkeypatch.setattr(actor_mod, "model_proprio", spy)
    params = EvalParams(episodes=1, max_steps=2)
    own = evaluate(policy, tmp_path / "own", tasks=["close_jar"], params=params, progress=False)
    own_times, seen[:] = list(seen), []
    zero = evaluate(policy, tmp_path / "zero", tasks=["close_jar"], params=EvalParams(episodes=1, max_steps=2,
                                                                                       time="zero"), progress=False)
    assert own_times and any(t != 0 for t in own_times)
    assert seen and all(t == 0 for t in seen)
    assert zero["identity"]["time"] == "zero" and "time" not in own["identity"]
    with pytest.raises(ValueError, match="time zero"):
        evaluate(None, tmp_path / "x", tasks=["close_jar"], params=EvalParams(time="zero"), expert=True, progress=False)
    with pytest.raises(ValueError, match="--time"):
        EvalParams(time="half")
