"""place_shape_in_shape_sorter: put the named shape in the shape sorter (RLBench: 5 variations, the
cube, cylinder, triangular prism, star and moon, all five on the table).

The shapes are prisms of their outlines (collision: the outline's convex hull, as pybullet makes
a mesh's; drawn: the outline itself). The sorter is a box whose lid has five square holes in a
row, one a shape in RLBench's order, each with its shape drawn beside it; a hole is 6 cm across
and lets its shape through at any turn, where RLBench's holes are cut to each outline (so there
a shape goes in only turned to fit; RLBench's expert places it by a drop point of its own). The
expert picks the named shape and lets it go above its hole. RLBench's success:
DetectedCondition(the shape, the sensor inside the sorter), no NothingGrasped
(rlbench/tasks/place_shape_in_shape_sorter.py); here the shape's centre inside the sorter's box,
below its lid.
"""

from __future__ import annotations

import numpy as np

from mvpdata.sim.scene import TABLE_TOP_Z
from mvpdata.sim.tasks.base import (
    Episode,
    Task,
    add_compound,
    body_pose,
    free_spots,
    pick_and_place,
    rot2,
    symmetric_yaw,
    templates,
)

SHAPE_NAMES = ("cube", "cylinder", "triangular prism", "star", "moon")
SHAPE_H = 0.015  # half height of every shape
HOLE = 0.03  # half size of a hole
BAR = 0.01  # the lid between two holes
DEPTH = 0.05  # the sorter's half depth (x)
HEIGHT = 0.07  # the lid's top above the table
WALL = 0.005
TEMPLATES = ("put the {} in the shape sorter", "pick up the {} and put it in the sorter",
             "place the {} into its slot in the shape sorter", "slot the {} into the shape sorter")
COLOURS = {"cube": (0.9, 0.2, 0.2), "cylinder": (0.2, 0.7, 0.2), "triangular prism": (0.2, 0.3, 0.9),
           "star": (0.95, 0.8, 0.1), "moon": (0.7, 0.3, 0.8)}
SORTER_RGBA = (0.85, 0.85, 0.8, 1.0)
#: The turn that maps each outline onto itself (the moon's grasp has the gripper's half turn).
SYMMETRY = {"cube": np.pi / 2, "cylinder": 2 * np.pi / 24, "triangular prism": 2 * np.pi / 3, "star": 2 * np.pi / 5,
            "moon": np.pi}


def _circle(r: float, n: int, start: float = 0.0, centre=(0.0, 0.0)) -> np.ndarray:
    a = start + np.arange(n) * 2 * np.pi / n
    return np.stack([centre[0] + r * np.cos(a), centre[1] + r * np.sin(a)], axis=1)


def outline(name: str, scale: float = 1.0) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    """A shape's outline (N, 2) in metres and the triangles (index triples) that fill it."""
    if name == "cube":
        pts = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * 0.015
    elif name == "cylinder":
        pts = _circle(0.018, 24)
    elif name == "triangular prism":
        pts = _circle(0.022, 3, np.pi / 2)
    elif name == "star":
        pts = np.array([(0.022 if k % 2 == 0 else 0.01) * np.array([np.cos(a), np.sin(a)])
                        for k, a in enumerate(np.pi / 2 + np.arange(10) * np.pi / 5)])
    elif name == "moon":  # a disc of 2 cm less a disc of 1.6 cm 1.2 cm off: they cross at (0.012, +-0.016)
        n = 12
        outer = [0.02 * np.array([np.cos(a), np.sin(a)]) for a in np.linspace(np.arctan2(0.016, 0.012),
                                                                              2 * np.pi - np.arctan2(0.016, 0.012), n)]
        inner = [np.array([0.012, 0.0]) + 0.016 * np.array([np.cos(a), np.sin(a)])
                 for a in np.linspace(np.pi / 2, 3 * np.pi / 2, n)]
        pts = np.array(outer + inner[::-1][1:-1])
        # a strip between the two arcs: outer k, k+1 and inner k, k+1 (inner k is point 2n-1-k)
        idx = lambda k: 0 if k == 0 else (n - 1 if k == n - 1 else 2 * n - 2 - k)  # noqa: E731
        tris = []
        for k in range(n - 1):
            tris += [(k, k + 1, idx(k + 1)), (k, idx(k + 1), idx(k))]
        tris = [t for t in tris if len(set(t)) == 3]
        return pts * scale, tris
    else:
        raise ValueError(f"unknown shape {name!r}")
    n = len(pts)
    # a fan from the centre (every outline but the moon's is star-shaped about it): the centre is point n
    return np.vstack([pts, [[0.0, 0.0]]]) * scale, [(n, k, (k + 1) % n) for k in range(n)]


def _prism_mesh(pts: np.ndarray, tris, half_h: float) -> tuple[list, list]:
    """Vertices and triangle indices of the prism of an outline: top, bottom, sides."""
    n = len(pts)
    verts = [(x, y, half_h) for x, y in pts] + [(x, y, -half_h) for x, y in pts]
    idx = []
    for a, b, c in tris:
        idx += [a, b, c, c + n, b + n, a + n]
    # the sides along the boundary (every point of the outline but a fan's centre)
    ring = [k for k in range(n) if not (k == n - 1 and np.allclose(pts[k], 0.0))]
    for i, k in enumerate(ring):
        m = ring[(i + 1) % len(ring)]
        idx += [k, m + n, m, k, k + n, m + n]
    return verts, idx


