"""Which episodes an evaluation runs: (task, variation, simulator seed) of a split's episodes
(episode_plan: "val" for choosing, "test" for reporting) or of a demos store's own
(demo_episodes), and the instruction a swapped episode is told (swapped_variation,
variation_instruction)."""

from __future__ import annotations

from pathlib import Path


def swapped_variation(variation: int, n_variations: int) -> int:
    """The variation whose instruction a swapped episode is told: half the variations on, so that
    it names another target (another colour in every colour task, another triple of buttons,
    another count of blocks' colour) rather than a neighbour that may share the first word."""
    return (variation + max(1, n_variations // 2)) % n_variations


def variation_instruction(task_name: str, seed: int, variation: int) -> str:
    """The instruction episode `seed` would have at `variation` (its scene set up and discarded)."""
    from mvpdata.sim.episode import setup_episode
    from mvpdata.sim.scene import make_scene
    from mvpdata.sim.tasks import get_task

    scene = make_scene()
    try:
        return setup_episode(scene, get_task(task_name), seed, variation)[0].instruction
    finally:
        scene.close()


def episode_plan(tasks: list[str], episodes: int, seed: int, split: str = "test") -> list[tuple[str, int, int]]:
    """(task, variation, simulator seed) of each evaluation episode: seeds of `split` ("val" for
    choosing, "test" for reporting; contract.EVAL_SPLITS), episode i of a task in variation
    i % its variations."""
    from mvpdata import contract

    if split not in contract.EVAL_SPLITS:
        raise ValueError(f"split {split!r}: eval draws from {' or '.join(contract.EVAL_SPLITS)} "
                         "(a demos store's own episodes: --episodes-of)")
    from mvpdata.sim.episode import episode_seed
    from mvpdata.sim.tasks import get_task

    plan = []
    for t in tasks:
        n_var = get_task(t).n_variations
        for i in range(episodes):
            plan.append((t, i % n_var, episode_seed(seed, split, t, i % n_var, i, 0)))
    return plan


def demo_episodes(demos: str | Path, tasks: list[str], most: int) -> list[tuple[str, int, int]]:
    """(task, variation, seed) of the successful episodes stored in a demos store (those a policy
    trains on), in store order: of the given tasks (all if empty), at most `most` per task."""
    from mvpdata.store.demos import open_demos

    plan, per_task = [], {}
    for meta in open_demos(demos).episodes:
        if meta.get("origin") == "rlbench":
            raise ValueError(f"{demos}: imported from RLBench ({meta.get('source')}): its episodes cannot be replayed "
                             "in mvpdata's pybullet suite")
        t = meta["task"]
        if not meta.get("success", False) or (tasks and t not in tasks) or per_task.get(t, 0) >= most:
            continue
        per_task[t] = per_task.get(t, 0) + 1
        plan.append((t, int(meta["variation"]), int(meta["seed"])))
    if not plan:
        raise ValueError(f"{demos}: no episodes of {', '.join(tasks) if tasks else 'any task'}")
    return plan
