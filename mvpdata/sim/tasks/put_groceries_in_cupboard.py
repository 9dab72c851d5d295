"""put_groceries_in_cupboard: put the named grocery item in the cupboard (RLBench: 9 items; here
three of them on the table each episode, the named one among them). RLBench's cupboard is a wall
cabinet entered from the front; here it is an open-topped cupboard on the table, entered from
above."""

from __future__ import annotations

from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import (
    Episode,
    Task,
    add_box,
    add_compound,
    body_pose,
    free_spots,
    pick_and_place,
    rot2,
    templates,
)

#: RLBench's nine groceries: half extents (m) and colour. Boxes, all graspable across their width.
GROCERIES = {
    "crackers": ((0.03, 0.012, 0.045), (0.85, 0.2, 0.1)), "chocolate jello": ((0.025, 0.012, 0.02), (0.45, 0.25, 0.1)),
    "strawberry jello": ((0.025, 0.012, 0.02), (0.9, 0.3, 0.4)), "soup": ((0.02, 0.02, 0.03), (0.8, 0.1, 0.1)),
    "tuna": ((0.025, 0.025, 0.012), (0.2, 0.4, 0.8)), "spam": ((0.028, 0.016, 0.022), (0.2, 0.3, 0.7)),
    "coffee": ((0.025, 0.025, 0.035), (0.35, 0.2, 0.1)), "mustard": ((0.022, 0.012, 0.045), (0.95, 0.85, 0.1)),
    "sugar": ((0.025, 0.015, 0.04), (0.95, 0.95, 0.95)),
}
NAMES = tuple(GROCERIES)
INNER = (0.08, 0.12)  # the cupboard's inner half depth and width
WALL_H, WALL = 0.05, 0.006


#: RLBench's phrasings (PerAct's fork, rlbench/tasks/put_groceries_in_cupboard.py), in its order; the first is RVT's.
TEMPLATES = ('put the {0} in the cupboard',
    'pick up the {0} and place it in the cupboard',
    'move the {0} to the bottom shelf',
    'put away the {0} in the cupboard')


class PutGroceriesInCupboard(Task):
    name = "put_groceries_in_cupboard"
    n_variations = 9
    manipulated, receivers = ("groceries",), ("cupboard",)

    def setup(self, scene, rng, variation):
        target = NAMES[variation % 9]
        others = [n for n in NAMES if n != target]
        names = [target] + [others[i] for i in rng.choice(len(others), 2, replace=False)]
        cx, cy = rng.uniform(0.3, 0.4), rng.uniform(-0.1, 0.1)
        cyaw = float(rng.uniform(-0.3, 0.3))
        colour = (0.6, 0.6, 0.65, 1.0)
        parts = [((INNER[0] + WALL, INNER[1] + WALL, 0.004), (0, 0, 0.004), colour)]
        parts += [((WALL / 2, INNER[1] + WALL, WALL_H / 2), (sx * (INNER[0] + WALL / 2), 0, WALL_H / 2), colour)
                  for sx in (-1, 1)]
        parts += [((INNER[0], WALL / 2, WALL_H / 2), (0, sy * (INNER[1] + WALL / 2), WALL_H / 2), colour)
                  for sy in (-1, 1)]
        cupboard = add_compound(scene, parts, (cx, cy, TABLE_TOP_Z), yaw=cyaw)
        # the groceries in a row in front of the cupboard (towards the robot), in random order
        spots = free_spots(rng, 3, x=(0.02, 0.16), y=(-0.3, 0.3), min_dist=0.11)
        items = []
        for (x, y), name in zip(spots, rng.permutation(names)):
            half, rgb = GROCERIES[str(name)]
            items.append((str(name), add_box(scene, half, (x, y, TABLE_TOP_Z + half[2]), (*rgb, 1.0), mass=0.05,
                                            yaw=float(rng.uniform(-0.6, 0.6)))))
        items.sort(key=lambda it: names.index(it[0]))  # the named item first
        texts = templates(TEMPLATES, target)
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"cupboard": cupboard, "groceries": [b for _, b in items]},
                     info={"target": target, "names": [n for n, _ in items]})
        scene.bodies.update(ep.bodies)
        return ep

    def expert(self, scene, ep):
        body = ep.bodies["groceries"][0]
        pos, yaw = body_pose(scene, body)
        half = GROCERIES[ep.info["target"]][0]
        cup, cyaw = body_pose(scene, ep.bodies["cupboard"])
        grasp = (pos[0], pos[1], pos[2] + min(half[2] * 0.5, 0.02))  # above its middle, below the palm
        drop = (cup[0], cup[1], TABLE_TOP_Z + 0.008 + half[2] + min(half[2] * 0.5, 0.02) + 0.01)
        # close across the item's thin side: its x half is the longer one
        return pick_and_place(grasp, yaw, drop, lift=0.25, place_yaw=cyaw)

    def success(self, scene, ep):
        pos, _ = body_pose(scene, ep.bodies["groceries"][0])
        cup, cyaw = body_pose(scene, ep.bodies["cupboard"])
        local = rot2(-cyaw) @ (pos[:2] - cup[:2])
        from mvpdata.sim.tasks.base import grasped_bodies

        # RLBench's put_groceries_in_cupboard: DetectedCondition and NothingGrasped (rlbench/tasks/put_groceries_in_cupboard.py)
        return bool(abs(local[0]) < INNER[0] and abs(local[1]) < INNER[1] and pos[2] < TABLE_TOP_Z + WALL_H + 0.05
                    and not grasped_bodies(scene))
