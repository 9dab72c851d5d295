"""What a task is: a scene set-up drawn from an RNG, an instruction, a scripted expert, a success
check on the simulator state. Objects are built from primitives here (no assets to download)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# RLBench's colour names and RGB values live in the contract (the text encoders read them too).
from mvpdata.contract import COLOUR_NAMES, COLOURS  # noqa: F401
from mvpdata.sim.scene import TABLE_TOP_Z, Scene

#: The gripper pointing straight down, fingers along y (quaternion xyzw).
DOWN = (1.0, 0.0, 0.0, 0.0)


@dataclass
class Episode:
    """What set-up drew: the variation, its instruction, the bodies that matter and their roles.

    descriptions: every phrasing RLBench's task gives this variation, in RLBench's order (its
    init_episode's return); instruction is the first, the one RVT trains and evaluates on
    (rvt/utils/dataset.py reads descs[0], rvt/utils/custom_rlbench_env.py desc[0])."""

    variation: int
    instruction: str
    bodies: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)
    descriptions: list = field(default_factory=list)


class Task:
    """Base class. name: RLBench's task name; n_variations: how many variations it has.

    For COLOSSEUM's perturbations (mvpdata.sim.perturb): manipulated and receivers name the
    episode's bodies that are the manipulated (MO) and receiving (RO) objects, colour_cues those
    whose colour the instruction names, scalable the roles ("mo", "ro") whose size set-up reads
    from scene.scales (and the expert copes with)."""

    name: str = ""
    n_variations: int = 1
    manipulated: tuple[str, ...] = ()
    receivers: tuple[str, ...] = ()
    colour_cues: tuple[str, ...] = ()
    scalable: tuple[str, ...] = ()

    def setup(self, scene: Scene, rng: np.random.Generator, variation: int) -> Episode:
        raise NotImplementedError

    def expert(self, scene: Scene, ep: Episode) -> list[tuple]:
        """Keyframe actions (pos, quat, gripper_open, ignore_collisions) that solve the episode."""
        raise NotImplementedError

    def success(self, scene: Scene, ep: Episode) -> bool:
        raise NotImplementedError

    def keep_clear(self, scene: Scene, ep: Episode) -> list[tuple[np.ndarray, np.ndarray]]:
        """Table regions (xy lower, upper corners, m) the expert's tool sweeps through beyond the
        task's bodies: COLOSSEUM's distractors are kept out of them as out of the bodies' boxes."""
        return []

    def on_frame(self, scene: Scene, ep: Episode) -> None:
        """Called after every simulated frame: tasks whose success is an event (a button pressed)
        record it here."""


def templates(phrasings, *words) -> list[str]:
    """RLBench's instruction templates filled in: each phrasing's {} replaced by words, in order."""
    return [t.format(*words) for t in phrasings]


def add_box(scene: Scene, half_extents, pos, rgba, *, mass: float = 0.1, yaw: float = 0.0, friction: float = 1.0) -> int:
    import pybullet as p

    cid = scene.client
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half_extents, physicsClientId=cid)
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half_extents, rgbaColor=rgba, physicsClientId=cid)
    body = p.createMultiBody(mass, col, vis, basePosition=pos, baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)),
                             physicsClientId=cid)
    p.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=cid)
    return body


def _shape_arrays(scene: Scene, parts) -> tuple[int, int]:
    """Collision and visual shapes of a compound of boxes: parts = [(half_extents, offset, rgba)]
    with offsets in the body frame (metres); a fourth item False makes a box visual only."""
    import pybullet as p

    cid = scene.client
    solid = [pt for pt in parts if len(pt) < 4 or pt[3]]
    col = -1
    if solid:
        col = p.createCollisionShapeArray([p.GEOM_BOX] * len(solid), halfExtents=[pt[0] for pt in solid],
                                          collisionFramePositions=[pt[1] for pt in solid], physicsClientId=cid)
    vis = p.createVisualShapeArray([p.GEOM_BOX] * len(parts), halfExtents=[pt[0] for pt in parts],
                                   visualFramePositions=[pt[1] for pt in parts], rgbaColors=[pt[2] for pt in parts],
                                   physicsClientId=cid)
    return col, vis


def add_compound(scene: Scene, parts, pos, *, mass: float = 0.0, yaw: float = 0.0, friction: float = 1.0,
                 links: list[dict] | None = None) -> int:
    """A body made of boxes: parts = [(half_extents, offset, rgba)], optionally with links, each a
    dict of parts, mass, offset (of its joint from the base, in the base frame), joint
    ("prismatic" or "revolute"), axis (in the base frame), lower, upper (joint limits) and
    friction_force (N or N m held against motion, as a joint's friction)."""
    import pybullet as p

    cid = scene.client
    col, vis = _shape_arrays(scene, parts)
    links = links or []
    shapes = [_shape_arrays(scene, ln["parts"]) for ln in links]
    kinds = {"prismatic": p.JOINT_PRISMATIC, "revolute": p.JOINT_REVOLUTE}
    body = p.createMultiBody(
        mass, col, vis, basePosition=pos, baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)),
        linkMasses=[ln["mass"] for ln in links], linkCollisionShapeIndices=[c for c, _ in shapes],
        linkVisualShapeIndices=[v for _, v in shapes], linkPositions=[ln["offset"] for ln in links],
        linkOrientations=[(0, 0, 0, 1)] * len(links), linkInertialFramePositions=[(0, 0, 0)] * len(links),
        linkInertialFrameOrientations=[(0, 0, 0, 1)] * len(links), linkParentIndices=[0] * len(links),
        linkJointTypes=[kinds[ln["joint"]] for ln in links], linkJointAxis=[ln["axis"] for ln in links],
        physicsClientId=cid)
    p.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=cid)
    for j, ln in enumerate(links):
        p.changeDynamics(body, j, jointLowerLimit=ln["lower"], jointUpperLimit=ln["upper"], lateralFriction=friction,
                         physicsClientId=cid)
        # joint friction: a velocity motor holding zero velocity with a small force
        p.setJointMotorControl2(body, j, p.VELOCITY_CONTROL, targetVelocity=0.0, force=ln.get("friction_force", 1.0),
                                physicsClientId=cid)
    return body


