"""One episode in the simulator, acted from outside: the loop an evaluation runs (stages/eval.py),
a policy's or an expert's, one episode at a time (closed_loop) or several in lockstep so that
one batched forward serves them all (run_lockstep); and the expert as an actor (ExpertActor).

An actor is any act(observation, step) -> (9,) action; the simulator knows no model: the policy
meets it here only as that callable (policies/rvt/actor.py). An episode that keeps its frames
records every camera and the gripper at each step and at the end, and what the actor saw and said
where it says (note()), for eval --save-frames."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from mvpdata.configs.stages import EvalParams


@dataclass
class EpisodeOutcome:
    task: str
    variation: int
    seed: int
    success: bool
    steps: int
    error: str | None = None
    actions: list = field(default_factory=list)
    split: str = "test"  # whose seeds: "test" (episode_plan) or "train" (a demos store's episodes)


class LiveEpisode:
    """One evaluation episode stepped from outside: observation(), then act(action), until outcome
    is set. closed_loop drives one; run_lockstep drives several at once, so that one batched
    forward of the policy serves them all. Call close() when done (its pybullet client).

    observes False (an actor that reads the simulator's state): the cameras are not rendered.
    cloud_only True (an actor that reads only the fused cloud inside the scene bounds, as the
    policy does): the floor is hidden from the cameras (sim.scene.hide_floor): it lies below the
    bounds, so no pixel of it reaches the cloud, and it was half of every frame's render time."""

    def __init__(self, task_name: str, seed: int, variation: int, *, max_steps: int = EvalParams.max_steps,
                 image_size: int = 128, robot_visuals: str = "lowpoly", perturb: str | None = None,
                 on_setup: Callable | None = None, instruction: str | None = None, observes: bool = True,
                 cloud_only: bool = False, keep_frames: bool = False):
        from mvpdata.sim.episode import setup_episode
        from mvpdata.sim.scene import hide_floor, make_scene
        from mvpdata.sim.tasks import get_task

        self.task_name, self.seed, self.variation = task_name, seed, variation
        self.max_steps, self.image_size, self.observes = max_steps, image_size, observes
        self.task = get_task(task_name)
        self.scene = make_scene(robot_visuals=robot_visuals)
        self.step, self.taken, self.outcome = 0, [], None
        # keep_frames: at each step and at the end, every camera (rgb, intrinsics, extrinsics) and the
        # gripper's position; `inputs`, what the policy saw and said at each step (note())
        self.keep_frames, self.frames, self.inputs = keep_frames, [], []
        try:
            self.ep, _ = setup_episode(self.scene, self.task, seed, variation, perturb)
            if on_setup is not None:
                on_setup(self.scene, self.task, self.ep)
            if observes and cloud_only:
                hide_floor(self.scene)
        except BaseException:
            self.close()
            raise
        self.instruction = self.ep.instruction if instruction is None else instruction

    def observation(self) -> dict:
        """rgb (4, H, W, 3) uint8, points (4, H, W, 3) world metres, depth (4, H, W) metres,
        proprio (4,), instruction (str); rgb, points and depth only if observes."""
        from mvpdata.sim import cameras
        from mvpdata.sim.scene import joint_state
        from mvpdata.store.demos import proprio

        scene = self.scene
        obs = {"proprio": proprio(float(scene.gripper_open), joint_state(scene)[0][7:9], self.step),
               "instruction": self.instruction}
        if self.observes:
            frames = cameras.render_all(scene, size=self.image_size)
            obs.update(rgb=np.stack([f.rgb for f in frames.values()]), points=np.stack([f.points for f in frames.values()]),
                       depth=np.stack([f.depth for f in frames.values()]))
            if self.keep_frames:
                self._keep(frames)
        elif self.keep_frames:
            self._keep()
        return obs

    def _keep(self, frames: dict | None = None) -> None:
        """Keep this moment's cameras (rendered here if the actor did not observe) and gripper."""
        from mvpdata.sim import cameras
        from mvpdata.sim.scene import gripper_pose

        if frames is None:
            frames = cameras.render_all(self.scene, size=self.image_size, points=False)
        self.frames.append({"rgb": np.stack([f.rgb for f in frames.values()]),
                            "depth": np.stack([f.depth for f in frames.values()]).astype(np.float16),
                            "intrinsics": np.stack([f.intrinsics for f in frames.values()]).astype(np.float32),
                            "extrinsics": np.stack([f.extrinsics for f in frames.values()]).astype(np.float32),
                            "gripper": np.asarray(gripper_pose(self.scene)[0], np.float32)})

    def note(self, inputs: dict) -> None:
        """What the policy saw and said at this step (PolicyActor.explain), kept with the frames."""
        if self.keep_frames:
            self.inputs.append(inputs)

    def act(self, action: np.ndarray) -> EpisodeOutcome | None:
        """Execute a (9,) action; the outcome if the episode ended with it (success, an action the
        robot cannot execute, or the step limit), else None."""
        from mvpdata.sim.controller import ActionError, execute

        a = np.asarray(action, np.float32)
        self.taken.append(a.round(4).tolist())
        self.step += 1
        quat = a[3:7] / max(np.linalg.norm(a[3:7]), 1e-8)
        scene, ep, task = self.scene, self.ep, self.task
        done = None
        try:
            execute(scene, (a[:3], quat, bool(a[7] > 0.5), bool(a[8] > 0.5)), on_frame=lambda: task.on_frame(scene, ep))
        except ActionError as exc:
            done = (False, str(exc))
        if done is None and task.success(scene, ep):
            done = (True, None)
        if done is None and self.step >= self.max_steps:
            done = (False, "no success within the step limit")
        if done is not None:
            if self.keep_frames:
                self._keep()
            self.outcome = EpisodeOutcome(self.task_name, self.variation, self.seed, done[0], self.step, done[1], self.taken)
        return self.outcome

    def close(self) -> None:
        self.scene.close()


def closed_loop(task_name: str, seed: int, variation: int, act: Callable[[dict, int], np.ndarray], *,
                max_steps: int = EvalParams.max_steps, image_size: int = 128, robot_visuals: str = "lowpoly",
                perturb: str | None = None, on_setup: Callable | None = None,
                instruction: str | None = None, record: dict | None = None) -> EpisodeOutcome:
    """One episode: act(observation, step) -> (9,) action, until success or max_steps.

    observation: see LiveEpisode.observation. on_setup(scene, task, episode) is called once after
    set-up (a scripted actor reads the expert's plan there). An act with observes = False gets
    only proprio and instruction: the cameras are not rendered; one with cloud_only = True sees no
    floor (LiveEpisode). instruction, if given, is what the actor is told instead of the
    episode's own (a grounding test); success is still the episode's. record, if a dict, gets
    "frames" (LiveEpisode's: every camera and the gripper at each step and at the end), "inputs"
    (what an act with keep_inputs saw and said at each step) and "instruction" (what it was told)."""
    live = LiveEpisode(task_name, seed, variation, max_steps=max_steps, image_size=image_size,
                       robot_visuals=robot_visuals, perturb=perturb, on_setup=on_setup, instruction=instruction,
                       observes=getattr(act, "observes", True), cloud_only=getattr(act, "cloud_only", False),
                       keep_frames=record is not None)
    try:
        while live.outcome is None:
            a = act(live.observation(), live.step)
            if live.keep_frames and getattr(act, "keep_inputs", False):
                live.note(act.explain(0))
            live.act(a)
        if record is not None:
            record.update(frames=live.frames, inputs=live.inputs, instruction=live.instruction)
        return live.outcome
    finally:
        live.close()


def run_lockstep(starts: list[Callable[[], LiveEpisode]], act_batch: Callable[[list[dict], list[int]], np.ndarray],
                 batch: int, on_done: Callable[[int, LiveEpisode], None],
                 explain: Callable[[int], dict] | None = None) -> None:
    """Run episodes `batch` at a time in lockstep: every live episode is observed, one call of
    act_batch(observations, steps) -> (n, 9) acts for all of them, each executes its action; an
    episode that ends hands its place to the next of starts (callables that set one up).
    on_done(index into starts, the episode, closed, its outcome set) is called as each ends, in
    the order they end. explain(row), if given, is called after each act_batch for the rows of
    episodes that keep frames: what the policy saw and said there (PolicyActor.explain), noted.

    What an episode does depends on no other: act_batch must make each row's action from its own
    observation alone (PolicyActor.act_batch pads every forward to the same number of rows)."""
    queue = list(enumerate(starts))[::-1]
    live: list[tuple[int, LiveEpisode]] = []
    try:
        while live or queue:
            while queue and len(live) < batch:
                i, start = queue.pop()
                live.append((i, start()))
            acts = act_batch([e.observation() for _, e in live], [e.step for _, e in live])
            still = []
            for r, ((i, e), a) in enumerate(zip(live, acts)):
                if explain is not None and e.keep_frames:
                    e.note(explain(r))
                if e.act(a) is None:
                    still.append((i, e))
                else:
                    e.close()
                    on_done(i, e)
            live = still
    finally:
        for _, e in live:
            if e.outcome is None:  # those that ended were closed as they ended
                e.close()


class ExpertActor:
    """act() replaying the task's scripted expert: checks the loop, the controller and the success
    tests end to end (an evaluation harness that fails its expert is broken). It reads the
    simulator's state, not the cameras (observes = False: closed_loop renders nothing)."""

    observes = False

    def __init__(self):
        self.plan: list = []

    def on_setup(self, scene, task, ep) -> None:
        self.plan = list(task.expert(scene, ep))

    def __call__(self, obs: dict, step: int) -> np.ndarray:
        pos, quat, is_open, ignore = self.plan[min(step, len(self.plan) - 1)]
        return np.concatenate([pos, quat, [float(is_open), float(ignore)]]).astype(np.float32)
