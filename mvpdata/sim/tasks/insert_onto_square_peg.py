"""insert_onto_square_peg: put the square ring on the peg of the named colour (RLBench: 20
colours; three pegs on a base, the other two of other colours)."""

from __future__ import annotations

import numpy as np

from mvpdata.contract import COLOUR_NAMES, COLOURS
from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import Episode, Task, add_compound, body_pose, pick_and_place, rot2, templates

RING_INNER, RING_WALL, RING_H = 0.035, 0.012, 0.016  # inner half width, wall thickness, half height
PEG_HALF, PEG_H = 0.01, 0.1
BASE_HALF = (0.05, 0.2, 0.008)
PEG_SPACING = 0.13


#: RLBench's phrasings (PerAct's fork, rlbench/tasks/insert_onto_square_peg.py), in its order; the first is RVT's.
TEMPLATES = ('put the ring on the {0} spoke',
    'slide the ring onto the {0} colored spoke',
    'place the ring onto the {0} spoke')


def ring_parts(rgba):
    c = RING_INNER + RING_WALL / 2
    long = RING_INNER + RING_WALL
    return [((RING_WALL / 2, long, RING_H), (sx * c, 0, 0), rgba) for sx in (-1, 1)] + \
           [((RING_INNER, RING_WALL / 2, RING_H), (0, sy * c, 0), rgba) for sy in (-1, 1)]


class InsertOntoSquarePeg(Task):
    name = "insert_onto_square_peg"
    n_variations = 20
    manipulated, receivers, colour_cues = ("ring",), ("base",), ("base",)

    def setup(self, scene, rng, variation):
        colour = COLOUR_NAMES[variation % len(COLOUR_NAMES)]
        others = [COLOUR_NAMES[(variation + k) % len(COLOUR_NAMES)] for k in (6, 13)]
        slot = int(rng.integers(3))  # which of the three pegs has the named colour
        colours = others[:slot] + [colour] + others[slot:]
        side = 1.0 if rng.random() < 0.5 else -1.0  # the base on one side, the ring on the other
        bx, by = rng.uniform(0.22, 0.32), side * rng.uniform(0.12, 0.22)
        byaw = float(np.pi / 2 + rng.uniform(-0.3, 0.3))  # its pegs in a row away from the robot
        parts = [(BASE_HALF, (0, 0, 0), (0.4, 0.3, 0.2, 1))]
        parts += [((PEG_HALF, PEG_HALF, PEG_H / 2), (0, (k - 1) * PEG_SPACING, BASE_HALF[2] + PEG_H / 2),
                   (*COLOURS[c], 1)) for k, c in enumerate(colours)]
        base = add_compound(scene, parts, (bx, by, TABLE_TOP_Z + BASE_HALF[2]), yaw=byaw)
        rx, ry = rng.uniform(0.12, 0.35), -side * rng.uniform(0.1, 0.25)
        ring = add_compound(scene, ring_parts((0.9, 0.9, 0.9, 1)), (rx, ry, TABLE_TOP_Z + RING_H), mass=0.04,
                            yaw=float(rng.uniform(-np.pi / 4, np.pi / 4)))
        texts = templates(TEMPLATES, colour)
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"base": base, "ring": ring}, info={"colour": colour, "slot": slot})
        scene.bodies.update(ep.bodies)
        return ep

    def _peg(self, scene, ep) -> np.ndarray:
        pos, yaw = body_pose(scene, ep.bodies["base"])
        return pos[:2] + rot2(yaw) @ np.array([0.0, (ep.info["slot"] - 1) * PEG_SPACING])

    def expert(self, scene, ep):
        pos, yaw = body_pose(scene, ep.bodies["ring"])
        # grasp the wall on the ring's +x side, closing across it (the fingers close along the
        # gripper's y axis, so the gripper turns a quarter from the ring)
        offset = rot2(yaw) @ np.array([RING_INNER + RING_WALL / 2, 0.0])
        grasp = (pos[0] + offset[0], pos[1] + offset[1], TABLE_TOP_Z + RING_H + 0.004)
        peg = self._peg(scene, ep)
        top = TABLE_TOP_Z + 2 * BASE_HALF[2]
        place = (peg[0] + offset[0], peg[1] + offset[1], top + 0.03 + RING_H)
        acts = pick_and_place(grasp, yaw + np.pi / 2, place, lift=0.25, place_yaw=yaw + np.pi / 2)
        # carry high enough to clear the pegs, then go down over the peg
        over = (place[0], place[1], top + PEG_H + 0.05)
        acts[4] = (over, acts[4][1], False, True)
        acts[7] = (over, acts[7][1], True, True)
        return acts

    def success(self, scene, ep):
        pos, _ = body_pose(scene, ep.bodies["ring"])
        peg = self._peg(scene, ep)
        top = TABLE_TOP_Z + 2 * BASE_HALF[2]
        # RLBench's: a ConditionSet of DetectedCondition(ring, success_detector0..3), four sensors
        # round the chosen spoke's foot (rlbench/tasks/insert_onto_square_peg.py): here the ring
        # round the spoke and down in its lower half
        return bool(np.hypot(pos[0] - peg[0], pos[1] - peg[1]) < RING_INNER - PEG_HALF and pos[2] < top + PEG_H / 2)
