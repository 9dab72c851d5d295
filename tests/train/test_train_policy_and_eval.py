"""train policy and eval: action targets and their decoding, the policy trains, resumes exactly,
starts from a pretrained encoder; the closed-loop harness succeeds with the experts' actions."""

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from mvpdata import contract
from mvpdata.cli import main
from mvpdata.configs.stages import DemoParams, EvalParams, PointParams, ViewParams
from mvpdata.configs.train import MaeConfig, MaeParams, PolicyParams, TrainConfig, rvt_train_config
from mvpdata.core.manifest import read_manifest
from mvpdata.models.language import hashed_embeddings
from mvpdata.ops import actions
from mvpdata.policies.rvt.files import build_policy, load_encoder, load_policy
from mvpdata.policies.rvt.inputs import collate, prepare_batch
from mvpdata.sim.rollout import EpisodeOutcome
from mvpdata.stages.build_points import build_points
from mvpdata.stages.collect_demos import collect_demos
from mvpdata.stages.eval import evaluate, success_table
from mvpdata.stages.render_views import render_views_stage
from mvpdata.store.demos import open_demos
from mvpdata.train.mae import train_mae
from mvpdata.train.policy import train_policy

S = 44
SMALL = PolicyParams(arch="small", image_size=S)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("d") / "demos.zarr"
    collect_demos(["close_jar"], out, params=DemoParams(episodes=2, image_size=64, camera_every=20), progress=False)
    return out


def test_projection_follows_the_contract():
    rng = np.random.default_rng(0)
    pts = contract.cube_to_world(rng.uniform(-0.9, 0.9, size=(6, 3)))
    pix = actions.project(pts, image_size=S)
    for v, name in enumerate(contract.VIEWS):
        col, row, _ = contract.cube_to_pixel(contract.world_to_cube(pts), name, S)
        assert np.allclose(pix[:, v, 0], col) and np.allclose(pix[:, v, 1], row)


def test_instruction_embeddings_are_stable_and_fill_rvts_slot():
    e = hashed_embeddings(["Close the red jar", "close the RED jar!", "close the blue jar"])
    assert e.shape == (3, 77, 512) and torch.equal(e[0], e[1]) and not torch.equal(e[0], e[2])
    assert torch.allclose(e[0, :4].norm(dim=-1), torch.ones(4)) and (e[0, 4:] == 0).all()
    assert torch.equal(e[0, :2], e[2, :2])  # the same word, the same vector wherever it stands


def test_context_embeddings_put_the_sentence_at_every_token_and_keep_the_order():
    from mvpdata.models.language import context_embeddings, text_encoder

    red, blue = context_embeddings(["close the red jar", "close the blue jar"])
    assert red.shape == (77, 512) and torch.allclose(red.norm(dim=-1), torch.ones(77))
    assert not torch.allclose(red[10], blue[10])  # a padding position knows the colour
    assert torch.equal(red[10], red[76])  # every position after the words holds the sentence
    rb, br = context_embeddings(["push the red, then the blue button", "push the blue, then the red button"])
    assert (rb[20] - br[20]).abs().max() > 0.05  # the same words in another order differ
    assert text_encoder("context") is context_embeddings and torch.equal(context_embeddings(["a b"]),
                                                                         context_embeddings(["A, b!"]))


