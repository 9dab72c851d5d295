"""push_buttons: push the buttons of the named colours, in order (RLBench: 1 to 3 buttons)."""

from __future__ import annotations


from mvpdata.sim.scene import TABLE_TOP_Z, Scene
from mvpdata.sim.tasks.base import COLOUR_NAMES, COLOURS, DOWN, Episode, Task, free_spots

BUTTON_TRAVEL = 0.012
PRESSED = 0.007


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
        colours = [COLOUR_NAMES[(variation // 3 + 7 * k) % len(COLOUR_NAMES)] for k in range(3)]
        spots = free_spots(rng, 3, x=(0.05, 0.4), y=(-0.25, 0.25), min_dist=0.12)
        buttons = [make_button(scene, xy, COLOURS[c], scene.scales["mo"]) for xy, c in zip(spots, colours)]
        targets = colours[:count]
        text = "push the " + (targets[0] if count == 1 else ", then the ".join(targets)) + " button"
        ep = Episode(variation=variation, instruction=text, bodies={"buttons": buttons},
                     info={"colours": colours, "targets": targets, "order": [], "scale": scene.scales["mo"]})
        scene.bodies.update(ep.bodies)
        return ep

    def on_frame(self, scene, ep):
        import pybullet as p

        for k, b in enumerate(ep.bodies["buttons"]):
            if k not in ep.info["order"] and p.getJointState(b, 0, physicsClientId=scene.client)[0] < -PRESSED:
                ep.info["order"].append(k)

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
        return ep.info["order"] == [ep.info["colours"].index(c) for c in ep.info["targets"]]
