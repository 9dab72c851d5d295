"""push_buttons: push the buttons of the named colours, in order (RLBench: 1 to 3 buttons).

As RLBench's: variation v pushes 1 + v % 3 buttons whose colours are the (v // 3)-th ordered
triple of its 18 colours (red and lime left out: they mark a pressed button there), the buttons
not to push get colours not among the targets; 50 variations. Success: each target's joint moved
more than 1 mm (PerAct's fork; stepjam's has 3 mm), in the named order (a ConditionSet with
order_matters: a target counts once the ones before it have), other buttons free to be pressed
(rlbench/tasks/push_buttons.py, rlbench/backend/conditions.py)."""

from __future__ import annotations

import itertools

from mvpdata.contract import COLOURS
from mvpdata.sim.scene import TABLE_TOP_Z, Scene
from mvpdata.sim.tasks.base import DOWN, Episode, Task, free_spots

BUTTON_TRAVEL = 0.012
#: PerAct's fork: JointCondition(target_button_joint, 0.001) (stepjam's RLBench: 0.003)
PRESSED = 0.001
#: RLBench's push_buttons colours (its own list: rlbench/tasks/push_buttons.py)
BUTTON_COLOURS = ("maroon", "green", "blue", "navy", "yellow", "cyan", "magenta", "silver", "gray", "orange", "olive",
                  "purple", "teal", "azure", "violet", "rose", "black", "white")
#: The first 17 ordered triples are all the 50 variations use: itertools.permutations' order
TRIPLES = list(itertools.islice(itertools.permutations(BUTTON_COLOURS, 3), 17))
TEMPLATES = ("push the {0} button", "press the {0} button", "push down the button with the {0} base")
THEN = (", then push the {0} button", ", then press the {0} button", ", then the {0} one")


def make_button(scene: Scene, xy, rgb, scale: float = 1.0) -> int:
    """A grey housing with a coloured cap on a prismatic joint (a spring: it pushes back up); its
    cap's top is cap_top(scale) above the table. The travel does not scale."""
    import pybullet as p

    cid = scene.client
    base_col = p.createCollisionShape(p.GEOM_CYLINDER, radius=0.035 * scale, height=0.02 * scale, physicsClientId=cid)
    base_vis = p.createVisualShape(p.GEOM_CYLINDER, radius=0.035 * scale, length=0.02 * scale,
                                   rgbaColor=(0.3, 0.3, 0.3, 1), physicsClientId=cid)
    cap_col = p.createCollisionShape(p.GEOM_CYLINDER, radius=0.022 * scale, height=0.02 * scale, physicsClientId=cid)
    cap_vis = p.createVisualShape(p.GEOM_CYLINDER, radius=0.022 * scale, length=0.02 * scale, rgbaColor=(*rgb, 1),
                                  physicsClientId=cid)
    body = p.createMultiBody(
        0, base_col, base_vis, basePosition=(xy[0], xy[1], TABLE_TOP_Z + 0.01 * scale),
        linkMasses=[0.02], linkCollisionShapeIndices=[cap_col], linkVisualShapeIndices=[cap_vis],
        linkPositions=[(0, 0, 0.018 * scale)], linkOrientations=[(0, 0, 0, 1)], linkInertialFramePositions=[(0, 0, 0)],
        linkInertialFrameOrientations=[(0, 0, 0, 1)], linkParentIndices=[0], linkJointTypes=[p.JOINT_PRISMATIC],
        linkJointAxis=[(0, 0, 1)], physicsClientId=cid)
    p.changeDynamics(body, 0, jointLowerLimit=-BUTTON_TRAVEL, jointUpperLimit=0.0, physicsClientId=cid)
    # a spring: a position motor towards the rest height with a small force
    p.setJointMotorControl2(body, 0, p.POSITION_CONTROL, targetPosition=0.0, force=2.0, physicsClientId=cid)
    return body


def cap_top(scale: float = 1.0) -> float:
    return 0.038 * scale


class PushButtons(Task):
    name = "push_buttons"
    n_variations = 50  # RLBench: colour sequences of 1 to 3 buttons
    manipulated, receivers, colour_cues = ("buttons",), (), ("buttons",)
    scalable = ("mo",)

    def setup(self, scene, rng, variation):

        count = 1 + variation % 3
        triple = TRIPLES[(variation % 50) // 3]
        targets = list(triple[:count])
        spare = [c for c in BUTTON_COLOURS if c not in targets]
        colours = targets + [spare[i] for i in rng.choice(len(spare), size=3 - count, replace=False)]
        spots = free_spots(rng, 3, x=(0.05, 0.4), y=(-0.25, 0.25), min_dist=0.12)
        buttons = [make_button(scene, xy, COLOURS[c], scene.scales["mo"]) for xy, c in zip(spots, colours)]
        texts = [first.format(targets[0]) + "".join(then.format(c) for c in targets[1:])
                 for first, then in zip(TEMPLATES, THEN)]
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts, bodies={"buttons": buttons},
                     info={"colours": colours, "targets": targets, "done": 0, "scale": scene.scales["mo"]})
        scene.bodies.update(ep.bodies)
        return ep

    def on_frame(self, scene, ep):
        """RLBench's ordered ConditionSet, checked every frame: the next target counts once its
        joint is down by more than PRESSED."""
        import pybullet as p

        while ep.info["done"] < len(ep.info["targets"]):
            k = ep.info["colours"].index(ep.info["targets"][ep.info["done"]])
            if p.getJointState(ep.bodies["buttons"][k], 0, physicsClientId=scene.client)[0] >= -PRESSED:
                break
            ep.info["done"] += 1

    def expert(self, scene, ep):
        import pybullet as p

        actions = []
        for colour in ep.info["targets"]:
            k = ep.info["colours"].index(colour)
            pos, _ = p.getBasePositionAndOrientation(ep.bodies["buttons"][k], physicsClientId=scene.client)
            above = (pos[0], pos[1], TABLE_TOP_Z + 0.12)
            press = (pos[0], pos[1], TABLE_TOP_Z + cap_top(ep.info["scale"]) - 0.007)
            actions += [(above, DOWN, False, False), (press, DOWN, False, False), (above, DOWN, False, True)]
        return actions

    def success(self, scene, ep):
        return ep.info["done"] >= len(ep.info["targets"])