def add_shape(scene, name: str, pos, yaw: float, rgba, *, mass: float = 0.03, visual_only: bool = False,
              scale: float = 1.0, half_h: float = SHAPE_H) -> int:
    import pybullet as p

    cid = scene.client
    pts, tris = outline(name, scale)
    verts, idx = _prism_mesh(pts, tris, half_h)
    vis = p.createVisualShape(p.GEOM_MESH, vertices=verts, indices=idx, rgbaColor=rgba, physicsClientId=cid)
    col = -1 if visual_only else p.createCollisionShape(p.GEOM_MESH, vertices=verts, physicsClientId=cid)
    body = p.createMultiBody(0.0 if visual_only else mass, col, vis, basePosition=pos,
                             baseOrientation=p.getQuaternionFromEuler((0, 0, yaw)), physicsClientId=cid)
    if not visual_only:
        p.changeDynamics(body, -1, lateralFriction=1.0, physicsClientId=cid)
    return body


def hole_y(k: int) -> float:
    """The centre of hole k along the sorter's y axis."""
    return (k - 2) * (2 * HOLE + BAR)


def sorter_parts():
    """The sorter in its frame (z from the table): walls, and the lid as bars around five holes."""
    half_w = 2.5 * (2 * HOLE + BAR) + BAR / 2
    t = WALL
    lid_z = HEIGHT - t
    parts = [((t, half_w, HEIGHT / 2), (sx * (DEPTH - t), 0.0, HEIGHT / 2), SORTER_RGBA) for sx in (-1, 1)]
    parts += [((DEPTH, t, HEIGHT / 2), (0.0, sy * (half_w - t), HEIGHT / 2), SORTER_RGBA) for sy in (-1, 1)]
    strip = (DEPTH - HOLE) / 2
    parts += [((strip, half_w, t), (sx * (HOLE + strip), 0.0, lid_z), SORTER_RGBA) for sx in (-1, 1)]
    for k in range(6):
        y = hole_y(k) - HOLE - BAR / 2
        parts.append(((HOLE, BAR / 2, t), (0.0, y, lid_z), SORTER_RGBA))
    return parts


class PlaceShapeInShapeSorter(Task):
    name = "place_shape_in_shape_sorter"
    n_variations = 5
    manipulated, receivers = ("shapes",), ("sorter",)
    scalable = ("mo",)  # the shapes (at 1.25 the star's hull, 2.75 cm round, still fits a 3 cm hole)

    def setup(self, scene, rng, variation):
        target = SHAPE_NAMES[variation % 5]
        sx, sy = rng.uniform(0.38, 0.44), rng.uniform(-0.05, 0.05)
        syaw = float(rng.uniform(-0.25, 0.25))
        sorter = add_compound(scene, sorter_parts(), (sx, sy, TABLE_TOP_Z), yaw=syaw)
        # each hole's shape drawn on the lid in front of it (towards the robot)
        for k, name in enumerate(SHAPE_NAMES):
            xy = np.array([sx, sy]) + rot2(syaw) @ np.array([-(HOLE + (DEPTH - HOLE) / 2), hole_y(k)])
            add_shape(scene, name, (xy[0], xy[1], TABLE_TOP_Z + HEIGHT + 0.0005), syaw, (0.15, 0.15, 0.15, 1.0),
                      visual_only=True, scale=0.45, half_h=0.0005)
        spots = free_spots(rng, 5, x=(0.05, 0.24), y=(-0.3, 0.3), min_dist=0.08)
        k = scene.scales["mo"]
        shapes = [add_shape(scene, name, (x, y, TABLE_TOP_Z + SHAPE_H * k), float(rng.uniform(-np.pi, np.pi)),
                            (*COLOURS[name], 1.0), scale=k, half_h=SHAPE_H * k) for (x, y), name in zip(spots, SHAPE_NAMES)]
        texts = templates(TEMPLATES, target)
        ep = Episode(variation=variation, instruction=texts[0], descriptions=texts,
                     bodies={"sorter": sorter, "shapes": shapes},
                     info={"target": target, "index": variation % 5, "scale": k})
        scene.bodies.update(ep.bodies)
        return ep

    def expert(self, scene, ep):
        k = ep.info["index"]
        pos, yaw = body_pose(scene, ep.bodies["shapes"][k])
        spos, syaw = body_pose(scene, ep.bodies["sorter"])
        hole = spos[:2] + rot2(syaw) @ np.array([0.0, hole_y(k)])
        # the grasp turned by the shape's symmetry as near the wrist's middle as it goes
        period = SYMMETRY[ep.info["target"]]
        grasp, g_yaw = pos[:2], float((yaw + period / 2) % period - period / 2)
        if ep.info["target"] == "moon":  # close across the moon's thick back (1.2 cm behind its centre), not its horns
            grasp = pos[:2] + rot2(yaw) @ np.array([-0.012 * ep.info["scale"], 0.0])
            g_yaw = symmetric_yaw(yaw + np.pi / 2)
        shift = grasp - pos[:2]  # the grasp point from the shape's centre, kept as it is carried
        drop = (hole[0] + shift[0], hole[1] + shift[1], TABLE_TOP_Z + HEIGHT + SHAPE_H * ep.info["scale"] + 0.012)
        acts = pick_and_place((grasp[0], grasp[1], pos[2] + 0.004), g_yaw, drop, lift=0.14, place_yaw=g_yaw, compact=True)
        return acts

    def success(self, scene, ep):
        pos, _ = body_pose(scene, ep.bodies["shapes"][ep.info["index"]])
        spos, syaw = body_pose(scene, ep.bodies["sorter"])
        local = rot2(-syaw) @ (pos[:2] - spos[:2])
        half_w = 2.5 * (2 * HOLE + BAR) + BAR / 2
        return bool(abs(local[0]) < DEPTH - WALL and abs(local[1]) < half_w - WALL and pos[2] < TABLE_TOP_Z + HEIGHT - WALL)