@pytest.mark.heavy
def test_a_policy_trains_and_its_heatmap_finds_the_target(demos, tmp_path):
    out = tmp_path / "pol"
    # 150 steps at 1e-3 (was 300 at 5e-4, half the suite's slowest test): loss at 0.24 of its start,
    # heatmap error 6 cm on a 2-core AMD EPYC, against the 0.7 and 15 cm asked below
    cfg = rvt_train_config(steps=150, batch_size=4, lr=1e-3, min_lr=1e-5, warmup=20, ckpt_every=75, log_every=10, seed=1)
    p = PolicyParams(arch="small", image_size=S, augment=False, img_aug=0.0)
    man = train_policy(demos, out, params=p, train=cfg, workers=0, progress=False)
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert rows[-1]["loss"] < 0.7 * rows[0]["loss"]
    # every row holds the loss's terms too (their means over its steps), which add up to it
    assert all(set(r["terms"]) == {"trans", "rot_x", "rot_y", "rot_z", "grip", "collide"} for r in rows)
    assert all(abs(sum(r["terms"].values()) - r["loss"]) < 1e-3 * r["loss"] for r in rows)
    assert rows[-1]["terms"]["trans"] < rows[0]["terms"]["trans"]
    # on its training samples the decoded heatmaps land near the keyframe positions (a point drawn
    # at random in the 1 m workspace is about 0.5 m off)
    model, info = load_policy(out)
    ds = open_demos(demos)
    errors = []
    for i in range(0, len(ds), 4):
        img, prop, lang, act = prepare_batch(collate([ds[i]]), 0, 0, p, "cpu", training=False)
        with torch.no_grad():
            heat = model(img, prop, lang)["trans"][0]
        errors.append(np.linalg.norm(actions.heatmaps_to_point(heat).numpy() - act[0, :3].numpy()))
    assert np.mean(errors) < 0.15
    for name in ("policy.pt", "curve.png", "heatmaps.png", "manifest.json"):
        assert (out / name).stat().st_size > 0
    assert info["tasks"] == ["close_jar"] and info["image_size"] == S
    assert man["summary"]["samples"] > 0 and set(man["summary"]["final_terms"]) >= {"rot_x", "rot_y", "rot_z"}


def test_a_stopped_policy_run_resumes_to_the_uninterrupted_weights(demos, tmp_path):
    cfg = rvt_train_config(steps=6, batch_size=2, warmup=2, ckpt_every=2, log_every=2, seed=2)
    kw = dict(params=SMALL, train=cfg, progress=False, snapshots=(2, 3))
    train_policy(demos, tmp_path / "a", workers=0, **kw)
    assert train_policy(demos, tmp_path / "b", workers=2, stop_after=3, **kw) is None
    train_policy(demos, tmp_path / "b", workers=2, **kw)
    outs = read_manifest(tmp_path / "a")["outputs"]
    assert outs == read_manifest(tmp_path / "b")["outputs"]  # snapshots included: policy-2.pt, policy-3.pt
    assert set(outs) == {"policy.pt", "policy-2.pt", "policy-3.pt"}
    snap, info = load_policy(tmp_path / "a" / "policy-3.pt")
    assert info["steps"] == 3
    with pytest.raises(Exception, match="snapshots"):
        train_policy(demos, tmp_path / "c", params=SMALL, train=cfg, progress=False, snapshots=(6,))


