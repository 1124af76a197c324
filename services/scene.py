"""The Foxglove scene of a world: robots (cylinders, heading arrows, names) coloured by status,
targets, obstacles and the arena walls, as one foxglove.SceneUpdate per message."""

from __future__ import annotations

import numpy as np
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from services.codecs import WORLD_FRAME, set_yaw
from services.keys import robot_name
from services.schemas import STATUS_ACTIVE, STATUS_ARRIVED, STATUS_COLLIDED, STATUS_LOST

_STATUS_COLORS = {STATUS_ACTIVE: (0.2, 0.5, 0.9, 0.9), STATUS_ARRIVED: (0.2, 0.7, 0.3, 0.9),
                  STATUS_COLLIDED: (0.9, 0.2, 0.2, 0.9), STATUS_LOST: (0.5, 0.5, 0.5, 0.9)}


def encode_scene(stamp: int, poses: np.ndarray, radii: np.ndarray, goals: np.ndarray, status: np.ndarray,
                 circles: np.ndarray, boxes: np.ndarray, arena_half_m: float, static: bool = True) -> bytes:
    """Robots always; targets, obstacles and walls only with `static` (Foxglove keeps entities
    until they are replaced, so the static ones need not be resent every step)."""
    upd = SceneUpdate()

    def entity(eid: str):
        e = upd.entities.add(id=eid, frame_id=WORLD_FRAME)
        e.timestamp.FromNanoseconds(int(stamp))
        return e

    def color(target, rgba):
        target.r, target.g, target.b, target.a = rgba

    robots = entity("robots")
    for i in range(poses.shape[0]):
        x, y, yaw = (float(v) for v in poses[i])
        c = robots.cylinders.add()
        c.pose.position.x, c.pose.position.y, c.pose.position.z = x, y, 0.1
        c.pose.orientation.w = 1.0
        c.size.x = c.size.y = 2.0 * float(radii[i])
        c.size.z = 0.2
        color(c.color, _STATUS_COLORS.get(int(status[i]), _STATUS_COLORS[STATUS_ACTIVE]))
        a = robots.arrows.add(shaft_length=float(radii[i]), shaft_diameter=0.04, head_length=0.08, head_diameter=0.1)
        a.pose.position.x, a.pose.position.y, a.pose.position.z = x, y, 0.22
        set_yaw(a.pose, yaw)
        color(a.color, (1.0, 1.0, 1.0, 1.0))
        t = robots.texts.add(text=robot_name(i), font_size=0.25, billboard=True)
        t.pose.position.x, t.pose.position.y, t.pose.position.z = x, y, 0.5
        t.pose.orientation.w = 1.0
        color(t.color, (1.0, 1.0, 1.0, 1.0))
    if not static:
        return upd.SerializeToString()
    targets = entity("targets")
    for i in range(goals.shape[0]):
        s = targets.spheres.add()
        s.pose.position.x, s.pose.position.y = float(goals[i, 0]), float(goals[i, 1])
        s.pose.orientation.w = 1.0
        s.size.x = s.size.y = s.size.z = 0.15
        color(s.color, (1.0, 0.8, 0.1, 0.9))
    obstacles = entity("obstacles")
    for cx, cy, r in np.asarray(circles).reshape(-1, 3):
        c = obstacles.cylinders.add()
        c.pose.position.x, c.pose.position.y, c.pose.position.z = float(cx), float(cy), 0.25
        c.pose.orientation.w = 1.0
        c.size.x = c.size.y = 2.0 * float(r)
        c.size.z = 0.5
        color(c.color, (0.4, 0.4, 0.4, 1.0))
    for cx, cy, hw, hh, ang in np.asarray(boxes).reshape(-1, 5):
        b = obstacles.cubes.add()
        b.pose.position.x, b.pose.position.y, b.pose.position.z = float(cx), float(cy), 0.25
        set_yaw(b.pose, float(ang))
        b.size.x, b.size.y, b.size.z = 2.0 * float(hw), 2.0 * float(hh), 0.5
        color(b.color, (0.4, 0.4, 0.4, 1.0))
    walls = obstacles.lines.add(type=1, thickness=0.05)  # LINE_LOOP
    walls.pose.orientation.w = 1.0
    h = float(arena_half_m)
    for px, py in ((-h, -h), (h, -h), (h, h), (-h, h)):
        walls.points.add(x=px, y=py, z=0.0)
    color(walls.color, (0.8, 0.8, 0.8, 1.0))
    return upd.SerializeToString()
