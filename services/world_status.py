"""What the world reports of its robots: each one's status code, and what a collision touched."""

from __future__ import annotations

import numpy as np

from services import messages as msg


def collision_detail(world, i: int, names: list[str], cmd: np.ndarray) -> dict:
    """What robot i touched (wall, obstacle, robots with their status), so a collision can be
    told apart: moving into a stopped (lost, arrived, collided) robot is the mover's policy."""
    st = world.state
    h = world.scenario.arena_half_m
    r = float(st.radius[i])
    hit: list = []
    if abs(st.x[i]) + r > h or abs(st.y[i]) + r > h:
        hit.append("wall")
    d = np.hypot(st.x - st.x[i], st.y - st.y[i])
    status = robot_status(st)
    for j in np.flatnonzero(d < st.radius + r):
        if j != i:
            hit.append({"robot": names[j], "status": msg.STATUS_NAMES[int(status[j])],
                        "cmd": [round(float(c), 3) for c in cmd[j]]})
    obstacles = world.scenario.obstacles
    circles = np.asarray(obstacles.circles).reshape(-1, 3)
    if circles.size and (np.hypot(circles[:, 0] - st.x[i], circles[:, 1] - st.y[i]) < circles[:, 2] + r).any():
        hit.append("obstacle")
    boxes = np.asarray(obstacles.boxes).reshape(-1, 5)
    if boxes.size:
        from hnrn_core.geometry import point_box_distance

        if (point_box_distance(st.x[i:i + 1], st.y[i:i + 1], boxes) < r).any():
            hit.append("obstacle")
    return {"hit": hit, "cmd": [round(float(c), 3) for c in cmd[i]], "x": round(float(st.x[i]), 3),
            "y": round(float(st.y[i]), 3)}


def robot_status(st) -> np.ndarray:
    """Per robot its status code (services/schemas.py STATUS_*): arrived, collided, lost or active."""
    s = np.zeros(st.n_robots, dtype=np.int64)
    s[st.lost] = msg.STATUS_LOST
    s[st.collided] = msg.STATUS_COLLIDED
    s[st.arrived] = msg.STATUS_ARRIVED
    return s
