"""collect-demos end to end on the real simulator: store, reader, determinism, preview."""

import json

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from mvpdata.cli import main
from mvpdata.configs.stages import DemoParams
from mvpdata.core.manifest import read_manifest
from mvpdata.core.verify import verify
from mvpdata.sim.episode import run_episode
from mvpdata.sim.tasks import get_task
from mvpdata.stages.collect_demos import collect_demos
from mvpdata.store import open_demos

SMALL = DemoParams(episodes=3, camera_every=25)


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("d") / "demos.zarr"
    man = collect_demos(["push_buttons"], out, params=SMALL, workers=1, progress=False)
    return out, man


def test_the_expert_solves_push_buttons_and_keyframes_are_found():
    task = get_task("push_buttons")
    for seed, variation in [(1, 0), (2, 4), (3, 8)]:
        res = run_episode(task, seed, variation, render=False)
        assert res.success, res.error
        n_buttons = 1 + variation % 3
        assert res.keyframes[-1] == len(res.frames["joints"]) - 1
        assert len(res.keyframes) >= n_buttons + 1
        assert res.instruction.count("then") == n_buttons - 1


def test_store_and_reader(demos):
    out, man = demos
    assert man["summary"]["ok"] == 3 and man["summary"]["failed"] == 0
    assert verify(out) == []
    ds = open_demos(out)
    assert len(ds) > 0
    item = ds[0]
    assert item["rgb"].shape == (4, 128, 128, 3) and item["rgb"].dtype == torch.uint8
    assert item["points"].shape == (4, 128, 128, 3) and item["proprio"].shape == (4,) and item["action"].shape == (9,)
    assert item["task"] == "push_buttons" and item["instruction"].startswith("push the")
    # the action is a keyframe's gripper pose: a unit quaternion, a position above the table
    assert abs(torch.linalg.norm(item["action"][3:7]) - 1) < 1e-4 and item["action"][2] > 0.75
    assert item["proprio"][3] == 1.0  # time at the first keyframe step
    import zarr

    root = zarr.open_group(str(out), mode="r")
    metas = [json.loads(m) for m in root["episodes"][:]]
    assert [m["seed"] for m in metas] == [it["seed"] for it in man["items"]]
    assert root.attrs["cameras"] == ["front", "left_shoulder", "right_shoulder", "wrist"]
    assert set(root.attrs["stats"]) >= {"joints", "gripper_pos", "action"}


def test_same_bytes_for_any_worker_count(demos, tmp_path):
    out, man = demos
    collect_demos(["push_buttons"], tmp_path / "w2.zarr", params=SMALL, workers=2, progress=False)
    ref = {k: v["sha256"] for k, v in man["outputs"].items()}
    assert {k: v["sha256"] for k, v in read_manifest(tmp_path / "w2.zarr")["outputs"].items()} == ref


def test_cli_and_preview(demos, tmp_path):
    out, _ = demos
    res = CliRunner().invoke(main, ["preview", str(out), "--episode", "1", "--out", str(tmp_path / "ep.png")])
    assert res.exit_code == 0, res.output
    from PIL import Image

    assert Image.open(tmp_path / "ep.png").size[0] > 4 * 128
    res = CliRunner().invoke(main, ["preview", str(out), "--episode", "0", "--out", str(tmp_path / "e0.png"),
                                    "--gif", str(tmp_path / "e0.gif")])
    assert res.exit_code == 0, res.output
    gif = Image.open(tmp_path / "e0.gif")
    import zarr

    n_cam = int(zarr.open_group(str(out), mode="r")["cam_ends"][0])
    assert gif.n_frames == n_cam and gif.size[0] == 4 * 128
    res = CliRunner().invoke(main, ["collect-demos", "--tasks", "no_such_task", "--out", str(tmp_path / "x.zarr")])
    assert res.exit_code == 1 and "unknown task" in res.output