def test_a_policy_starts_from_a_pretrained_encoder_or_an_rvt_checkpoint(demos, tmp_path):
    from mvpdata.stages.export_rvt import export_rvt

    pts = tmp_path / "p.zarr"
    build_points("builtin:pybullet", pts, params=PointParams(points=2000), uids=["duck", "mug"], progress=False)
    render_views_stage(pts, tmp_path / "v.zarr", params=ViewParams(image_size=S, renders=2), progress=False)
    train_mae(tmp_path / "v.zarr", tmp_path / "mae", params=MaeParams(mae=MaeConfig(decoder_dim=32, decoder_heads=4, decoder_depth=1)),
              train=TrainConfig(steps=2, batch_size=2, warmup=1), workers=0, progress=False)
    enc = load_encoder(tmp_path / "mae")
    pol = build_policy(enc.cfg, enc.state_dict(), pretrained_proprio=True)
    scratch = build_policy(enc.cfg)
    state, fresh = pol.state_dict(), scratch.state_dict()
    assert all(torch.equal(state[k], v) for k, v in enc.state_dict().items())
    assert not all(torch.equal(fresh[k], v) for k, v in enc.state_dict().items())
    # the rest (the action decoder) is the fresh network's
    assert all(torch.equal(state[k], fresh[k]) for k in state if k not in enc.state_dict())
    # by default, every encoder weight but fc_bef_attn's proprio-half columns, which are the
    # scratch network's (the same seed draws them)
    half = build_policy(enc.cfg, enc.state_dict()).state_dict()
    im, key = enc.cfg.im_channels, "fc_bef_attn.linear.weight"
    assert torch.equal(half[key][:, im:], fresh[key][:, im:])
    assert not torch.equal(half[key][:, im:], state[key][:, im:])
    assert torch.equal(half[key][:, :im], state[key][:, :im])
    assert all(torch.equal(half[k], state[k]) for k in state if k != key)
    with pytest.raises(ValueError, match="encoder_state"):
        build_policy(enc.cfg, pretrained_proprio=True)
    with pytest.raises(Exception, match="--pretrained-proprio applies to a pretrained encoder"):
        train_policy(demos, tmp_path / "y", params=SMALL, pretrained_proprio=True)
    # the size of the views must match the encoder's
    with pytest.raises(Exception, match="takes 44 px views, not 66"):
        train_policy(demos, tmp_path / "x", encoder=tmp_path / "mae", params=PolicyParams(arch="small", image_size=66))
    # a whole network from an RVT checkpoint, trained on from there
    cfg = rvt_train_config(steps=2, batch_size=2, warmup=1, ckpt_every=2)
    train_policy(demos, tmp_path / "pol", params=SMALL, train=cfg, workers=0, progress=False)
    export_rvt(tmp_path / "pol", tmp_path / "rvt.pth")
    man = train_policy(demos, tmp_path / "again", init_rvt=tmp_path / "rvt.pth", params=SMALL,
                       train=rvt_train_config(steps=1, batch_size=2, warmup=1, lr=1e-12, min_lr=0.0), workers=0,
                       progress=False)
    before, _ = load_policy(tmp_path / "pol")
    after, _ = load_policy(tmp_path / "again")
    assert man["identity"]["start"]["init_rvt"]
    assert all(torch.allclose(before.state_dict()[k], v, atol=1e-6) for k, v in after.state_dict().items())
    # --encoder-lr-scale: the pretrained encoder learns at a fraction of the rate, the rest at the full rate
    gentle = rvt_train_config(steps=2, batch_size=2, warmup=1, ckpt_every=2, lr=1e-2, pretrained_lr_scale=1e-9)
    man = train_policy(demos, tmp_path / "gentle", encoder=tmp_path / "mae", params=SMALL, train=gentle, workers=0,
                       progress=False)
    assert man["identity"]["train"]["pretrained_lr_scale"] == 1e-9
    tuned, _ = load_policy(tmp_path / "gentle")
    tuned = tuned.state_dict()
    assert man["identity"]["fresh_proprio"] is True
    assert all(torch.allclose(tuned[k], half[k], atol=1e-6) for k in enc.state_dict())
    moved = [k for k in state if k not in enc.state_dict() and not torch.allclose(tuned[k], state[k], atol=1e-4)]
    assert any(k.startswith("feat_fc.") for k in moved) and any(k.startswith("up0.") for k in moved)
    with pytest.raises(Exception, match="encoder-lr-scale applies to pretrained weights"):
        train_policy(demos, tmp_path / "y", params=SMALL, train=gentle, workers=0, progress=False)
    assert not (tmp_path / "y").exists()


