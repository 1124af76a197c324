"""The same world built in pybullet (DIRECT mode): the higher-fidelity cross-check of `World`.

`PyBulletWorld` is a `World` whose laser is pybullet's `rayTestBatch` and whose collisions are
Bullet contact queries. The state arrays, the commands, arrivals and the done rules are
`World`'s own; with the default kinematic base so is the unicycle integration (each step the
robots' bodies are placed at the integrated poses), so both backends step the same episode and
differ only in how they see and touch the geometry.

Bodies:
- robots: `assets/hnrn_burger.urdf` (a TurtleBot3-Burger-like base: cylinder hull of the robot
  radius, two wheels and a caster inside it), scaled per robot radius; the hull takes part in
  contacts, the laser does not see it;
- each robot also carries a "laser skin": a static triangle-mesh prism of its footprint that
  only rays see. Bullet ray-casts convex primitives with GJK to a 1 mm tolerance, which at
  grazing incidence puts ~8 % of beams more than 1e-3 m off; ray-triangle tests are exact, so
  a fine polygon (SKIN_SIDES) is what makes the two backends comparable beam by beam;
- walls, boxes and cylinders: static triangle-mesh prisms (exact for boxes, SKIN_SIDES-gons for
  cylinders), seen by the laser and touched by the hulls.

`base="wheeled"` is the dynamic option: a floor, gravity, and each command (v, w) turned into
wheel speeds (v -+ w b / 2) / r under a torque limit, simulated at 240 Hz; poses and velocities
are read back from Bullet, so trajectories follow the unicycle closely but not exactly (wheel
slip, acceleration limits). A robot that is done is pinned where it stopped.
"""

from __future__ import annotations

import math
from importlib import resources

import numpy as np

from hnrn_core import geometry
from hnrn_core.config import WorldConfig
from hnrn_core.scenarios.base import Scenario
from hnrn_core.world import World

URDF_NOMINAL_RADIUS_M = 0.225
"""Hull radius written in the URDF; other radii load it with globalScaling = r / 0.225."""
HULL_HEIGHT_M = 0.19
OBSTACLE_HEIGHT_M = 0.5
LASER_HEIGHT_FRACTION = 0.4
"""The scan plane sits at this fraction of the smallest robot's hull height."""
SKIN_SIDES = 256
"""Polygon sides of round shapes seen by the laser: radial error r (1 - cos(pi/n)) / 2 ~ 1e-5 m."""
RAY_START_MARGIN_M = 1e-7
CORNER_PIECE_M = 1e-3

# collision filter bits: rays carry group RAY_CALLER (Bullet's default filter) and mask SEEN
RAY_CALLER = 1
HULL = 2
SEEN = 4
SOLID = 8
FLOOR = 16
WHEEL = 32

BASES = ("kinematic", "wheeled")
WHEEL_RADIUS_M = 0.033
WHEEL_SEPARATION_M = 0.16
"""Nominal (radius 0.225 m) wheel geometry of the URDF; scaled with the robot."""
WHEEL_TORQUE_NM = 1.5
"""Motor torque limit of each wheel (a Dynamixel XL430 stalls at about 1.4 N m)."""
PHYSICS_HZ = 240
TOUCH_TOLERANCE_M = 1e-3
"""Wheeled base: bodies resting against each other are touching (Bullet keeps them ~0 apart)."""


def _edge_breaks(length: float, first_m: float = CORNER_PIECE_M) -> np.ndarray:
    """Break points in [0, 1] along an edge: pieces doubling from `first_m` at both ends.

    Bullet accepts a ray-triangle hit up to ~1e-4 x (the triangle's size) outside its edges
    (to close cracks between triangles), so a beam passing near a corner of a long face reads a
    phantom hit. Short pieces at the corners make that slack ~1e-4 x first_m there.
    """
    if length <= 10.0 * first_m:
        return np.array([0.0, 1.0])
    pts = [0.0]
    piece = first_m
    while pts[-1] + piece < length / 2:
        pts.append(pts[-1] + piece)
        piece *= 2.0
    half = np.array(pts) / length
    return np.unique(np.concatenate([half, 1.0 - half, [0.5, 1.0]]))


def _prism_mesh(polygon: np.ndarray, height: float) -> tuple[list, list]:
    """Vertices and triangle indices of a vertical prism over a convex CCW polygon (P, 2)."""
    ring = []
    p = polygon.shape[0]
    for k in range(p):
        a, b = polygon[k], polygon[(k + 1) % p]
        for f in _edge_breaks(float(np.hypot(*(b - a))))[:-1]:
            ring.append(a + f * (b - a))
    m = len(ring)
    verts = [[float(x), float(y), 0.0] for x, y in ring] + [[float(x), float(y), height] for x, y in ring]
    idx: list[int] = []
    for k in range(m):
        a, b = k, (k + 1) % m
        idx += [a, b, m + b, a, m + b, m + a]  # side
    for k in range(1, m - 1):
        idx += [0, k + 1, k, m, m + k, m + k + 1]  # bottom (down), top (up)
    return verts, idx


