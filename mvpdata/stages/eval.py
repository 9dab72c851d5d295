"""`eval`: a policy acting closed loop in the simulator, episode by episode, as RLBench evaluates.

Each episode: a task set up from a seed of the "val" or "test" split (never a training seed;
val for choosing, test for reporting a finished choice), then up to
25 steps: the four cameras are rendered, fused into a cloud and turned into the five virtual
views, the policy predicts the next keyframe action, the controller moves the arm there
(mvpdata.sim.controller.execute; an unreachable pose ends the episode as a failure), and the
task's success check runs. This is where a policy meets the simulator: sim/ knows no models (the
loop itself, LiveEpisode, closed_loop and run_lockstep, is sim/rollout.py's).

Out: results.json (per episode: task, variation, simulator seed, split, success, steps, error,
the actions taken), a success-rate
table per task, success.png (a bar per task) and manifest.json; with --save-frames, each kept
rollout's front camera grid (frames/<task>-<seed>.png) and record (frames/<task>-<seed>.npz:
save_rollout_record).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from mvpdata.configs.stages import EvalParams
from mvpdata.core.files import atomic_write, open_append, write_figure
from mvpdata.ops import actions
from mvpdata.policies.rvt.actor import PolicyActor
from mvpdata.policies.rvt.files import policy_text_encoder
from mvpdata.policies.rvt.heads import decode_action
from mvpdata.sim.plan import demo_episodes, episode_plan, swapped_variation, variation_instruction
from mvpdata.sim.rollout import EpisodeOutcome, ExpertActor, LiveEpisode, closed_loop, run_lockstep


class OracleActor(ExpertActor):
    """The expert's actions passed through the policy's action representation: encoded as its
    training targets at image_size (heatmaps, rotation bins, classes), then decoded as a policy's
    outputs are. Its success rate is what a policy that predicted its targets perfectly would
    reach: the ceiling the representation sets (5-degree bins, a pixel lattice)."""

    def __init__(self, image_size: int):
        super().__init__()
        self.s = image_size

    def __call__(self, obs: dict, step: int) -> np.ndarray:
        from mvpdata.policies.rvt.heads import targets

        a = torch.from_numpy(super().__call__(obs, step)[None])
        tgt = targets(a, self.s)
        hot = torch.nn.functional.one_hot
        feat = torch.cat([hot(tgt["rot"], actions.ROT_BINS).float().flatten(1), hot(tgt["grip"], 2).float(),
                          hot(tgt["collide"], 2).float()], dim=1)
        return decode_action({"trans": torch.log(tgt["trans"].clamp_min(1e-30)), "feat": feat})[0]


def success_table(outcomes: list[EpisodeOutcome]) -> dict[str, dict]:
    """Per task (and "mean" over tasks): episodes, successes, success rate in percent."""
    table: dict[str, dict] = {}
    for o in outcomes:
        row = table.setdefault(o.task, {"episodes": 0, "successes": 0})
        row["episodes"] += 1
        row["successes"] += int(o.success)
    for row in table.values():
        row["success_rate"] = 100.0 * row["successes"] / row["episodes"]
    if table:
        table["mean"] = {"episodes": sum(r["episodes"] for r in table.values()),
                         "successes": sum(r["successes"] for r in table.values()),
                         "success_rate": float(np.mean([r["success_rate"] for r in table.values()]))}
    return table


def plot_success(table: dict, path: Path, title: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [k for k in table if k != "mean"]
    fig, ax = plt.subplots(figsize=(max(4, 0.6 * len(names) + 2), 3.6), dpi=100)
    ax.bar(names, [table[n]["success_rate"] for n in names], color="#4a7")
    if "mean" in table:
        ax.axhline(table["mean"]["success_rate"], color="k", lw=1, ls="--", label=f"mean {table['mean']['success_rate']:.1f}%")
        ax.legend()
    ax.set_ylim(0, 100)
    ax.set_ylabel("success rate (%)")
    ax.set_title(title, fontsize=9)
    plt.setp(ax.get_xticklabels(), rotation=30, ha="right")
    fig.tight_layout()
    write_figure(fig, path)
    plt.close(fig)
    return path


class EpisodeRunner:
    """Runs episodes (task, variation, seed) -> EpisodeOutcome with the actor spec names: the
    expert, the oracle, or the policy (loaded here unless model, info and embed are given).

    spec["batch"] B > 1 (a policy only): B episodes in lockstep, one forward of B rows a step
    (run_lockstep; PolicyActor's rows); the experts act one episode at a time whatever B."""

    def __init__(self, spec: dict, model=None, info=None, embed=None):
        self.spec = spec
        self.batch = 1
        if spec["expert"]:
            self.camera_size = 128
            self.new = (lambda: ExpertActor()) if spec["oracle_size"] is None else (lambda: OracleActor(spec["oracle_size"]))
            return
        if model is None:
            from mvpdata.policies.rvt.files import load_policy

            model, info = load_policy(Path(spec["policy"]))
            embed = policy_text_encoder(info, spec["clip_weights"], spec["clip_vocab"])
        self.camera_size = info.get("camera_size", 128)
        self.batch = spec.get("batch", 1)
        # time "zero": the time input held at 0, as a --no-time policy is fed (an ablation, not the
        # policy's own input)
        time_input = info.get("time_input", True) and spec.get("time", "own") == "own"
        self.new = lambda: PolicyActor(model, info["image_size"], spec["device"], embed, time_input=time_input,
                                       rows=self.batch)

    def told(self, key: tuple) -> str | None:
        """The instruction the actor of episode key is told instead of its own (None: its own)."""
        t, var, s = key
        if self.spec.get("instruction", "own") != "swapped":
            return None
        from mvpdata.sim.tasks import get_task

        return variation_instruction(t, s, swapped_variation(var, get_task(t).n_variations))

    def keeps_frames(self, key: tuple) -> bool:
        return list(key) in self.spec.get("frame_keys", [])

    def save_frames(self, key: tuple, frames: list[dict], inputs: list[dict], outcome: EpisodeOutcome,
                    instruction: str) -> None:
        """Episode key's rollout: the front camera's frames as one PNG, out/frames/<task>-<seed>.png,
        and everything of it as out/frames/<task>-<seed>.npz (save_rollout_record)."""
        if frames:
            base = Path(self.spec["frames_dir"]) / f"{key[0]}-{key[2]}"
            save_rollout([f["rgb"][0] for f in frames], base.with_suffix(".png"))
            actor = "policy" if not self.spec.get("expert") else ("oracle" if self.spec.get("oracle_size") else "expert")
            save_rollout_record(base.with_suffix(".npz"), frames, inputs, outcome, instruction, actor,
                                perturb=self.spec.get("perturb"))

    def new_actor(self):
        actor = self.new()
        if hasattr(actor, "keep_inputs"):
            actor.keep_inputs = bool(self.spec.get("frame_keys"))
        return actor

    def __call__(self, key: tuple) -> EpisodeOutcome:
        t, var, s = key
        spec, actor = self.spec, self.new_actor()
        record = {} if self.keeps_frames(key) else None
        o = closed_loop(t, s, var, actor, max_steps=spec["max_steps"], perturb=spec["perturb"],
                        image_size=self.camera_size, on_setup=getattr(actor, "on_setup", None), instruction=self.told(key),
                        record=record)
        o.split = spec["split"]
        if record is not None:
            self.save_frames(key, record["frames"], record["inputs"], o, record["instruction"])
        return o

    def run(self, keys: list[tuple], on_done: Callable[[tuple, EpisodeOutcome], None]) -> None:
        """Run every episode of keys, calling on_done(key, outcome) as each ends."""
        if self.batch == 1:
            for key in keys:
                on_done(key, self(key))
            return
        spec, actor = self.spec, self.new_actor()

        def start(key):
            t, var, s = key
            return lambda: LiveEpisode(t, s, var, max_steps=spec["max_steps"], image_size=self.camera_size,
                                       perturb=spec["perturb"], instruction=self.told(key), cloud_only=True,
                                       keep_frames=self.keeps_frames(key))

        def done(i: int, e: LiveEpisode) -> None:
            e.outcome.split = spec["split"]
            if e.keep_frames:
                self.save_frames(keys[i], e.frames, e.inputs, e.outcome, e.instruction)
            on_done(keys[i], e.outcome)

        run_lockstep([start(k) for k in keys], actor.act_batch, self.batch, done,
                     explain=actor.explain if getattr(actor, "keep_inputs", False) else None)


def save_rollout(frames: list[np.ndarray], path: Path, columns: int = 6) -> Path:
    """(H, W, 3) uint8 frames as one PNG grid, `columns` a row, each labelled with its step."""
    from PIL import Image, ImageDraw

    from mvpdata.core.files import write_image

    h, w = frames[0].shape[:2]
    rows = -(-len(frames) // columns)
    im = Image.new("RGB", (columns * (w + 2), rows * (h + 2)), (255, 255, 255))
    draw = ImageDraw.Draw(im)
    for i, f in enumerate(frames):
        x, y = (i % columns) * (w + 2), (i // columns) * (h + 2)
        im.paste(Image.fromarray(f), (x, y))
        draw.text((x + 3, y + 2), "end" if i == len(frames) - 1 else f"step {i}", fill=(255, 0, 255))
    return write_image(im, path)


def save_rollout_record(path: Path, frames: list[dict], inputs: list[dict], outcome: EpisodeOutcome,
                        instruction: str, actor: str = "policy", perturb: str | None = None) -> Path:
    """One rollout as a .npz that `mvpdata browse` plays (core.files.write_npz: the same bytes for
    the same rollout). T moments (each step's observation and the end), A actions (A = T - 1):
    rgb (T, 4, H, W, 3) uint8, depth (T, 4, H, W) float16 m, intrinsics (T, 4, 3, 3), extrinsics
    (T, 4, 4, 4) camera-to-world,
    gripper (T, 3) world m; actions (A, 9) as executed (position m, quaternion xyzw, open,
    ignore collisions); for a policy, views (A, 5, 3, S, S) uint8, its virtual views' rgb, and
    heatmaps (A, 5, S, S) float16, its translation heatmaps (softmax per view); meta: JSON of the
    actor (policy, expert, oracle), task, variation, seed, split, the COLOSSEUM perturbation (or
    null), success, steps, error, the instruction and the camera and view names."""
    from mvpdata import contract
    from mvpdata.core.files import write_npz

    arrays = {"rgb": np.stack([f["rgb"] for f in frames]), "depth": np.stack([f["depth"] for f in frames]),
              "intrinsics": np.stack([f["intrinsics"] for f in frames]),
              "extrinsics": np.stack([f["extrinsics"] for f in frames]), "gripper": np.stack([f["gripper"] for f in frames]),
              "actions": np.asarray(outcome.actions, np.float32).reshape(-1, 9)}
    if inputs:
        arrays["views"] = np.stack([x["views"] for x in inputs])
        arrays["heatmaps"] = np.stack([x["heatmaps"] for x in inputs])
    meta = {"actor": actor, "perturb": perturb, "task": outcome.task, "variation": outcome.variation, "seed": outcome.seed, "split": outcome.split,
            "success": outcome.success, "steps": outcome.steps, "error": outcome.error, "instruction": instruction,
            "cameras": list(contract.DEMO_CAMERAS), "views": list(contract.VIEWS)}
    arrays["meta"] = np.frombuffer(json.dumps(meta, sort_keys=True).encode(), np.uint8)
    write_npz(path, arrays)
    return path

def run_episodes(spec: dict, keys: list[tuple]) -> list[tuple[tuple, EpisodeOutcome]]:
    """A worker process's share of an evaluation: the actor built once for all of keys."""
    from mvpdata.core.parallel import worker_init

    worker_init()
    out: list = []
    EpisodeRunner(spec).run(keys, lambda key, o: out.append((key, o)))
    return out


def _check_settings(tasks: list[str], params: EvalParams, expert: bool, batch: int, save_frames: int) -> str | None:
    """Refuse settings that cannot run before any work (an unknown task or factor, one that does
    not apply to a task, a task named twice, a policy's setting given to the experts); returns
    the COLOSSEUM factor as collect-demos' parser reads it."""
    from mvpdata.sim import perturb as perturbations
    from mvpdata.sim.tasks import get_task

    perturb = perturbations.parse(params.perturb)  # collect-demos' parser: an unknown factor is refused
    for t in tasks:
        if perturb is not None:
            perturbations.factors_for(get_task(t), perturb)  # so is one that does not apply to a task
        get_task(t)  # unknown names fail before any work
    dup = sorted({t for t in tasks if list(tasks).count(t) > 1})
    if dup:
        raise ValueError(f"--tasks names {', '.join(dup)} more than once")
    if params.oracle_size is not None and not expert:
        raise ValueError("oracle_size applies to the experts' actions (expert=True)")
    if params.time != "own" and expert:
        raise ValueError("time zero applies to a policy's time input; the experts read none")
    if params.instruction != "own" and expert:
        raise ValueError(f"instruction {params.instruction} applies to a policy's instruction input; the experts read none")
    if batch < 1:
        raise ValueError(f"batch must be at least 1, got {batch}")
    if save_frames < 0:
        raise ValueError(f"save_frames must be at least 0, got {save_frames}")
    return perturb


def eval_identity(params: EvalParams, perturb: str | None, policy_sha256: str | None, expert: bool,
                  tasks: list[str], plan: list[tuple[str, int, int]], episodes_of, batch: int,
                  save_frames: int) -> dict:
    """What an evaluation's results depend on (its output's identity). A setting at its old
    value (batch 1, no frames, own instruction and time) is left out, so earlier evaluations keep
    their identity."""
    from mvpdata.sim.tasks import SUITE_VERSION

    identity = {"policy": policy_sha256, "expert": expert, "tasks": list(tasks), "episodes": params.episodes,
                "seed": params.seed, "max_steps": params.max_steps, "perturb": perturb,
                "split": "train" if episodes_of is not None else params.split, "suite": SUITE_VERSION}
    if params.oracle_size is not None:
        identity["oracle_size"] = params.oracle_size
    if batch != 1:
        identity["batch"] = batch
    if save_frames:
        identity["save_frames"] = save_frames
    if params.instruction != "own":
        identity["instruction"] = params.instruction
    if params.time != "own":
        identity["time"] = params.time
    if episodes_of is not None:
        identity["episodes_of"] = [list(k) for k in plan]
    return identity


def frame_episodes(plan: list[tuple[str, int, int]], save_frames: int) -> list[list]:
    """The episodes whose frames are kept: the first save_frames of each task, in plan order."""
    keys, per_task = [], {}
    for key in plan:
        if per_task.get(key[0], 0) < save_frames:
            per_task[key[0]] = per_task.get(key[0], 0) + 1
            keys.append(list(key))
    return keys


def _finished_episodes(log: Path) -> dict[tuple, EpisodeOutcome]:
    """The episodes an interrupted evaluation already ran (out/results.jsonl): not run again."""
    done = {}
    if log.is_file():
        for line in log.read_text().splitlines():
            try:
                o = EpisodeOutcome(**json.loads(line))
            except (ValueError, TypeError):
                continue  # a line cut short by a kill: that episode runs again
            done[(o.task, o.variation, o.seed)] = o
    return done


def _run_in_processes(spec: dict, todo: list[tuple], workers: int, batch: int,
                      record: Callable[[tuple, EpisodeOutcome], None]) -> None:
    """The episodes todo run by `workers` processes, each outcome recorded as it comes (episodes
    are independent and seeded: any number of workers gives the same results.json)."""
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from mvpdata.core.parallel import process_context

    # workers take small chunks, so that a kill loses little and each loads the actor a few
    # times; in lockstep, a few batches' worth, so that the batches stay full
    per = max(1, -(-len(todo) // (workers * 8)))
    size = min(8, per) if batch == 1 else min(4 * batch, max(batch, per))
    chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
    with ProcessPoolExecutor(max_workers=workers, mp_context=process_context("spawn")) as pool:
        for fut in as_completed([pool.submit(run_episodes, spec, chunk) for chunk in chunks]):
            for key, o in fut.result():
                record(key, o)


def _eval_manifest(out: Path, actor_name: str, identity: dict, policy_rec: dict | None, table: dict, device: str,
                   frame_keys: list) -> dict:
    """The finished evaluation's manifest: its identity, the policy file, the table, and its
    outputs (results.json and each saved episode's frames and record)."""
    from mvpdata.core.manifest import file_record, new_manifest

    man = new_manifest("eval", {"policy": actor_name, **identity, "device": str(device)}, seed=identity["seed"],
                       source={"kind": "policy", "path": actor_name})
    man["identity"] = identity
    if policy_rec is not None:
        man["inputs"] = [{"path": actor_name, **policy_rec}]
    man["summary"] = {"table": table}
    man["outputs"] = {"results.json": file_record(out / "results.json")}
    for key in frame_keys:
        for name in (f"frames/{key[0]}-{key[2]}.png", f"frames/{key[0]}-{key[2]}.npz"):
            if (out / name).is_file() and not (out / name).is_symlink():  # a planted link is no output of ours
                man["outputs"][name] = file_record(out / name, name)
    return man


def _title(actor_name: str, params: EvalParams, perturb: str | None) -> str:
    """success.png's title: the actor, the episodes, and what was changed."""
    return (f"{actor_name}: {params.episodes} episodes per task" + (f", {perturb}" if perturb else "")
            + (", told another variation's instruction" if params.instruction == "swapped" else "")
            + (", the time input held at 0" if params.time == "zero" else ""))


def _frames_folder(frames_dir: Path) -> None:
    """out/frames made, refused where a link or a file stands at its name."""
    if frames_dir.is_symlink() or (frames_dir.exists() and not frames_dir.is_dir()):
        raise ValueError(f"{frames_dir}: is a link or a file, where eval keeps its frames; remove it")
    frames_dir.mkdir(exist_ok=True)


def evaluate(policy: str | Path | None, out: str | Path, *, tasks: list[str], params: EvalParams = EvalParams(),
             expert: bool = False, episodes_of: str | Path | None = None, device: str = "cpu", overwrite: bool = False,
             progress: bool = True, clip_weights: str | Path | None = None, clip_vocab: str | Path | None = None,
             workers: int = 1, batch: int = 1, save_frames: int = 0) -> dict:
    """Evaluate a policy (or, expert=True, the scripted experts) closed loop; returns the manifest.

    instruction "swapped" tells each episode's actor the instruction of another variation of its
    task (swapped_variation) and judges it by its own: a policy that follows the words goes to the
    other target and fails, one that ignores them succeeds as often as told rightly. The drop
    from the "own" evaluation of the same episodes is the grounding (docs/policy.md).

    workers > 1 runs episodes in that many processes (one thread each; the policy loaded in each):
    the episodes and results.json are the same for any number.

    batch B > 1 runs a policy's episodes B at a time in lockstep, each step one forward of B rows
    (EpisodeRunner.run); it composes with workers. A forward's rows differ from a one-row
    forward's in the last bits, so an action can differ by a pixel or a bin: B enters the
    evaluation's identity (when not 1), and for a given B results.json is the same for any number
    of workers and any resumption (PolicyActor).

    With expert=True and oracle_size S, the experts' actions go through the policy's action
    representation at S x S views first (OracleActor): the success a perfect policy would reach.
    With episodes_of (a demos store), the episodes are that store's (their tasks, variations and
    seeds, of the train split) instead of the test split's: whether a policy can reproduce the
    episodes it was trained on; `tasks` then selects among them (empty: all) and `episodes` is
    the most taken per task.

    save_frames N: the first N episodes of each task also keep their front camera at each step and
    at the end, one PNG each in out/frames/<task>-<seed>.png (`mvpdata browse` shows them,
    failures first); N enters the identity when not 0.

    Like every stage: a finished evaluation of the same policy file and settings is left as it is;
    an interrupted one resumes (episodes already in out/results.jsonl are not run again); one made
    with another policy or settings is refused without overwrite."""
    from tqdm import tqdm

    from mvpdata.core.manifest import file_record
    from mvpdata.core.outputs import check_input, finish_output, mark_kept, prepare_output
    from mvpdata.core.runtime import check_device

    out = Path(out)
    check_device(device)
    perturb = _check_settings(tasks, params, expert, batch, save_frames)
    info: dict = {}
    if expert:
        actor_name, policy_rec = "expert" if params.oracle_size is None else \
            f"expert through {params.oracle_size} px actions", None
        batch = 1  # the experts read no cameras and have no forward to share
    else:
        from mvpdata.policies.rvt.files import POLICY_NAME, load_policy

        path = Path(policy)
        model, info = load_policy(path)
        embed = policy_text_encoder(info, clip_weights, clip_vocab)
        actor_name = str(path)
        policy_rec = file_record(path if path.is_file() else path / POLICY_NAME)
    if episodes_of is not None:
        check_input(episodes_of, "demos store")  # its episodes are replayed: a damaged store is refused
        plan = demo_episodes(episodes_of, tasks, params.episodes)
        tasks = sorted({t for t, _, _ in plan})
    else:
        plan = episode_plan(tasks, params.episodes, params.seed, params.split)
    identity = eval_identity(params, perturb, None if policy_rec is None else policy_rec["sha256"], expert, tasks, plan,
                             episodes_of, batch, save_frames)
    frame_keys = frame_episodes(plan, save_frames)
    inputs = [Path(p) for p in (policy, episodes_of, clip_weights, clip_vocab) if p]
    done_man = prepare_output(out, identity, overwrite=overwrite, inputs=inputs, stage="eval", create=lambda: out.mkdir(parents=True))
    if done_man is not None:
        return done_man
    log = out / "results.jsonl"
    if frame_keys:
        _frames_folder(out / "frames")
    done = _finished_episodes(log)
    spec = {"policy": None if expert else str(policy), "expert": expert, "oracle_size": params.oracle_size,
            "device": str(device), "max_steps": params.max_steps, "perturb": perturb, "split": identity["split"],
            "instruction": params.instruction, "time": params.time, "batch": batch, "frame_keys": frame_keys,
            "frames_dir": str(out / "frames"), "clip_weights": clip_weights and str(clip_weights),
            "clip_vocab": clip_vocab and str(clip_vocab)}
    todo = [key for key in plan if key not in done]
    with open_append(log) as f, tqdm(total=len(plan), initial=len(plan) - len(todo), desc="eval", unit="episode",
                                   disable=not progress) as bar:
        fresh = {}

        def record(key, o: EpisodeOutcome) -> None:
            f.write(json.dumps(asdict(o)) + "\n")
            f.flush()
            mark_kept(out)
            fresh[key] = o
            bar.update(1)

        if workers > 1 and len(todo) > 1:
            _run_in_processes(spec, todo, workers, batch, record)
        else:
            EpisodeRunner(spec, model if not expert else None, info, embed if not expert else None).run(todo, record)
        outcomes = [done[key] if key in done else fresh[key] for key in plan]
    table = success_table(outcomes)
    atomic_write(out / "results.json", json.dumps({"table": table, "episodes": [asdict(o) for o in outcomes]}, indent=1))
    plot_success(table, out / "success.png", title=_title(actor_name, params, perturb))
    return finish_output(out, _eval_manifest(out, actor_name, identity, policy_rec, table, device, frame_keys))