def test_the_expert_stacks_blocks():
    task = get_task("stack_blocks")
    for seed, variation in [(5, 0), (6, 1), (7, 2)]:  # 2, 3 and 4 blocks
        res = run_episode(task, seed, variation, render=False)
        assert res.success, (res.instruction, res.error)
        closes = int(np.sum(np.diff(res.frames["gripper_open"].astype(int)) < 0))
        assert closes == 2 + variation  # one grasp per block stacked


def test_build_scenes_from_demos(demos, tmp_path):
    out, man = demos
    res = CliRunner().invoke(main, ["build-scenes", "--demos", str(out), "--out", str(tmp_path / "s.zarr"),
                                    "--points", "4000", "--quiet"])
    assert res.exit_code == 0, res.output
    from mvpdata import contract
    from mvpdata.sim.scene import TABLE_TOP_Z
    from mvpdata.store import open_points

    pts = open_points(tmp_path / "s.zarr")
    assert len(pts) == man["summary"]["keyframes"]  # one sample per keyframe
    uid, xyz, rgb = pts[0]
    assert uid.startswith("push_buttons/0000/") and xyz.shape == (4000, 3)
    assert contract.in_bounds(xyz).all()
    # the table top is the largest surface the cameras see
    assert np.mean(np.abs(xyz[:, 2] - TABLE_TOP_Z) < 0.01) > 0.4
    assert np.allclose(np.linalg.norm(pts.normals(0), axis=1), 1, atol=1e-4)
    assert verify(tmp_path / "s.zarr") == []


def test_robot_scenes_render_where_they_are(demos, tmp_path):
    out, _ = demos
    from mvpdata.configs.stages import PointParams, ViewParams
    from mvpdata.ops.render import render_views
    from mvpdata.sources import scenes
    from mvpdata.stages.build_points import build_points
    from mvpdata.stages.render_views import render_views_stage
    from mvpdata.store import open_points, open_views

    build_points("demos", tmp_path / "s.zarr", params=PointParams(points=3000), items=scenes.items(out)[:2],
                 source_info={"kind": "robot-scenes"}, progress=False, stage="build-scenes")
    render_views_stage(tmp_path / "s.zarr", tmp_path / "v.zarr", params=ViewParams(image_size=64, keep_pose=True),
                       progress=False)
    uid, xyz, rgb = open_points(tmp_path / "s.zarr")[0]
    got = open_views(tmp_path / "v.zarr")[0]["views"]
    ref = render_views(xyz, rgb, image_size=64, xyz_mode="depth")
    assert (got - ref).abs().max() < 2 ** -8


@pytest.mark.parametrize("name,seed,variation", [
    ("close_jar", 11, 3), ("meat_off_grill", 12, 0), ("meat_off_grill", 13, 1), ("light_bulb_in", 14, 5),
    ("insert_onto_square_peg", 15, 2), ("put_item_in_drawer", 16, 2), ("place_wine_at_rack_location", 17, 1),
    ("put_groceries_in_cupboard", 18, 4), ("place_cups", 19, 2), ("place_shape_in_shape_sorter", 20, 4),
    ("put_money_in_safe", 26, 2), ("stack_cups", 27, 5)])
def test_pick_and_place_experts(name, seed, variation):
    res = run_episode(get_task(name), seed, variation, render=False)
    assert res.success, (res.instruction, res.error)
    assert len(res.keyframes) >= 4  # approach, grasp, place, release at least


@pytest.mark.parametrize("name,seed,variation", [("open_drawer", 21, 0), ("open_drawer", 22, 2), ("turn_tap", 23, 0),
                                                 ("turn_tap", 24, 1), ("slide_block_to_color_target", 25, 3),
                                                 ("reach_and_drag", 28, 1), ("sweep_to_dustpan_of_size", 29, 0)])