def test_the_harness_succeeds_with_the_experts_actions_and_resumes(tmp_path, monkeypatch):
    import mvpdata.stages.eval as ev

    real, calls = ev.closed_loop, []

    def killed_after_two(*a, **k):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(a)
        return real(*a, **k)

    monkeypatch.setattr(ev, "closed_loop", killed_after_two)
    kw = dict(tasks=["close_jar", "push_buttons"], params=EvalParams(episodes=2), expert=True, progress=False)
    with pytest.raises(KeyboardInterrupt):
        evaluate(None, tmp_path / "ev", **kw)
    from mvpdata.core.outputs import CLOCK_FILE

    kept = json.loads((tmp_path / "ev" / CLOCK_FILE).read_text())["kept_s"]  # up to the second kept episode
    calls.clear()
    monkeypatch.setattr(ev, "closed_loop", lambda *a, **k: (calls.append(a), real(*a, **k))[1])
    man = evaluate(None, tmp_path / "ev", **kw)
    assert len(calls) == 2  # the two episodes finished before the "kill" were not run again
    assert kept > 0 and man["earlier_seconds"] == kept  # and the time they took is counted
    table = man["summary"]["table"]
    assert table["close_jar"]["success_rate"] == 100.0 and table["push_buttons"]["success_rate"] == 100.0
    assert (tmp_path / "ev" / "success.png").stat().st_size > 0
    seeds = [e["seed"] for e in json.loads((tmp_path / "ev" / "results.json").read_text())["episodes"]]
    assert len(set(seeds)) == 4
    # a finished evaluation is left as it is; other settings are refused
    calls.clear()
    assert evaluate(None, tmp_path / "ev", **kw) == man and not calls
    with pytest.raises(Exception, match="other settings"):
        evaluate(None, tmp_path / "ev", **{**kw, "params": EvalParams(episodes=3)})


def test_an_evaluation_gives_the_same_results_for_any_number_of_workers(demos, tmp_path):
    """Episodes in two processes (a trained policy loaded in each) give results.json byte for
    byte as one process does, and the resume log holds every episode once."""
    pol = tmp_path / "pol"
    train_policy(demos, pol, params=SMALL, train=rvt_train_config(steps=2, batch_size=2, warmup=1, ckpt_every=2,
                                                                   log_every=1), workers=0, progress=False)
    kw = dict(tasks=["close_jar", "push_buttons"], params=EvalParams(episodes=1, max_steps=2), progress=False)
    evaluate(pol, tmp_path / "one", **kw)
    evaluate(pol, tmp_path / "two", workers=2, **kw)
    assert (tmp_path / "one" / "results.json").read_bytes() == (tmp_path / "two" / "results.json").read_bytes()
    assert len((tmp_path / "two" / "results.jsonl").read_text().splitlines()) == 2


def test_a_saved_rollout_holds_what_the_policy_saw_and_said_the_same_bytes_for_any_batch(demos, tmp_path):
    """eval --save-frames keeps each saved episode's record (frames/<task>-<seed>.npz): every camera
    at each step and the end, the actions as executed, and the policy's five virtual views and
    heatmaps at each step; the same bytes whether the episodes were acted one at a time or in a
    lockstep batch (the heatmaps come from a forward of the row alone)."""
    pol = tmp_path / "pol"
    train_policy(demos, pol, params=SMALL, train=rvt_train_config(steps=2, batch_size=2, warmup=1, ckpt_every=2,
                                                                   log_every=1), workers=0, progress=False)
    kw = dict(tasks=["close_jar", "open_drawer"], params=EvalParams(episodes=2, max_steps=3), save_frames=2, progress=False)
    evaluate(pol, tmp_path / "one", **kw)
    man = evaluate(pol, tmp_path / "two", batch=2, **kw)
    records = sorted((tmp_path / "one" / "frames").glob("*.npz"))
    assert len(records) == 4 and all(f"frames/{r.name}" in man["outputs"] for r in records)
    for r in records:
        assert r.read_bytes() == (tmp_path / "two" / "frames" / r.name).read_bytes(), r.name
    eps = {f"{e['task']}-{e['seed']}": e for e in json.loads((tmp_path / "one" / "results.json").read_text())["episodes"]}
    with np.load(records[0]) as z:
        e = eps[records[0].stem]
        a = len(e["actions"])
        assert z["rgb"].shape[:2] == (a + 1, 4) and z["rgb"].dtype == np.uint8 and z["gripper"].shape == (a + 1, 3)
        assert z["depth"].shape == z["rgb"].shape[:4] and z["depth"].dtype == np.float16
        assert 0.1 < float(np.median(z["depth"])) < contract.CAMERA_FAR  # metres: the scene, not zeros
        assert np.allclose(z["actions"], np.array(e["actions"]), atol=1e-4)
        assert z["views"].shape == (a, 5, 3, S, S) and z["heatmaps"].shape == (a, 5, S, S)
        assert np.allclose(z["heatmaps"].astype(np.float32).sum(axis=(2, 3)), 1, atol=1e-2)  # a softmax per view
        meta = json.loads(bytes(z["meta"]))
        assert meta["instruction"] and meta["task"] == e["task"] and meta["success"] == e["success"]
        assert meta["actor"] == "policy" and meta["perturb"] is None


