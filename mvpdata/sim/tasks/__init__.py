"""The task suite: RLBench's names, rebuilt in pybullet from primitives."""

from mvpdata.sim.tasks.base import Episode, Task
from mvpdata.sim.tasks.close_jar import CloseJar
from mvpdata.sim.tasks.drawers import OpenDrawer, PutItemInDrawer
from mvpdata.sim.tasks.insert_onto_square_peg import InsertOntoSquarePeg
from mvpdata.sim.tasks.light_bulb_in import LightBulbIn
from mvpdata.sim.tasks.meat_off_grill import MeatOffGrill
from mvpdata.sim.tasks.place_cups import PlaceCups
from mvpdata.sim.tasks.place_shape_in_shape_sorter import PlaceShapeInShapeSorter
from mvpdata.sim.tasks.place_wine_at_rack_location import PlaceWineAtRackLocation
from mvpdata.sim.tasks.push_buttons import PushButtons
from mvpdata.sim.tasks.put_groceries_in_cupboard import PutGroceriesInCupboard
from mvpdata.sim.tasks.put_money_in_safe import PutMoneyInSafe
from mvpdata.sim.tasks.reach_and_drag import ReachAndDrag
from mvpdata.sim.tasks.slide_block_to_color_target import SlideBlockToColorTarget
from mvpdata.sim.tasks.stack_blocks import StackBlocks
from mvpdata.sim.tasks.stack_cups import StackCups
from mvpdata.sim.tasks.sweep_to_dustpan_of_size import SweepToDustpanOfSize
from mvpdata.sim.tasks.turn_tap import TurnTap

#: The suite's version: raised whenever a task's success rule or expert changes, so that what a
#: policy scored under one rule is never compared with another's. eval and collect-demos record it
#: in their outputs' identity (a rerun under a new version evaluates, or collects, again) and a
#: study record carries it.
#: 2: open_drawer, turn_tap and meat_off_grill judged by RLBench's own conditions; NothingGrasped
#:    added where RLBench has it (close_jar, stack_blocks, light_bulb_in, put_groceries_in_cupboard);
#:    docs/demos.md, "Success rules".
#: 3: RVT's 18 tasks (place_cups, place_shape_in_shape_sorter, put_money_in_safe, reach_and_drag,
#:    stack_cups, sweep_to_dustpan_of_size added); every task's phrasings as PerAct's fork gives them
#:    (Episode.descriptions); push_buttons' variations, instructions and rule as RLBench's (1 mm,
#:    in order), NothingGrasped for place_wine_at_rack_location, insert_onto_square_peg's ring down
#:    the spoke's lower half.
SUITE_VERSION = 3

TASKS: dict[str, type[Task]] = {t.name: t for t in (
    CloseJar, InsertOntoSquarePeg, LightBulbIn, MeatOffGrill, OpenDrawer, PlaceCups, PlaceShapeInShapeSorter, PlaceWineAtRackLocation, PushButtons,
    PutGroceriesInCupboard, PutItemInDrawer, PutMoneyInSafe, ReachAndDrag, SlideBlockToColorTarget, StackBlocks, StackCups, SweepToDustpanOfSize, TurnTap)}


def get_task(name: str) -> Task:
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; known: {', '.join(sorted(TASKS))}")
    return TASKS[name]()


__all__ = ["SUITE_VERSION", "TASKS", "Task", "Episode", "get_task"]