def test_articulated_and_pushing_experts(name, seed, variation):
    """The state the success check reads really changes: a drawer slides out, a lever turns, a block
    moves, a tool drags a cube or sweeps the dirt."""
    import pybullet as p

    from mvpdata.sim.scene import make_scene

    task = get_task(name)
    res = run_episode(task, seed, variation, render=False)
    assert res.success, (res.instruction, res.error)
    scene = make_scene()  # the same set-up, untouched, is not a success
    try:
        ep = task.setup(scene, np.random.default_rng(seed), variation)
        for _ in range(20):
            p.stepSimulation(physicsClientId=scene.client)
        assert not task.success(scene, ep)
    finally:
        scene.close()


def test_rvt_s_eighteen_tasks_with_instructions_per_variation():
    from mvpdata.sim.scene import make_scene
    from mvpdata.sim.tasks import TASKS

    assert len(TASKS) == 18
    for name in TASKS:
        task = get_task(name)
        texts = set()
        for v in range(min(task.n_variations, 2)):
            scene = make_scene()
            try:
                texts.add(task.setup(scene, np.random.default_rng(0), v).instruction)
            finally:
                scene.close()
        assert len(texts) == min(task.n_variations, 2), (name, texts)  # variations differ in what they ask


def test_perturbations_change_only_their_factor_and_are_stored(tmp_path):
    """A perturbed episode is the unperturbed scene with the factor changed: same objects, same
    poses, the expert still succeeds; the images differ; the values are in the episode record."""
    task = get_task("close_jar")
    base = run_episode(task, 31, 2, camera_every=1000)
    assert base.perturbation is None
    for factor in ("table_color", "mo_size", "camera_pose", "distractor"):
        res = run_episode(task, 31, 2, camera_every=1000, perturb=factor)
        assert res.success, (factor, res.error)
        assert res.perturbation["factor"] == factor and factor in res.perturbation["values"]
        assert not np.array_equal(res.cams["rgb"][0], base.cams["rgb"][0]), factor
        if factor in ("table_color", "camera_pose"):  # nothing in the physics changed
            assert np.allclose(res.frames["joints"], base.frames["joints"], atol=1e-6), factor
    again = run_episode(task, 31, 2, camera_every=1000, perturb="all_mixed")
    twice = run_episode(task, 31, 2, camera_every=1000, perturb="all_mixed")
    assert again.perturbation == twice.perturbation and np.array_equal(again.cams["rgb"], twice.cams["rgb"])


def test_detours_move_the_grasp_to_other_keyframes_in_the_same_scene(tmp_path):
    """--detours N: the expert first makes 0 to N extra waypoints (drawn per episode), so the
    keyframe at which the gripper first closes varies; the scene (its objects' start poses) and
    what the expert does after the detours are the episode's without them."""
    from mvpdata.sim.episode import detour_actions

    task = get_task("meat_off_grill")
    grasp_at = set()
    for seed in (0, 1, 2, 3):
        base = run_episode(task, seed, 0, render=False)
        res = run_episode(task, seed, 0, render=False, detours=2)
        assert res.success and base.success, res.error
        assert base.detours == 0 and 0 <= res.detours <= 2
        closed = [int(np.argmax(r.frames["gripper_open"][r.keyframes] == 0)) for r in (base, res)]
        assert closed[1] == closed[0] + res.detours  # one keyframe per detour, before the grasp
        grasp_at.add(closed[1])
        assert res.instruction == base.instruction
        # after the last detour the expert goes where it went without them
        g = res.frames["gripper_pos"][res.keyframes[res.detours:]]
        g0 = base.frames["gripper_pos"][base.keyframes]
        assert np.allclose(g[closed[0]], g0[closed[0]], atol=0.01)
        again = run_episode(task, seed, 0, render=False, detours=2)
        assert again.detours == res.detours and np.array_equal(again.frames["joints"], res.frames["joints"])
    assert len(grasp_at) >= 2  # over four episodes the grasp's keyframe index is not one number
    rng = np.random.default_rng(0)
    points = detour_actions((0.0, 0.0, 1.0), ((0.4, 0.0, 0.8), (1, 0, 0, 0), False, False), 3, rng)
    assert len(points) == 3 and all(p[2] is True and p[1] == (1, 0, 0, 0) for p in points)
    xs = [p[0][0] for p in points]
    assert xs == sorted(xs) and 0.0 < xs[0] and xs[-1] < 0.4 + 0.06  # spread along the way
    # the stage records each episode's detours and keeps the identity of stores made without them
    out = tmp_path / "d.zarr"
    man = collect_demos(["meat_off_grill"], out, params=DemoParams(episodes=2, camera_every=1000, detours=2),
                        progress=False)
    assert man["identity"]["detours"] == 2
    assert [m["detours"] for m in open_demos(out).episodes] == [m["detours"] for m in man["items"]]
    plain = collect_demos(["meat_off_grill"], tmp_path / "p.zarr", params=DemoParams(episodes=1, camera_every=1000),
                          progress=False)
    assert "detours" not in plain["identity"] and "detours" not in plain["items"][0]
    with pytest.raises(ValueError, match="--detours must be at least 0"):
        DemoParams(detours=-1)