def circle_polygon(radius: float, sides: int = SKIN_SIDES) -> np.ndarray:
    """A regular polygon whose radial error against the circle is balanced (+-r(1-cos)/2)."""
    scale = 2.0 / (1.0 + math.cos(math.pi / sides))
    ang = 2.0 * math.pi * np.arange(sides) / sides
    return radius * scale * np.stack([np.cos(ang), np.sin(ang)], axis=1)


class PyBulletWorld(World):
    """pybullet backend with `World`'s interface: `.state`, `.step`, `.scans`, `.collisions`."""

    def __init__(self, scenario: Scenario, config: WorldConfig | None = None, base: str = "kinematic"):
        import pybullet  # imported here: the fast backend never pays for it

        if base not in BASES:
            raise ValueError(f"base must be one of {BASES}, got {base!r}")
        self.base = base
        self._p = pybullet
        self._client = pybullet.connect(pybullet.DIRECT)
        super().__init__(scenario, config)
        self._robots: list[int] = []
        self._skins: list[int] = []
        self._static: list[int] = []
        self._floor: int | None = None
        self._wheels: list[tuple[int, int]] = []
        self._pins: dict[int, int] = {}
        self._com: list[tuple] = []  # centre of mass in the base frame: Bullet's base pose is the COM's
        self._build()

    # ---- construction -------------------------------------------------------------------
    def _mesh_body(self, polygon: np.ndarray, height: float, group: int, mask: int, xy=(0.0, 0.0), yaw=0.0) -> int:
        p = self._p
        verts, idx = _prism_mesh(polygon, height)
        shape = p.createCollisionShape(p.GEOM_MESH, vertices=verts, indices=idx,
                                       flags=p.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=self._client)
        body = p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape,
                                 basePosition=[xy[0], xy[1], 0.0],
                                 baseOrientation=p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=self._client)
        p.setCollisionFilterGroupMask(body, -1, group, mask, physicsClientId=self._client)
        # Bullet's default trimesh margin (1 mm) would count a hull within 1 mm of a wall as touching
        p.changeDynamics(body, -1, collisionMargin=0.0, physicsClientId=self._client)
        return body

    def _build(self) -> None:
        p = self._p
        cid = self._client
        sc = self.scenario
        h = sc.arena_half_m
        t = 0.5  # wall half thickness, outside the arena
        walls = np.array([[0.0, h + t, h + 2 * t, t, 0.0], [0.0, -h - t, h + 2 * t, t, 0.0],
                          [h + t, 0.0, t, h + 2 * t, 0.0], [-h - t, 0.0, t, h + 2 * t, 0.0]])
        boxes = np.concatenate([walls, sc.obstacles.boxes])
        for corners in geometry.box_corners(boxes):
            self._static.append(self._mesh_body(corners, OBSTACLE_HEIGHT_M, SEEN | SOLID, RAY_CALLER | HULL))
        for cx, cy, r in sc.obstacles.circles:
            self._static.append(self._mesh_body(circle_polygon(r), OBSTACLE_HEIGHT_M, SEEN | SOLID, RAY_CALLER | HULL, (cx, cy)))
        urdf = str(resources.files("hnrn_core") / "assets" / "hnrn_burger.urdf")
        st = self.state
        for i in range(st.n_robots):
            scale = float(st.radius[i]) / URDF_NOMINAL_RADIUS_M
            body = p.loadURDF(urdf, [float(st.x[i]), float(st.y[i]), 0.0], globalScaling=scale,
                              flags=p.URDF_USE_IMPLICIT_CYLINDER, physicsClientId=cid)
            p.setCollisionFilterGroupMask(body, -1, HULL, HULL | SOLID, physicsClientId=cid)
            joints = {p.getJointInfo(body, j, physicsClientId=cid)[1].decode(): j
                      for j in range(p.getNumJoints(body, physicsClientId=cid))}
            for name, link in joints.items():
                if self.base == "kinematic":  # wheels and caster are inside the hull: they touch nothing
                    p.setCollisionFilterGroupMask(body, link, 0, 0, physicsClientId=cid)
                else:  # they touch the floor only; the caster slides
                    p.setCollisionFilterGroupMask(body, link, WHEEL, FLOOR, physicsClientId=cid)
                    p.changeDynamics(body, link, lateralFriction=0.0 if name == "caster_joint" else 1.0,
                                     physicsClientId=cid)
            self._wheels.append((joints["wheel_left_joint"], joints["wheel_right_joint"]))
            self._com.append(p.getDynamicsInfo(body, -1, physicsClientId=cid)[3])
            self._robots.append(body)
            skin = self._mesh_body(circle_polygon(float(st.radius[i])), HULL_HEIGHT_M * scale, SEEN, RAY_CALLER)
            self._skins.append(skin)
        self._laser_z = LASER_HEIGHT_FRACTION * HULL_HEIGHT_M * float(np.min(st.radius)) / URDF_NOMINAL_RADIUS_M
        self._skin_offset = st.radius * 2.0 / (1.0 + math.cos(math.pi / SKIN_SIDES)) + RAY_START_MARGIN_M
        if self.base == "wheeled":
            p.setGravity(0, 0, -9.81, physicsClientId=cid)
            p.setTimeStep(1.0 / PHYSICS_HZ, physicsClientId=cid)
            plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
            self._floor = p.createMultiBody(0.0, plane, physicsClientId=cid)
            p.setCollisionFilterGroupMask(self._floor, -1, FLOOR, WHEEL, physicsClientId=cid)
        self._place_bodies()

    # ---- keeping bodies at the state's poses ------------------------------------------
    def _com_pose(self, i: int) -> tuple[list, list]:
        """Bullet's base pose (the centre of mass) of robot i standing on the floor at its state pose."""
        st = self.state
        cx, cy, cz = self._com[i]
        c, s = math.cos(st.yaw[i]), math.sin(st.yaw[i])
        pos = [float(st.x[i] + c * cx - s * cy), float(st.y[i] + s * cx + c * cy), float(cz)]
        return pos, self._p.getQuaternionFromEuler([0.0, 0.0, float(st.yaw[i])])

    def _place_bodies(self) -> None:
        """Put every robot body (at rest) and skin at the state's pose."""
        p = self._p
        for i, body in enumerate(self._robots):
            p.resetBasePositionAndOrientation(body, *self._com_pose(i), physicsClientId=self._client)
            p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self._client)
            for j in self._wheels[i]:
                p.resetJointState(body, j, 0.0, 0.0, physicsClientId=self._client)
        self._sync()

    def _sync(self) -> None:
        """Follow the state: skins always; bodies too with the kinematic base (Bullet moves them otherwise)."""
        p = self._p
        st = self.state
        for i, (body, skin) in enumerate(zip(self._robots, self._skins)):
            if self.base == "kinematic":
                p.resetBasePositionAndOrientation(body, *self._com_pose(i), physicsClientId=self._client)
            q = p.getQuaternionFromEuler([0.0, 0.0, float(st.yaw[i])])
            p.resetBasePositionAndOrientation(skin, [float(st.x[i]), float(st.y[i]), 0.0], q, physicsClientId=self._client)

    def _advance(self, v: np.ndarray, w: np.ndarray) -> None:
        if self.base == "kinematic":
            return super()._advance(v, w)
        p = self._p
        cid = self._client
        st = self.state
        scale = st.radius / URDF_NOMINAL_RADIUS_M
        r_wheel, half_b = WHEEL_RADIUS_M * scale, 0.5 * WHEEL_SEPARATION_M * scale
        for i, body in enumerate(self._robots):
            if st.done[i] and i not in self._pins:
                pos, q = p.getBasePositionAndOrientation(body, physicsClientId=cid)
                self._pins[i] = p.createConstraint(body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos,
                                                   childFrameOrientation=q, physicsClientId=cid)
            left = (v[i] - w[i] * half_b[i]) / r_wheel[i]
            right = (v[i] + w[i] * half_b[i]) / r_wheel[i]
            torque = WHEEL_TORQUE_NM * scale[i] ** 3
            p.setJointMotorControlArray(body, list(self._wheels[i]), p.VELOCITY_CONTROL, targetVelocities=[left, right],
                                        forces=[torque, torque], physicsClientId=cid)
        for _ in range(int(round(self.config.dt_s * PHYSICS_HZ))):
            p.stepSimulation(physicsClientId=cid)
        moving = ~st.done  # a done robot's state stays where it stopped, whatever its pinned body does
        x0, y0 = st.x.copy(), st.y.copy()
        pose = self.body_poses()
        st.x, st.y, st.yaw = (np.where(moving, pose[:, k], old) for k, old in enumerate((st.x, st.y, st.yaw)))
        vel = [p.getBaseVelocity(b, physicsClientId=cid) for b in self._robots]
        v_meas = np.array([lin[0] * math.cos(th) + lin[1] * math.sin(th) for (lin, _), th in zip(vel, st.yaw)])
        st.v = np.where(moving, v_meas, 0.0)
        st.w = np.where(moving, [ang[2] for _, ang in vel], 0.0)
        st.path_length_m = st.path_length_m + np.hypot(st.x - x0, st.y - y0)

    def body_poses(self) -> np.ndarray:
        """(N, 3) robot base-frame poses (x, y, yaw) as pybullet holds them, for cross-checks."""
        p = self._p
        out = np.empty((self.n_robots, 3))
        for i, body in enumerate(self._robots):
            pos, q = p.getBasePositionAndOrientation(body, physicsClientId=self._client)
            yaw = p.getEulerFromQuaternion(q)[2]
            cx, cy, _ = self._com[i]
            c, s = math.cos(yaw), math.sin(yaw)
            out[i] = pos[0] - (c * cx - s * cy), pos[1] - (s * cx + c * cy), yaw
        out[:, 2] = geometry.wrap_angle(out[:, 2])  # World's convention, [-pi, pi)
        return out

    # ---- the World interface ------------------------------------------------------------
    def reset(self):
        state = super().reset()
        for pin in self._pins.values():
            self._p.removeConstraint(pin, physicsClientId=self._client)
        self._pins.clear()
        self._place_bodies()
        return state

    def collisions(self) -> np.ndarray:
        """Robots whose hull penetrates (wheeled base: touches) another hull, a wall or an obstacle."""
        p = self._p
        cid = self._client
        self._sync()
        st = self.state
        hit = np.zeros(st.n_robots, bool)
        index = {b: i for i, b in enumerate(self._robots)}
        touch = 0.0 if self.base == "kinematic" else TOUCH_TOLERANCE_M
        p.performCollisionDetection(physicsClientId=cid)
        for c in p.getContactPoints(physicsClientId=cid):
            if self._floor is not None and self._floor in (c[1], c[2]):
                continue
            if c[8] < touch:  # contactDistance: negative = penetration
                for body in (c[1], c[2]):
                    if body in index:
                        hit[index[body]] = True
        return hit

    def _cast(self, start: np.ndarray, end: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hit fractions and hit flags of rays start -> end (R, 3), batched by Bullet's limit."""
        p = self._p
        frac = np.empty(start.shape[0])
        hit = np.empty(start.shape[0], bool)
        chunk = p.MAX_RAY_INTERSECTION_BATCH_SIZE
        for a in range(0, start.shape[0], chunk):
            res = p.rayTestBatch(start[a:a + chunk].tolist(), end[a:a + chunk].tolist(), numThreads=1,
                                 collisionFilterMask=SEEN, physicsClientId=self._client)
            frac[a:a + len(res)] = [r[2] for r in res]
            hit[a:a + len(res)] = [r[0] >= 0 for r in res]
        return frac, hit

    def scans(self, which: np.ndarray | None = None) -> np.ndarray:
        """Scans (N, n_beams) by one `rayTestBatch` over all beams of the masked robots.

        Beams start just outside the robot's own skin. A robot overlapping something (it
        collided) could have the nearest hit inside that start radius, so its beams are cast
        again from its centre with its own skin moved out of the way.
        """
        p = self._p
        self._sync()
        st = self.state
        lid = self.config.lidar
        mask = np.ones(self.n_robots, bool) if which is None else np.asarray(which, bool)
        rows = np.flatnonzero(mask)
        n_b = lid.n_beams
        r_max = lid.range_max_m
        ang = st.yaw[rows, None] + 2.0 * math.pi * np.arange(n_b)[None, :] / n_b
        ux, uy = np.cos(ang), np.sin(ang)
        off = self._skin_offset[rows, None] * np.ones((1, n_b))
        z = np.full(ux.shape, self._laser_z)
        cx, cy = st.x[rows, None], st.y[rows, None]
        start = np.stack([cx + off * ux, cy + off * uy, z], axis=-1)
        end = np.stack([cx + r_max * ux, cy + r_max * uy, z], axis=-1)
        frac, hit = self._cast(start.reshape(-1, 3), end.reshape(-1, 3))
        frac, hit = frac.reshape(-1, n_b), hit.reshape(-1, n_b)
        overlapping = np.flatnonzero(self.collisions()[rows])
        for r in overlapping:
            skin = self._skins[rows[r]]
            pose = p.getBasePositionAndOrientation(skin, physicsClientId=self._client)
            p.resetBasePositionAndOrientation(skin, [0.0, 0.0, -100.0], [0, 0, 0, 1], physicsClientId=self._client)
            start[r, :, 0], start[r, :, 1] = cx[r, 0], cy[r, 0]
            off[r] = 0.0
            frac[r], hit[r] = self._cast(start[r], end[r])
            p.resetBasePositionAndOrientation(skin, *pose, physicsClientId=self._client)
        dist = np.where(hit, off + frac * (r_max - off), r_max)
        self._scan_buffer[rows] = np.clip(dist, lid.range_min_m, lid.range_max_m)
        return self._scan_buffer.copy()

    def close(self) -> None:
        if self._client is not None:
            self._p.disconnect(physicsClientId=self._client)
            self._client = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