def test_the_experts_actions_survive_the_policys_action_representation(tmp_path):
    kw = dict(tasks=["close_jar"], expert=True, progress=False)
    raw = evaluate(None, tmp_path / "expert", params=EvalParams(episodes=2), **kw)
    man = evaluate(None, tmp_path / "oracle", params=EvalParams(episodes=2, oracle_size=220), **kw)
    assert man["summary"]["table"]["close_jar"]["success_rate"] == 100.0
    assert man["identity"]["oracle_size"] == 220 and "oracle_size" not in raw["identity"]
    eps = [json.loads((tmp_path / d / "results.json").read_text())["episodes"] for d in ("expert", "oracle")]
    for e_raw, e_or in zip(*eps):
        assert e_raw["seed"] == e_or["seed"] and e_raw["steps"] == e_or["steps"]
        a, b = np.array(e_raw["actions"]), np.array(e_or["actions"])
        # decoded positions: within a lattice cell of the expert's (1 m / 220 cells, so 4.5 mm)
        err = np.linalg.norm(a[:, :3] - b[:, :3], axis=1)
        assert err.max() < 0.005 and err.max() > 0  # quantised, not passed through untouched
        ang = (Rotation.from_quat(a[:, 3:7]).inv() * Rotation.from_quat(b[:, 3:7])).magnitude()
        assert np.degrees(ang).max() < 5.0
        assert np.array_equal(a[:, 7:], b[:, 7:])
    with pytest.raises(ValueError, match="expert"):
        evaluate(None, tmp_path / "x", tasks=["close_jar"], params=EvalParams(episodes=1, oracle_size=220), progress=False)


def test_eval_can_replay_the_episodes_of_a_demos_store(demos, tmp_path):
    stored = [(e["task"], e["variation"], e["seed"]) for e in open_demos(demos).episodes]
    man = evaluate(None, tmp_path / "ev", tasks=[], params=EvalParams(episodes=5), expert=True, episodes_of=demos, progress=False)
    ran = [(e["task"], e["variation"], e["seed"]) for e in json.loads((tmp_path / "ev" / "results.json").read_text())["episodes"]]
    assert ran == stored and man["summary"]["table"]["close_jar"]["success_rate"] == 100.0
    assert man["identity"]["episodes_of"] == [list(k) for k in stored]
    one = evaluate(None, tmp_path / "one", tasks=["close_jar"], params=EvalParams(episodes=1), expert=True, episodes_of=demos, progress=False)
    assert one["summary"]["table"]["close_jar"]["episodes"] == 1
    with pytest.raises(ValueError, match="no episodes of push_buttons"):
        evaluate(None, tmp_path / "x", tasks=["push_buttons"], params=EvalParams(episodes=1), expert=True, episodes_of=demos, progress=False)


