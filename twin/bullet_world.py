"""Build a World's obstacles as static PyBullet bodies (extruded to `height`)."""
import logging
from typing import List

import numpy as np

from twin.polygon import triangulate
from twin.world import Box, Circle, Polygon, World

log = logging.getLogger(__name__)

OBSTACLE_HEIGHT_M = 0.5  # taller than any LiDAR mount, so every beam at mount height can hit it
# createCollisionShapeArray keeps at most 16 children (pybullet's MAX_COMPOUND_COLLISION_SHAPES) and
# silently drops the rest: larger chunks lost obstacles (tests/twin/test_worlds.py checks every one)
_COMPOUND_CHUNK = 16
CHUNK_CELL_M = 1.0  # circles are chunked in strips this wide along x, then along y
COMPOUND_ABOVE = 64  # more boxes (circles) than this are packed into compound bodies


def build_ground(client) -> int:
    shape = client.createCollisionShape(client.GEOM_PLANE)
    body = client.createMultiBody(0, shape)
    client.changeDynamics(body, -1, lateralFriction=1.0)
    return body


def build_obstacles(client, world: World, height: float = OBSTACLE_HEIGHT_M) -> List[int]:
    """Static bodies for every obstacle; returns their body ids.

    Circles are cylinders (collision: capsules, see below), boxes are boxes, polygons (convex or
    not) are split by ear clipping into triangles, each extruded as a convex prism. Many boxes (a
    map_server map) or circles (a BARN world) are packed into compound bodies of up to 16 each.
    """
    c = client
    ids: List[int] = []
    z = height / 2.0
    boxes = [o for o in world.obstacles if isinstance(o, Box)]
    circles = [o for o in world.obstacles if isinstance(o, Circle)]
    if len(circles) > COMPOUND_ABOVE:
        ids += _compound_circles(c, circles, height)
        circles = []
    for o in world.obstacles:
        if isinstance(o, Circle) and circles:
            # A vertical capsule whose straight part spans the whole obstacle height is, for z in
            # [0, height], exactly the cylinder, and Bullet handles it as a segment and a radius with
            # no extra collision margin. The caps stick out below the ground and above the top.
            shape = c.createCollisionShape(c.GEOM_CAPSULE, radius=o.radius, height=height)
            vis = c.createVisualShape(c.GEOM_CYLINDER, radius=o.radius, length=height, rgbaColor=[0.6, 0.3, 0.2, 1])
            ids.append(c.createMultiBody(0, shape, vis, basePosition=[o.center[0], o.center[1], z]))
        elif isinstance(o, Polygon):
            pts = np.asarray(o.points, dtype=np.float64)
            for tri in triangulate(pts):
                verts = [[pts[i, 0], pts[i, 1], zz] for zz in (0.0, height) for i in tri]
                shape = c.createCollisionShape(c.GEOM_MESH, vertices=verts)
                vis = c.createVisualShape(c.GEOM_MESH, vertices=verts, indices=_prism_indices(),
                                          rgbaColor=[0.3, 0.3, 0.6, 1])
                ids.append(c.createMultiBody(0, shape, vis))
    if len(boxes) <= COMPOUND_ABOVE:
        for o in boxes:
            half = [o.size[0] / 2.0, o.size[1] / 2.0, z]
            shape = c.createCollisionShape(c.GEOM_BOX, halfExtents=half)
            vis = c.createVisualShape(c.GEOM_BOX, halfExtents=half, rgbaColor=[0.5, 0.5, 0.5, 1])
            ids.append(c.createMultiBody(0, shape, vis, basePosition=[o.center[0], o.center[1], z],
                                         baseOrientation=c.getQuaternionFromEuler([0, 0, o.yaw])))
    else:
        for k in range(0, len(boxes), _COMPOUND_CHUNK):
            chunk = boxes[k:k + _COMPOUND_CHUNK]
            shape = c.createCollisionShapeArray(
                [c.GEOM_BOX] * len(chunk),
                halfExtents=[[o.size[0] / 2.0, o.size[1] / 2.0, z] for o in chunk],
                collisionFramePositions=[[o.center[0], o.center[1], z] for o in chunk],
                collisionFrameOrientations=[c.getQuaternionFromEuler([0, 0, o.yaw]) for o in chunk])
            ids.append(_checked(c, c.createMultiBody(0, shape), len(chunk)))
    log.debug("built %d obstacle bodies for world %r", len(ids), world.name)
    return ids


def _compound_circles(c, circles, height: float) -> List[int]:
    """Many circles (a BARN world) as compound bodies of up to _COMPOUND_CHUNK capsules each, in
    spatially sorted chunks: Bullet then tests the car and every ray against a few compound bounding
    boxes and their child trees instead of one broadphase entry per cylinder (docs/benchmarks.md)."""
    z = height / 2.0
    order = sorted(circles, key=lambda o: (round(o.center[0] / CHUNK_CELL_M), o.center[1]))
    ids = []
    for k in range(0, len(order), _COMPOUND_CHUNK):
        chunk = order[k:k + _COMPOUND_CHUNK]
        n = len(chunk)
        frames = [[o.center[0], o.center[1], z] for o in chunk]
        shape = c.createCollisionShapeArray([c.GEOM_CAPSULE] * n, radii=[o.radius for o in chunk],
                                            lengths=[height] * n, collisionFramePositions=frames)
        vis = c.createVisualShapeArray([c.GEOM_CYLINDER] * n, radii=[o.radius for o in chunk], lengths=[height] * n,
                                       visualFramePositions=frames)
        ids.append(_checked(c, c.createMultiBody(0, shape, vis), n))
    return ids


def _checked(c, body: int, children: int) -> int:
    if len(c.getCollisionShapeData(body, -1)) != children:
        raise RuntimeError(f"compound body {body}: pybullet kept {len(c.getCollisionShapeData(body, -1))} of "
                           f"{children} shapes")
    return body


def _prism_indices() -> List[int]:
    # vertices 0-2 bottom triangle, 3-5 top (CCW seen from above)
    faces = [(0, 2, 1), (3, 4, 5)]
    for a in range(3):
        b = (a + 1) % 3
        faces += [(a, b, b + 3), (a, b + 3, a + 3)]
    return [i for f in faces for i in f]