def add_marker(scene: Scene, half_extents, pos, rgba, *, yaw: float = 0.0) -> int:
    """A visual-only box (no collision): a target area drawn on the table."""
    import pybullet as p

    cid = scene.client
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half_extents, rgbaColor=rgba, physicsClientId=cid)
    return p.createMultiBody(0, -1, vis, basePosition=pos, baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)),
                             physicsClientId=cid)


def body_pose(scene: Scene, body: int) -> tuple[np.ndarray, float]:
    """A body's base position (3,) and yaw (rad)."""
    import pybullet as p

    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=scene.client)
    return np.asarray(pos), float(p.getEulerFromQuaternion(orn)[2])


def grasped_bodies(scene: Scene) -> set[int]:
    """The bodies the gripper holds: those both fingers touch (pybullet's contacts). RLBench's
    NothingGrasped condition, in the simulator's own terms, is `not grasped_bodies(scene)`."""
    import pybullet as p

    from mvpdata.sim.scene import FINGER_JOINTS

    touched = [{c[2] for c in p.getContactPoints(bodyA=scene.robot, linkIndexA=link, physicsClientId=scene.client)
                if c[2] != scene.robot} for link in FINGER_JOINTS]
    return touched[0] & touched[1]


def rot2(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def free_spots(rng: np.random.Generator, n: int, *, x=(0.0, 0.45), y=(-0.3, 0.3), min_dist: float = 0.1) -> np.ndarray:
    """n table-top (x, y) positions at least min_dist apart (rejection sampling)."""
    out: list[np.ndarray] = []
    for _ in range(1000):
        c = np.array([rng.uniform(*x), rng.uniform(*y)])
        if all(np.linalg.norm(c - o) >= min_dist for o in out):
            out.append(c)
            if len(out) == n:
                return np.array(out)
    raise RuntimeError(f"no room for {n} objects")


def table_z(height: float) -> float:
    return TABLE_TOP_Z + height


def symmetric_yaw(yaw: float) -> float:
    """The same two-finger grasp turned by a half turn if that keeps the wrist nearer its middle:
    yaw wrapped into [-pi/2, pi/2)."""
    return float((yaw + np.pi / 2) % np.pi - np.pi / 2)


def down_quat(yaw: float) -> tuple:
    """The gripper pointing down, turned by yaw about the vertical (quaternion xyzw)."""
    import pybullet as p

    return p.getQuaternionFromEuler((np.pi, 0.0, yaw))


def pick_and_place(grasp, yaw: float, place, *, lift: float = 0.15, place_yaw: float = 0.0,
                   compact: bool = False) -> list[tuple]:
    """Keyframe actions that pick an object at grasp (x, y, z of the grasp point, turned by yaw)
    and set it down with the grasp point at place: approach, grasp, close, lift, carry, lower,
    open, retreat. Carrying ignores collisions, as RLBench's experts do. compact: six keyframes,
    the fingers closing at the end of the move to the grasp and opening at the end of the move
    to the place (the controller moves, then works the gripper), as RLBench's waypoints do: what
    lets stack_blocks' four blocks fit eval's 25 steps with the blocks let go."""
    q, qp = down_quat(yaw), down_quat(place_yaw)
    above = (grasp[0], grasp[1], TABLE_TOP_Z + lift)
    over = (place[0], place[1], place[2] + 0.12)
    if compact:
        return [(above, q, True, False), (tuple(grasp), q, False, False), (above, q, False, True),
                (over, qp, False, True), (tuple(place), qp, True, False), (over, qp, True, True)]
    return [(above, q, True, False), (tuple(grasp), q, True, False), (tuple(grasp), q, False, False),
            (above, q, False, True), (over, qp, False, True), (tuple(place), qp, False, False),
            (tuple(place), qp, True, False), (over, qp, True, True)]


def tool_actions(grasp_xy, z_grasp: float, q_grasp, start, end, z_work: float, q_work, *, lift: float,
                 moves: int = 3) -> list[tuple]:
    """Keyframe actions that use a tool lying on the table (a stick, a broom): above its grasp
    point (xy, m), down and close, lift to z = lift, carry (turned to q_work) over start, lower to
    z_work, then `moves` straight moves to end. Carrying ignores collisions, as RLBench's experts do."""
    g = (grasp_xy[0], grasp_xy[1])
    start, end = np.asarray(start), np.asarray(end)
    acts = [((*g, lift), q_grasp, True, False), ((*g, z_grasp), q_grasp, False, False),
            ((*g, lift), q_grasp, False, True), ((start[0], start[1], lift), q_work, False, True),
            ((start[0], start[1], z_work), q_work, False, False)]
    for k in range(1, moves + 1):
        xy = start + k / moves * (end - start)
        acts.append(((xy[0], xy[1], z_work), q_work, False, False))
    return acts