def test_a_trained_policy_acts_in_the_simulator(demos, tmp_path):
    cfg = rvt_train_config(steps=2, batch_size=2, warmup=1)
    train_policy(demos, tmp_path / "pol", params=SMALL, train=cfg, workers=0, progress=False)
    r = CliRunner().invoke(main, ["eval", "--policy", str(tmp_path / "pol"), "--tasks", "close_jar", "--episodes", "1",
                                  "--max-steps", "2", "--out", str(tmp_path / "ev"), "--quiet"])
    assert r.exit_code == 0, r.output
    ep = json.loads((tmp_path / "ev" / "results.json").read_text())["episodes"][0]
    assert 1 <= ep["steps"] <= 2 and len(ep["actions"]) == ep["steps"] and len(ep["actions"][0]) == 9
    r = CliRunner().invoke(main, ["eval", "--tasks", "close_jar", "--out", str(tmp_path / "e2")])
    assert r.exit_code == 1 and "give --policy or --expert" in r.output


def test_success_table_averages_over_tasks():
    outs = [EpisodeOutcome("a", 0, 1, True, 3), EpisodeOutcome("a", 0, 2, False, 25), EpisodeOutcome("b", 0, 3, True, 2)]
    t = success_table(outs)
    assert t["a"]["success_rate"] == 50.0 and t["b"]["success_rate"] == 100.0 and t["mean"]["success_rate"] == 75.0


def test_the_harness_evaluates_under_a_colosseum_perturbation(tmp_path):
    man = evaluate(None, tmp_path / "ev", tasks=["close_jar"], params=EvalParams(episodes=1, perturb="table_color"), expert=True,
                   save_frames=1, progress=False)
    assert man["summary"]["table"]["close_jar"]["success_rate"] == 100.0
    assert man["identity"]["perturb"] == "table_color"
    # the kept rollout says which factor it ran under, and that an expert acted (no views, no heatmaps)
    with np.load(next((tmp_path / "ev" / "frames").glob("*.npz"))) as z:
        meta = json.loads(bytes(z["meta"]))
        assert meta["perturb"] == "table_color" and meta["actor"] == "expert" and meta["success"] is True
        assert "heatmaps" not in z.files and z["rgb"].shape[0] == meta["steps"] + 1


def test_a_no_time_policy_never_sees_the_keyframe_index(demos, tmp_path, monkeypatch):
    """--no-time: the proprioception's time reaches the network as 0 in training, in the saved
    policy's eval and in its identity; the default feeds it (and the network reads it)."""
    from mvpdata.policies.rvt.actor import PolicyActor
    from mvpdata.policies.rvt.files import policy_params

    ds = open_demos(demos)
    later = [i for i in range(len(ds)) if ds.sample_info(i)["step"] > 0]
    batch = collate([ds[i] for i in [0, *later[:2]]])
    assert len(set(batch["proprio"][:, contract.PROPRIO_TIME].tolist())) > 1  # different keyframes, times
    _, prop, _, _ = prepare_batch(batch, 0, 0, PolicyParams(arch="small", image_size=S, time_input=False), "cpu",
                                  training=False)
    assert torch.all(prop[:, contract.PROPRIO_TIME] == 0)
    assert torch.equal(prop[:, :3], batch["proprio"][:, :3])
    img, own, lang, _ = prepare_batch(batch, 0, 0, SMALL, "cpu", training=False)
    assert torch.equal(own, batch["proprio"])

    r = CliRunner().invoke(main, ["train", "policy", "--demos", str(demos), "--out", str(tmp_path / "pol"), "--arch", "small",
                                  "--image-size", str(S), "--steps", "2", "--batch-size", "2", "--warmup", "1",
                                  "--workers", "0", "--no-time", "--quiet"])
    assert r.exit_code == 0, r.output
    model, info = load_policy(tmp_path / "pol")
    assert info["time_input"] is False and policy_params(info).time_input is False
    assert read_manifest(tmp_path / "pol")["identity"]["time_input"] is False
    moved = own.clone()
    moved[:, contract.PROPRIO_TIME] = -own[:, contract.PROPRIO_TIME]
    with torch.no_grad():  # the network does read the time input when it is given
        assert not torch.allclose(model(img, own, lang)["feat"], model(img, moved, lang)["feat"])

    seen = []

    class Recording(torch.nn.Module):
        def __init__(self, inner):
            super().__init__()
            self.inner = inner

        def forward(self, img, prop, lang):
            seen.append(prop.clone())
            return self.inner(img, prop, lang)

    it = ds[later[0]]
    obs = {"rgb": it["rgb"].numpy(), "points": it["points"].numpy(), "depth": it["depth"].numpy(),
           "proprio": it["proprio"].numpy(), "instruction": it["instruction"]}
    assert obs["proprio"][contract.PROPRIO_TIME] != 0
    for flag in (info["time_input"], True):
        PolicyActor(Recording(model), S, time_input=flag)(obs, 0)
    assert seen[0][0, contract.PROPRIO_TIME] == 0 and torch.equal(seen[0][0, :3], it["proprio"][:3])
    assert torch.equal(seen[1][0], it["proprio"])

    import mvpdata.stages.eval as ev

    made = []

    class Noted(PolicyActor):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            made.append(self.time_input)

    monkeypatch.setattr(ev, "PolicyActor", Noted)
    evaluate(tmp_path / "pol", tmp_path / "ev", tasks=["close_jar"], params=EvalParams(episodes=1, max_steps=1), progress=False)
    assert made == [False]  # eval takes the policy's own setting