def test_a_factor_that_does_not_apply_is_refused_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="does not apply to stack_blocks"):
        collect_demos(["stack_blocks"], tmp_path / "x.zarr", params=DemoParams(episodes=1, perturb="mo_color"),
                      progress=False)
    with pytest.raises(ValueError, match="unknown perturbation"):
        collect_demos(["close_jar"], tmp_path / "y.zarr", params=DemoParams(episodes=1, perturb="mo_colour"),
                      progress=False)
    assert not (tmp_path / "x.zarr").exists()
    # with every task (--tasks all), the ones it does not apply to are left out and named
    from mvpdata.sim.tasks import TASKS

    # one shard of six: what is skipped is decided over all 18 before the shard is taken, and
    # five sixths of the episodes are spared
    res = CliRunner().invoke(main, ["collect-demos", "--tasks", "all", "--episodes", "1", "--perturb", "mo_color",
                                    "--camera-every", "1000", "--shard", "0/6", "--out", str(tmp_path / "all.zarr"),
                                    "--quiet"])
    assert res.exit_code == 0, res.output
    skipped = read_manifest(tmp_path / "all.zarr")["summary"]["skipped_tasks"]
    assert {"stack_blocks", "push_buttons", "light_bulb_in"} <= set(skipped) and "close_jar" not in skipped
    assert "skipped stack_blocks" in res.output and len(skipped) < len(TASKS)


def test_the_stage_records_the_perturbation(tmp_path):
    out = tmp_path / "p.zarr"
    collect_demos(["close_jar"], out, params=DemoParams(episodes=1, camera_every=1000, perturb="light_color"),
                  progress=False)
    meta = open_demos(out).episodes[0]
    assert meta["perturbation"]["factor"] == "light_color"
    assert len(meta["perturbation"]["values"]["light_color"]["rgb"]) == 3


