"""place_wine_at_rack_location: put the wine bottle in the left, middle or right slot of the rack
(RLBench: 3 variations). RLBench's rack holds the bottle lying down; here the rack's slots are
upright holders (collars on a base) and the bottle goes in standing."""

from __future__ import annotations

import numpy as np

from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import Episode, Task, add_compound, body_pose, pick_and_place, rot2, templates

BOTTLE_R, BOTTLE_H = 0.028, 0.13  # body
NECK_R, NECK_H = 0.011, 0.05
SLOTS = ("left", "middle", "right")  # the rack's slots from +y to -y, seen from the robot
#: Variation v asks for LOCATIONS[v], in PerAct's fork's order (self.locations)
LOCATIONS = ("middle", "left", "right")
SLOT_SPACING = 0.11
HOLDER = 0.04  # a holder's inner half width
BASE_HALF = (0.06, 0.19, 0.006)
WOOD = (0.45, 0.3, 0.2, 1.0)


#: RLBench's phrasings (PerAct's fork, rlbench/tasks/place_wine_at_rack_location.py), in its order; the first is RVT's.
TEMPLATES = ('stack the wine bottle to the {0} of the rack',
    'slide the bottle onto the {0} part of the rack',
    'put the wine on the {0}',
    'leave the wine on the {0} section of the shelf',
    'grasp the bottle and put it away on the {0}')


def add_bottle(scene, xy) -> int:
    import pybullet as p

    cid = scene.client
    shapes = [p.GEOM_CYLINDER, p.GEOM_CYLINDER]
    radii, lengths = [BOTTLE_R, NECK_R], [BOTTLE_H, NECK_H]
    frames = [(0, 0, BOTTLE_H / 2), (0, 0, BOTTLE_H + NECK_H / 2)]
    col = p.createCollisionShapeArray(shapes, radii=radii, lengths=lengths, collisionFramePositions=frames,
                                      physicsClientId=cid)
    vis = p.createVisualShapeArray(shapes, radii=radii, lengths=lengths, visualFramePositions=frames,
                                   rgbaColors=[(0.1, 0.35, 0.15, 1), (0.1, 0.35, 0.15, 1)], physicsClientId=cid)
    body = p.createMultiBody(0.08, col, vis, basePosition=(xy[0], xy[1], TABLE_TOP_Z), physicsClientId=cid)
    p.changeDynamics(body, -1, lateralFriction=1.2, physicsClientId=cid)
    return body


def holder_parts(y: float):
    z = BASE_HALF[2] + 0.015
    wall = 0.005
    return ([((wall, HOLDER + 2 * wall, 0.015), (sx * (HOLDER + wall), y, z), WOOD) for sx in (-1, 1)]
            + [((HOLDER, wall, 0.015), (0, y + sy * (HOLDER + wall), z), WOOD) for sy in (-1, 1)])


class PlaceWineAtRackLocation(Task):
    name = "place_wine_at_rack_location"
    n_variations = 3
    manipulated, receivers = ("bottle",), ("rack",)

    def setup(self, scene, rng, variation):
        side = 1.0 if rng.random() < 0.5 else -1.0  # the rack on one side, the bottle on the other
        rx, ry = rng.uniform(0.22, 0.32), side * rng.uniform(0.1, 0.18)
        ryaw = float(rng.uniform(-0.3, 0.3))
        parts = [(BASE_HALF, (0, 0, 0), WOOD)]
        for k in range(3):  # left (+y), middle, right (-y) seen from the robot
            parts += holder_parts((1 - k) * SLOT_SPACING)
        rack = add_compound(scene, parts, (rx, ry, TABLE_TOP_Z + BASE_HALF[2]), yaw=ryaw)
        bottle = add_bottle(scene, (rng.uniform(0.1, 0.3), -side * rng.uniform(0.15, 0.25)))
        slot = SLOTS.index(LOCATIONS[variation % 3])
        texts = templates(TEMPLATES, SLOTS[slot])
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"rack": rack, "bottle": bottle}, info={"slot": slot})
        scene.bodies.update(ep.bodies)
        return ep

    def _slot(self, scene, ep) -> np.ndarray:
        pos, yaw = body_pose(scene, ep.bodies["rack"])
        return pos[:2] + rot2(yaw) @ np.array([0.0, (1 - ep.info["slot"]) * SLOT_SPACING])

    def expert(self, scene, ep):
        pos, _ = body_pose(scene, ep.bodies["bottle"])
        slot = self._slot(scene, ep)
        grip = BOTTLE_H + NECK_H * 0.6  # by the neck: the palm must clear the bottle
        floor = TABLE_TOP_Z + 2 * BASE_HALF[2]
        return pick_and_place((pos[0], pos[1], pos[2] + grip), 0.0, (slot[0], slot[1], floor + grip + 0.008), lift=0.3)

    def success(self, scene, ep):
        import pybullet as p

        pos, orn = p.getBasePositionAndOrientation(ep.bodies["bottle"], physicsClientId=scene.client)
        up = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)[:, 2]
        slot = self._slot(scene, ep)
        from mvpdata.sim.tasks.base import grasped_bodies

        # PerAct's fork: DetectedCondition(the bottle, the slot's sensor) and NothingGrasped
        # (rlbench/tasks/place_wine_at_rack_location.py, branch peract)
        return bool(np.hypot(pos[0] - slot[0], pos[1] - slot[1]) < HOLDER - BOTTLE_R + 0.005 and up[2] > 0.95
                    and pos[2] < TABLE_TOP_Z + 2 * BASE_HALF[2] + 0.01 and not grasped_bodies(scene))