def test_the_translation_augmentation_can_leave_an_axis_alone(demos, tmp_path):
    ds = open_demos(demos)
    batch = collate([ds[i] for i in range(4)])
    xy_only = PolicyParams(arch="small", image_size=S, aug_translation=(0.125, 0.125, 0.0), aug_yaw=0.0)
    _, _, _, acts = prepare_batch(batch, 0, 0, xy_only, "cpu")
    assert torch.equal(acts[:, 2], batch["action"][:, 2].float()) and not torch.equal(acts[:, :2], batch["action"][:, :2])
    args = ["train", "policy", "--demos", str(demos), "--arch", "small", "--image-size", str(S), "--steps", "2",
            "--batch-size", "2", "--warmup", "1", "--workers", "0", "--quiet"]
    r = CliRunner().invoke(main, args + ["--out", str(tmp_path / "pol"), "--aug-translation", "0.125,0.125,0"])
    assert r.exit_code == 0, r.output
    assert read_manifest(tmp_path / "pol")["identity"]["aug_translation"] == [0.125, 0.125, 0.0]
    r = CliRunner().invoke(main, args + ["--out", str(tmp_path / "bad"), "--aug-translation", "0.1,0.1"])
    assert r.exit_code == 2 and "--aug-translation" in r.output and "three" in r.output


def test_lexicon_embeddings_make_colour_words_as_alike_as_their_colours():
    from mvpdata.models.language import context_embeddings, lexicon_embeddings, text_encoder

    words = ["red", "maroon", "blue", "silver", "gray"]
    lex = lexicon_embeddings([f"close the {w} jar" for w in words])[:, 2]  # the colour word's token
    ctx = context_embeddings([f"close the {w} jar" for w in words])[:, 2]
    sim = lex @ lex.T
    assert lex.shape == (5, 512) and torch.allclose(lex.norm(dim=-1), torch.ones(5))
    # red is nearer maroon than blue, silver nearer gray than red; the context words are not
    assert sim[0, 1] > sim[0, 2] + 0.3 and sim[3, 4] > sim[3, 0] + 0.3
    assert abs(float(ctx[0] @ ctx[1]) - float(ctx[0] @ ctx[2])) < 0.1 and abs(float(ctx[3] @ ctx[4]) - float(ctx[3] @ ctx[0])) < 0.2
    # words that name no colour are the context encoder's
    assert torch.equal(lexicon_embeddings(["open the middle drawer"]), context_embeddings(["open the middle drawer"]))
    assert text_encoder("lexicon") is lexicon_embeddings