def test_kill_minus_nine_then_resume_gives_the_same_bytes(demos, tmp_path):
    """A collect-demos killed mid-run keeps its finished episodes; the rerun finishes the rest and
    the store equals one made in a single run."""
    import signal
    import subprocess
    import sys
    import time

    from mvpdata import contract

    ref, man = demos  # push_buttons, 3 episodes, camera every 25 frames
    out = tmp_path / "killed.zarr"
    args = ["collect-demos", "--tasks", "push_buttons", "--episodes", "3", "--camera-every", "25", "--quiet"]
    proc = subprocess.Popen([sys.executable, "-m", "mvpdata.cli", *args, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    staged = out / "_staging"
    deadline = time.time() + 120
    while time.time() < deadline and not (staged.is_dir() and len(list(staged.glob("0*.npz"))) >= 1):
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / contract.MANIFEST_NAME).exists(), "finished before the kill"
    res = CliRunner().invoke(main, args + ["--out", str(out)])
    assert res.exit_code == 0, res.output
    assert {k: v["sha256"] for k, v in read_manifest(out)["outputs"].items()} == \
        {k: v["sha256"] for k, v in man["outputs"].items()}
    assert verify(out) == []


@pytest.mark.parametrize("name", ["stack_blocks", "slide_block_to_color_target", "meat_off_grill", "light_bulb_in",
                                  "push_buttons", "reach_and_drag", "place_shape_in_shape_sorter"])
def test_size_perturbations_the_experts_adapt_to(name):
    from mvpdata.sim import perturb

    task = get_task(name)
    for factor in [f"{role}_size" for role in task.scalable]:
        res = run_episode(task, 41, 1, render=False, perturb=factor)
        scale = res.perturbation["values"][factor]["scale"]
        assert 0.75 <= scale <= 1.25 and scale != 1.0
        assert res.success, (name, factor, scale, res.error)
    with pytest.raises(ValueError, match="cannot adapt"):
        perturb.factors_for(get_task("turn_tap"), "mo_size")


@pytest.mark.parametrize("seed,variation", [(31, 0), (32, 1)])
def test_turn_tap_keyframes_are_apart_at_66_px(seed, variation):
    """Every step between turn_tap's keyframes is one a 66 px policy can tell apart: a move of 2
    pixels or more, a change of the gripper's state, or a turn of several rotation bins. (The
    earlier expert pushed the lever in 25-degree steps 1.5 px apart, and policies stalled.)"""
    from scipy.spatial.transform import Rotation

    from mvpdata.contract import SCENE_SIZE
    from mvpdata.ops.actions import ROT_BINS

    res = run_episode(get_task("turn_tap"), seed, variation, render=False)
    assert res.success, res.error
    kf = np.concatenate([[0], res.keyframes])
    pos = res.frames["gripper_pos"][kf].astype(np.float64)
    rot = Rotation.from_quat(res.frames["gripper_quat"][kf].astype(np.float64))
    grip = res.frames["gripper_open"][kf]
    px = np.linalg.norm(np.diff(pos, axis=0), axis=1) / (SCENE_SIZE / 66)
    turn_deg = np.degrees((rot[1:] * rot[:-1].inv()).magnitude())
    changes = np.diff(grip.astype(int)) != 0
    bin_deg = 360.0 / ROT_BINS
    apart = (px >= 2) | changes | (turn_deg >= 4 * bin_deg)
    turn = int(np.argmax(turn_deg[1:])) + 1  # the first step reaches the lever from the start pose
    # approach, lower, grip, turn: the lever is past the success angle at the fourth keyframe
    # (what follows, letting go and lifting, includes stops in place the keyframe rule finds)
    assert turn == 3 and turn_deg[turn] > 90, (px.round(2), turn_deg.round(1))
    assert apart[: turn + 1].all(), (px.round(2), turn_deg.round(1), changes)


def test_distractors_stay_out_of_the_path_of_a_held_tool():
    """reach_and_drag's stick sweeps the table beyond the task's bodies: COLOSSEUM's distractors
    are kept out of that region (Task.keep_clear), and the expert still drags the cube home."""
    import pybullet as p

    from mvpdata.sim.episode import setup_episode
    from mvpdata.sim.scene import make_scene

    task = get_task("reach_and_drag")
    for seed in (7, 12):  # seeds whose distractors fell in the stick's way before keep_clear
        scene = make_scene()
        try:
            ep, values = setup_episode(scene, task, seed, 1, "distractor")
            (lo, hi), = task.keep_clear(scene, ep)
            for body in scene.bodies["distractor_objects"]:
                pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=scene.client)
                assert np.any(np.asarray(pos[:2]) < lo) or np.any(np.asarray(pos[:2]) > hi), (seed, pos, lo, hi)
        finally:
            scene.close()
        assert run_episode(task, seed, 1, render=False, perturb="distractor").success
