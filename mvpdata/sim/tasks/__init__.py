"""The task suite: RLBench's names, rebuilt in pybullet from primitives."""

from mvpdata.sim.tasks.base import Episode, Task
from mvpdata.sim.tasks.push_buttons import PushButtons

TASKS: dict[str, type[Task]] = {t.name: t for t in (PushButtons,)}


def get_task(name: str) -> Task:
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; known: {', '.join(sorted(TASKS))}")
    return TASKS[name]()


__all__ = ["TASKS", "Task", "Episode", "get_task"]