def test_a_swapped_instruction_names_another_target_and_the_episode_is_judged_by_its_own(tmp_path):
    from mvpdata.sim.episode import episode_seed
    from mvpdata.sim.plan import swapped_variation, variation_instruction
    from mvpdata.sim.rollout import ExpertActor, closed_loop
    from mvpdata.sim.tasks import TASKS, get_task

    for name in sorted(TASKS):
        n = get_task(name).n_variations
        seed = episode_seed(0, "val", name, 0, 0, 0)
        own, other = variation_instruction(name, seed, 0), variation_instruction(name, seed, swapped_variation(0, n))
        assert other != own, name
        if name in ("close_jar", "stack_blocks", "light_bulb_in", "stack_cups", "reach_and_drag"):
            colours = [set(t.split()) & set(contract.COLOUR_NAMES) for t in (own, other)]
            assert colours[0] and colours[1] and not colours[0] & colours[1], (name, own, other)
    # every one of push_buttons' 50 variations starts at maroon (RLBench's ordered triples of its
    # list): the swap names another sequence after it
    assert variation_instruction("push_buttons", 1, swapped_variation(1, 50)).count("then") == 2

    class Listening(ExpertActor):
        heard: list = []

        def __call__(self, obs, step):
            self.heard.append(obs["instruction"])
            return super().__call__(obs, step)

    actor = Listening()
    seed = episode_seed(0, "val", "close_jar", 0, 0, 0)
    told = variation_instruction("close_jar", seed, 10)
    o = closed_loop("close_jar", seed, 0, actor, on_setup=actor.on_setup, instruction=told)
    assert set(actor.heard) == {told} and o.success  # told another jar; the expert, deaf, closes its own
    kw = dict(tasks=["slide_block_to_color_target"], expert=True, progress=False)
    # the words do not move the expert (above), so an expert evaluation told another instruction
    # measures nothing new: refused, as --time zero is
    with pytest.raises(ValueError, match="the experts read none"):
        evaluate(None, tmp_path / "swapped", params=EvalParams(episodes=1, instruction="swapped"), **kw)
    with pytest.raises(ValueError, match="instruction"):
        evaluate(None, tmp_path / "x", params=EvalParams(instruction="shuffled"), **kw)


def test_eval_refuses_a_damaged_store_to_replay_and_settings_the_experts_ignore(demos, tmp_path):
    """--episodes-of replays the store's episodes: a store changed since its manifest (a chunk
    deleted) is refused before any episode runs; --instruction swapped is refused with --expert
    as --time zero is (the experts read neither); through the real CLI, one line, exit 1."""
    import shutil

    from cli_helpers import tree

    bad = tmp_path / "bad.zarr"
    shutil.copytree(demos, bad)
    chunk = next(p for p in sorted((bad / "action").rglob("*")) if p.is_file() and p.name != "zarr.json")
    chunk.unlink()
    before = tree(tmp_path)
    r = CliRunner().invoke(main, ["eval", "--expert", "--episodes-of", str(bad), "--out", str(tmp_path / "ev"), "--quiet"])
    assert r.exit_code == 1 and "bad.zarr" in r.output and "Traceback" not in r.output, r.output
    assert len(r.output.strip().splitlines()) == 1 and tree(tmp_path) == before
    r = CliRunner().invoke(main, ["eval", "--expert", "--tasks", "close_jar", "--instruction", "swapped",
                                  "--out", str(tmp_path / "ev"), "--quiet"])
    assert r.exit_code == 1 and "the experts read none" in r.output, r.output


def test_a_demos_store_whose_episode_record_is_not_an_object_is_refused_by_name(demos, tmp_path):
    import shutil

    import zarr

    from mvpdata.store.common import read_strings, write_strings

    bad = tmp_path / "list.zarr"
    shutil.copytree(demos, bad)
    root = zarr.open_group(str(bad), mode="r+")
    metas = read_strings(root["episodes"])
    write_strings(root, "episodes", ["[1, 2]"] + metas[1:])
    with pytest.raises(ValueError, match=r"list.zarr: episode 0's record must be a JSON object, not list"):
        open_demos(bad)
