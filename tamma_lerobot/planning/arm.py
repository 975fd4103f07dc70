"""Collision-free motion planning for the Franka Panda without ROS: what MoveIt does for us, on
pinocchio + coal + ruckig.

Everything is in the arm frame (``panda_link0``, see ``robots/mobile_panda/geometry.py``); a scene
known in the map frame goes through ``arm_from_map(T_map_obj, T_map_arm)`` first. Joint vectors are
the 7 arm joints in rad; the fingers sit at ``finger_width_m`` (both fingers at half of it) for
collision checking.

Pieces, each usable alone:

- collision model: the URDF's collision meshes (turned into convex hulls: coal's GJK on convex
  pieces is ~2x faster than mesh BVHs and, unlike them, sees one body fully inside another), the
  self-collision pairs minus the SRDF's ``disable_collisions``, the base (a 0.30 m cylinder from
  ``panda_link0`` down to the floor, always present), the scene's boxes/cylinders/spheres/convex
  hulls/meshes and an attached (grasped) object that moves with the TCP. An allowed-collision
  matrix (``allow``/``allowing``) lets a grasp touch its object, as MoveIt's ACM does.
- ``ik``: damped least squares (``PinocchioIK``) from several seeds, filtered by collision.
- ``plan``: RRT-Connect in joint space; edges are checked at ``step_rad`` (max-norm) joint steps;
  random shortcuts then a greedy pass that drops every waypoint it can. Planning keeps
  ``padding_m`` of clearance (or 90% of the start's and goal's own clearance when that is less:
  they are only required to be out of contact), so that the trajectory, checked every few ms
  rather than every ``step_rad``, does not graze what the edge checks passed between.
- ``plan_cartesian``: straight TCP lines (approach/retreat) by IK along the line from the previous
  solution, failing on a joint jump.
- ``time_parameterize``: ruckig (community version: no intermediate waypoints in one call), one
  point-to-point call per path segment. At a corner of the path, and at both ends of any long
  segment, the arm stops: that segment is a 1-DoF ruckig profile of the arc length along the
  straight joint-space line the planner checked, under every joint's limits (7-DoF phase
  synchronisation would do the same, but falls back, off the line, when the limiting joint's
  profile scaled breaks another joint's acceleration limit). Along a chain of short, nearly
  collinear segments (a Cartesian line sampled every few mm) the arm passes through the waypoints
  instead, at a speed bounded by the joint velocity limits, the TCP cap and the acceleration it
  takes to stop at the end of the chain; those pieces (7-DoF, time-synchronised) leave the polyline
  by a fraction of their few-mm length, and ``check_trajectory`` checks the result densely. Each
  segment is then time-scaled until the TCP speed (Jacobian, every ``dt``) stays under
  ``max_tcp_speed_mps`` (0.2 m/s, the seed paper's cap).
"""

from __future__ import annotations

import contextlib
import itertools
import math
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from tamma_lerobot.planning.ik import IKError, PinocchioIK
from tamma_lerobot.robots.mobile_panda import assets, geometry

# Franka Emika Panda datasheet (joints 1..7)
ACCELERATION_LIMITS = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])  # rad/s^2
JERK_LIMITS = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])  # rad/s^3
TCP_FRAME = "panda_hand_tcp"
HAND_LINKS = ("panda_hand", "panda_leftfinger", "panda_rightfinger")
ROBOT_LINKS = tuple(f"panda_link{i}" for i in range(8)) + HAND_LINKS
BASE = "base"
# links that sit on (or spin just above) the base: never checked against it
_ON_BASE = ("panda_link0", "panda_link1")


START_LIMIT_TOL_RAD = 0.01  # how far past a joint limit a measured start configuration may be (clamped)

class PlanningFailed(RuntimeError):
    pass


class UnreachablePose(IKError):
    """No collision-free IK solution. ``reason`` is ``"out_of_reach"`` (no seed converged) or
    ``"in_collision"`` (the pose is reachable, every solution found collides; ``pairs`` says with what)."""

    def __init__(self, message: str, T_arm_tcp: np.ndarray, reason: str, pairs: Iterable[tuple[str, str]] = ()):
        super().__init__(message)
        self.T_arm_tcp = np.asarray(T_arm_tcp, float)
        self.reason = reason
        self.pairs = list(pairs)


def arm_from_map(T_map_x: np.ndarray, T_map_arm: np.ndarray) -> np.ndarray:
    """``T_arm_x`` from a pose in the map frame (``T_map_arm = geometry.T_map_arm(base_pose)``)."""
    return np.linalg.solve(np.asarray(T_map_arm, float), np.asarray(T_map_x, float))


# ---- shapes (coal geometries) ------------------------------------------------------------------

def box(size) -> object:
    import coal

    sx, sy, sz = (float(v) for v in size)
    return coal.Box(sx, sy, sz)  # full side lengths, centred


def cylinder(radius: float, length: float) -> object:
    import coal

    return coal.Cylinder(float(radius), float(length))  # along z, centred


def sphere(radius: float) -> object:
    import coal

    return coal.Sphere(float(radius))


def convex(vertices) -> object:
    """Convex hull of the points (qhull through coal)."""
    import coal

    v = np.asarray(vertices, float).reshape(-1, 3)
    if len(v) < 4:
        raise ValueError(f"a convex hull needs at least 4 points, got {len(v)}")
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(0, len(v))
    bvh.addVertices(v)
    bvh.endModel()
    bvh.buildConvexHull(False, "Qt")
    return bvh.convex


def mesh(vertices, faces) -> object:
    """A triangle mesh (BVH). Coal tests surfaces only: a body wholly inside a mesh is not seen."""
    import coal

    v = np.asarray(vertices, float).reshape(-1, 3)
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    bvh = coal.BVHModelOBBRSS()
    bvh.beginModel(len(f), len(v))
    bvh.addVertices(v)
    bvh.addTriangles(f)
    bvh.endModel()
    return bvh


# ---- results -------------------------------------------------------------------------------------

@dataclass
class JointPath:
    """A piecewise-linear path in joint space: ``waypoints`` (N, 7) rad, every edge collision-checked."""

    waypoints: np.ndarray
    raw_waypoints: np.ndarray | None = None  # before shortcutting
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.waypoints)

    def length(self) -> float:
        return _polyline_length(self.waypoints)

    def raw_length(self) -> float:
        return _polyline_length(self.waypoints if self.raw_waypoints is None else self.raw_waypoints)

    def interpolate(self, step_rad: float = 0.02) -> np.ndarray:
        """Configurations along the path, no joint moving more than ``step_rad`` between two."""
        out = [self.waypoints[0]]
        for a, b in zip(self.waypoints[:-1], self.waypoints[1:]):
            n = max(1, math.ceil(float(np.max(np.abs(b - a))) / step_rad))
            out += [a + (b - a) * (i / n) for i in range(1, n + 1)]
        return np.array(out)


def _polyline_length(W: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(W, axis=0), axis=1))) if len(W) > 1 else 0.0


@dataclass
class Trajectory:
    """A jerk-limited trajectory: ruckig segments back to back (``t_start[i]`` is when segment i starts)."""

    segments: list  # each with .duration and .at_time(t) -> (q, qd, qdd)
    t_start: np.ndarray
    duration: float
    path: JointPath
    max_velocity: np.ndarray  # the limits it was computed with, rad/s ...
    max_acceleration: np.ndarray  # rad/s^2
    max_jerk: np.ndarray  # rad/s^3
    max_tcp_speed_mps: float

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) at time ``t`` s, clamped to [0, duration]."""
        t = min(max(float(t), 0.0), self.duration)
        i = max(0, int(np.searchsorted(self.t_start, t, side="right")) - 1)
        seg = self.segments[i]
        q, qd, qdd = seg.at_time(min(t - self.t_start[i], seg.duration))
        return np.asarray(q), np.asarray(qd), np.asarray(qdd)

    def times(self, dt: float) -> np.ndarray:
        n = max(1, math.ceil(self.duration / dt - 1e-9))
        return np.minimum(np.arange(n + 1) * dt, self.duration)

    def sample_uniform(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t, q, qd, qdd) every ``dt`` s from 0, the last sample at ``duration``."""
        t = self.times(dt)
        s = [self.sample(ti) for ti in t]
        return t, np.array([x[0] for x in s]), np.array([x[1] for x in s]), np.array([x[2] for x in s])


@dataclass
class _SceneObject:
    name: str
    shape: object
    T: np.ndarray  # T_arm_obj


@dataclass
class _Attached:
    name: str
    shape: object
    T_tcp_obj: np.ndarray
    touch_links: tuple[str, ...]


# ---- the planner ---------------------------------------------------------------------------------

class PandaPlanner:
    """Collision checking, IK, planning and time parameterisation for the Panda in ``panda_link0``.

    - ``finger_width_m``: gap between the fingers used for collision checking (settable).
    - ``padding_m``: clearance the planner keeps where it can (not used by ``in_collision``).
    - ``step_rad``: joint step (max over joints) at which edges are checked.
    - ``max_extend_rad``: RRT-Connect's extension length (joint-space L2).
    - ``velocity_scaling`` / ``acceleration_scaling``: fractions of the URDF velocity limits and of
      the datasheet acceleration (and jerk) limits, as MoveIt's scaling factors.
    - ``max_tcp_speed_mps``: TCP speed cap of time-parameterised trajectories.
    - ``seed``: RNG seed of planning calls that pass none (each call starts its own generator, so a
      call's result does not depend on earlier calls).
    """

    def __init__(self, finger_width_m: float = geometry.GRIPPER_MAX_WIDTH_M, padding_m: float = 0.01,
                 step_rad: float = 0.02, max_extend_rad: float = 0.4, velocity_scaling: float = 0.5,
                 acceleration_scaling: float = 0.3, max_tcp_speed_mps: float = geometry.ARM_MAX_CART_MPS,
                 shortcut_iterations: int = 50, seed: int = 0):
        import pinocchio as pin

        self.pin = pin
        self.padding_m, self.step_rad, self.max_extend_rad = float(padding_m), float(step_rad), float(max_extend_rad)
        self._constraint = None  # plan()'s path constraint while it runs
        self.velocity_scaling, self.acceleration_scaling = float(velocity_scaling), float(acceleration_scaling)
        self.max_tcp_speed_mps = float(max_tcp_speed_mps)
        self.shortcut_iterations, self.seed = int(shortcut_iterations), int(seed)

        model, collision = pin.buildModelsFromUrdf(str(assets.panda_urdf()), assets.package_dirs(),
                                                   geometry_types=pin.GeometryType.COLLISION)
        self.model, self.data = model, model.createData()
        self._arm_idx = np.array([model.idx_qs[model.getJointId(n)] for n in assets.ARM_JOINTS])
        self._finger_idx = np.array([model.idx_qs[model.getJointId(n)] for n in assets.FINGER_JOINTS])
        if not np.array_equal(self._arm_idx, np.arange(7)):
            raise RuntimeError(f"unexpected joint order in {assets.panda_urdf()}")
        self.low = model.lowerPositionLimit[self._arm_idx].copy()
        self.high = model.upperPositionLimit[self._arm_idx].copy()
        self.velocity_limits = model.velocityLimit[self._arm_idx].copy()
        self._tcp_joint = model.frames[model.getFrameId(TCP_FRAME)].parentJoint
        self._T_joint_tcp = model.frames[model.getFrameId(TCP_FRAME)].placement

        # robot geometry as convex hulls, owner = link name
        self._robot_geoms, self._robot_owner = [], []
        for go in collision.geometryObjects:
            g = go.geometry
            if hasattr(g, "buildConvexHull"):
                g.buildConvexHull(False, "Qt")
                go.geometry = g.convex
            self._robot_geoms.append(go)
            self._robot_owner.append(model.frames[go.parentFrame].name)
        collision.addAllCollisionPairs()
        pin.removeCollisionPairs(model, collision, str(assets.panda_srdf()))
        self._self_pairs = [(p.first, p.second) for p in collision.collisionPairs]

        # kinematics-only model of the 7 arm joints for IK, FK and the TCP Jacobian
        locked = [model.getJointId(n) for n in assets.FINGER_JOINTS]
        self.arm_model = pin.buildReducedModel(model, locked, pin.neutral(model))
        self.arm_data = self.arm_model.createData()
        self._tcp_id = self.arm_model.getFrameId(TCP_FRAME)
        self._ik = PinocchioIK(self.arm_model, TCP_FRAME, self.low, self.high, home=np.array(assets.READY_Q),
                               restarts=16)
        # generous bound on the shoulder-to-TCP distance: the sum of the link offsets after joint 2
        j2 = model.getJointId("panda_joint2")
        pin.forwardKinematics(model, self.data, pin.neutral(model))
        self.shoulder = self.data.oMi[j2].translation.copy()
        self._reach_m = float(sum(np.linalg.norm(model.jointPlacements[j].translation)
                                  for j in range(j2 + 1, self._tcp_joint + 1))
                              + np.linalg.norm(self._T_joint_tcp.translation))

        self._finger_width = 0.0
        self.finger_width_m = finger_width_m
        self._scene: dict[str, _SceneObject] = {}
        self._attached: _Attached | None = None
        self._allowed: set[frozenset] = set()
        self._dirty = True
        self.n_checks = 0  # configurations collision-checked so far (statistics)
        T = np.eye(4)
        T[:3, 3] = [-geometry.T_BASE_ARM[0, 3], -geometry.T_BASE_ARM[1, 3], -geometry.BASE_HEIGHT_M / 2]
        self._scene[BASE] = _SceneObject(BASE, cylinder(geometry.BASE_RADIUS_M, geometry.BASE_HEIGHT_M), T)

    # ---- configuration and scene -------------------------------------------------------------

    @property
    def finger_width_m(self) -> float:
        return self._finger_width

    @finger_width_m.setter
    def finger_width_m(self, w: float) -> None:
        w = float(w)
        if not 0.0 <= w <= geometry.GRIPPER_MAX_WIDTH_M + 1e-9:
            raise ValueError(f"finger width {w} m outside [0, {geometry.GRIPPER_MAX_WIDTH_M}]")
        self._finger_width = min(w, geometry.GRIPPER_MAX_WIDTH_M)

    def _set(self, name: str, shape, T) -> None:
        if name in ROBOT_LINKS or name == BASE:
            raise ValueError(f"{name!r} is a robot link name or the base")
        if self._attached is not None and name == self._attached.name:
            raise ValueError(f"{name!r} is attached to the hand; detach() it first")
        T = np.eye(4) if T is None else np.asarray(T, float)
        if T.shape != (4, 4):
            raise ValueError(f"pose of {name!r} must be 4x4, got {T.shape}")
        self._scene[name] = _SceneObject(name, shape, T.copy())
        self._dirty = True

    def add_box(self, name: str, size, T: np.ndarray | None = None) -> None:
        """Box of full side lengths ``size`` (m), centred at ``T`` (``T_arm_obj``)."""
        self._set(name, box(size), T)

    def add_cylinder(self, name: str, radius: float, length: float, T: np.ndarray | None = None) -> None:
        """Cylinder along the z of ``T``, centred at ``T``."""
        self._set(name, cylinder(radius, length), T)

    def add_sphere(self, name: str, radius: float, T: np.ndarray | None = None) -> None:
        self._set(name, sphere(radius), T)

    def add_convex(self, name: str, vertices, T: np.ndarray | None = None) -> None:
        """Convex hull of ``vertices`` (object frame) placed at ``T``: the usual shape of an object
        (a concave one is several convex pieces under several names)."""
        self._set(name, convex(vertices), T)

    def add_mesh(self, name: str, vertices, faces=None, T: np.ndarray | None = None) -> None:
        """Triangle mesh; without ``faces`` the convex hull of ``vertices``."""
        self._set(name, convex(vertices) if faces is None else mesh(vertices, faces), T)

    def add_shape(self, name: str, shape, T: np.ndarray | None = None) -> None:
        """Any coal geometry (``box``, ``cylinder``, ``sphere``, ``convex``, ``mesh`` above)."""
        self._set(name, shape, T)

    def remove(self, name: str) -> None:
        if name == BASE:
            raise ValueError("the base is always part of the scene")
        if name not in self._scene:
            raise KeyError(f"no object {name!r} in the scene (have {sorted(self._scene)})")
        del self._scene[name]
        self._dirty = True

    def clear(self) -> None:
        """Remove every object but the base (an attached object stays attached)."""
        self._scene = {BASE: self._scene[BASE]}
        self._dirty = True

    def objects(self) -> dict[str, np.ndarray]:
        """Scene object names -> ``T_arm_obj``."""
        return {k: v.T.copy() for k, v in self._scene.items()}

    def attach(self, name: str, T_tcp_obj: np.ndarray, shape=None, touch_links: Iterable[str] = HAND_LINKS,
               allow: Iterable[str] = ()) -> None:
        """Grasp ``name``: from now on it moves with the TCP at ``T_tcp_obj`` and is checked against the
        scene and the arm, not against ``touch_links`` (the hand and fingers). Without ``shape`` the
        scene object of that name is taken; either way it leaves the scene. ``allow`` names scene
        objects it may touch (the table it is lifted from), until ``detach``."""
        if self._attached is not None:
            raise ValueError(f"{self._attached.name!r} is already attached; detach() it first")
        if shape is None:
            if name not in self._scene or name == BASE:
                raise KeyError(f"attach({name!r}) without a shape needs a scene object of that name")
            shape = self._scene[name].shape
        self._scene.pop(name, None)
        self._attached = _Attached(name, shape, np.asarray(T_tcp_obj, float).copy(), tuple(touch_links))
        for other in allow:
            self.allow(name, other)
        self._dirty = True

    def detach(self, q: np.ndarray | None = None) -> str | None:
        """Release the attached object; with ``q`` it stays in the scene where the hand left it."""
        a = self._attached
        if a is None:
            return None
        self._attached = None
        self._allowed = {p for p in self._allowed if a.name not in p}
        if q is not None:
            self._scene[a.name] = _SceneObject(a.name, a.shape, self.fk(q) @ a.T_tcp_obj)
        self._dirty = True
        return a.name

    @property
    def attached(self) -> str | None:
        return None if self._attached is None else self._attached.name

    def allow(self, a: str, b: str) -> None:
        """Allow contact between two names (links, scene objects or the attached object)."""
        self._allowed.add(frozenset((a, b)))
        self._dirty = True

    def disallow(self, a: str, b: str) -> None:
        self._allowed.discard(frozenset((a, b)))
        self._dirty = True

    @contextlib.contextmanager
    def allowing(self, a: str, others: Iterable[str] = HAND_LINKS) -> Iterator[None]:
        """Temporarily allow ``a`` to touch each of ``others`` (by default the hand and fingers)."""
        added = [frozenset((a, o)) for o in others if frozenset((a, o)) not in self._allowed]
        self._allowed.update(added)
        self._dirty = True
        try:
            yield
        finally:
            self._allowed.difference_update(added)
            self._dirty = True

    def _build(self) -> None:
        pin = self.pin
        gm = pin.GeometryModel()
        owner = list(self._robot_owner)
        for go in self._robot_geoms:
            gm.addGeometryObject(go)
        scene_ids = []
        for obj in self._scene.values():
            scene_ids.append(gm.addGeometryObject(
                pin.GeometryObject(obj.name, 0, 0, pin.SE3(obj.T[:3, :3], obj.T[:3, 3]), obj.shape)))
            owner.append(obj.name)
        pairs = [p for p in self._self_pairs]
        nrobot = len(self._robot_geoms)
        for i in range(nrobot):
            for j in scene_ids:
                if not (owner[j] == BASE and owner[i] in _ON_BASE):
                    pairs.append((i, j))
        if self._attached is not None:
            a = self._attached
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = self._T_joint_tcp.rotation, self._T_joint_tcp.translation
            T = T @ a.T_tcp_obj
            ia = gm.addGeometryObject(pin.GeometryObject(a.name, self._tcp_joint, self.model.getFrameId(TCP_FRAME),
                                                         pin.SE3(T[:3, :3], T[:3, 3]), a.shape))
            owner.append(a.name)
            pairs += [(i, ia) for i in range(nrobot) if owner[i] not in a.touch_links]
            pairs += [(j, ia) for j in scene_ids]
        pairs = [p for p in pairs if frozenset((owner[p[0]], owner[p[1]])) not in self._allowed]
        for i, j in pairs:
            gm.addCollisionPair(pin.CollisionPair(i, j))
        self._gm, self._owner = gm, owner
        self._pair_names = [(owner[i], owner[j]) for i, j in pairs]
        self._gd_cache: dict[float, object] = {}
        self._dirty = False

    def _gd(self, padding_m: float = 0.0):
        if self._dirty:
            self._build()
        gd = self._gd_cache.get(padding_m)
        if gd is None:
            if len(self._gd_cache) > 8:
                self._gd_cache.clear()
            gd = self.pin.GeometryData(self._gm)
            for req in gd.collisionRequests:
                req.security_margin = padding_m
            self._gd_cache[padding_m] = gd
        return gd

    # ---- kinematics and collision queries -------------------------------------------------------

    def _q9(self, q) -> np.ndarray:
        q = np.asarray(q, float).reshape(-1)
        if q.shape != (7,):
            raise ValueError(f"expected 7 arm joint values, got {q.shape}")
        out = np.empty(self.model.nq)
        out[self._arm_idx] = q
        out[self._finger_idx] = self._finger_width / 2
        return out

    def fk(self, q) -> np.ndarray:
        """``T_arm_tcp``."""
        pin = self.pin
        pin.framesForwardKinematics(self.arm_model, self.arm_data, np.asarray(q, float))
        return self.arm_data.oMf[self._tcp_id].homogeneous.copy()

    def tcp_velocity(self, q, qd) -> np.ndarray:
        """TCP linear velocity (m/s, arm frame) at joint velocity ``qd``."""
        pin = self.pin
        J = pin.computeFrameJacobian(self.arm_model, self.arm_data, np.asarray(q, float), self._tcp_id,
                                     pin.LOCAL_WORLD_ALIGNED)
        return J[:3] @ np.asarray(qd, float)

    def within_limits(self, q, tol: float = 1e-9) -> bool:
        q = np.asarray(q, float)
        return bool(np.all(q >= self.low - tol) and np.all(q <= self.high + tol))

    def in_collision(self, q, padding_m: float = 0.0) -> bool:
        """True when any checked pair is closer than ``padding_m`` (0: in contact)."""
        self.n_checks += 1
        gd = self._gd(padding_m)
        return bool(self.pin.computeCollisions(self.model, self.data, self._gm, gd, self._q9(q), True))

    def collision_pairs(self, q, padding_m: float = 0.0) -> list[tuple[str, str]]:
        """The (name, name) pairs in collision at ``q``: link names, scene names, the attached name."""
        gd = self._gd(padding_m)
        self.pin.computeCollisions(self.model, self.data, self._gm, gd, self._q9(q), False)
        out = []
        for k, r in enumerate(gd.collisionResults):
            if r.isCollision() and self._pair_names[k] not in out:
                out.append(self._pair_names[k])
        return out

    def min_distance(self, q, with_pair: bool = False):
        """Smallest distance (m, negative when penetrating) over the checked pairs; with
        ``with_pair`` also the two names."""
        gd = self._gd(0.0)
        self.pin.computeDistances(self.model, self.data, self._gm, gd, self._q9(q))
        d = np.array([r.min_distance for r in gd.distanceResults])
        k = int(np.argmin(d))
        return (float(d[k]), self._pair_names[k]) if with_pair else float(d[k])

    def _edge_valid(self, qa, qb, padding_m: float) -> bool:
        """Every configuration at most ``step_rad`` apart on the segment (excluding ``qa``) is free;
        checked in bisection order so that a blocked edge fails early."""
        n = max(1, math.ceil(float(np.max(np.abs(qb - qa))) / self.step_rad))
        for i in _bisection_order(n):
            if not self._free(qa + (qb - qa) * (i / n), padding_m):
                return False
        return True

    def _free(self, q, padding_m: float) -> bool:
        """Out of collision (by ``padding_m``) and, while ``plan`` runs with one, within its constraint."""
        c = self._constraint
        return not self.in_collision(q, padding_m) and (c is None or bool(c(q)))

    def _describe(self, q) -> str:
        pairs = self.collision_pairs(q)
        return ", ".join(f"{a} <-> {b}" for a, b in pairs) if pairs else "none"

    # ---- inverse kinematics ------------------------------------------------------------------------

    def ik(self, T_arm_tcp: np.ndarray, q_seed=None, collision_free: bool = True,
           restarts: int | None = None) -> np.ndarray:
        """Joint angles putting the TCP at ``T_arm_tcp`` (within 0.1 mm, 0.06 deg), within the
        limits and, with ``collision_free``, out of collision; seeds: ``q_seed``, READY_Q, random."""
        T = np.asarray(T_arm_tcp, float)
        where = _pose_str(T)
        dist = float(np.linalg.norm(T[:3, 3] - self.shoulder))
        if dist > self._reach_m:
            raise UnreachablePose(f"tcp pose {where} is out of reach: {dist:.2f} m from the shoulder, the arm "
                                  f"reaches at most {self._reach_m:.2f} m", T, "out_of_reach")
        accept = (lambda q: not self.in_collision(q)) if collision_free else None
        seed = None if q_seed is None else np.clip(np.asarray(q_seed, float), self.low, self.high)
        try:
            return self._ik.solve(T, seed, accept=accept, restarts=restarts).q.copy()
        except IKError as e:
            if e.rejected:
                pairs = self.collision_pairs(e.rejected[0])
                raise UnreachablePose(
                    f"tcp pose {where} is reachable but only in collision: all {len(e.rejected)} IK solutions "
                    f"collide (first: {', '.join(f'{a} <-> {b}' for a, b in pairs)})", T, "in_collision",
                    pairs) from None
            raise UnreachablePose(f"tcp pose {where} is out of reach: {e}", T, "out_of_reach") from None

    # ---- planning --------------------------------------------------------------------------------------

    def _check_endpoint(self, q, what: str, allow_collision: bool = False) -> np.ndarray:
        q = np.asarray(q, float).reshape(-1)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise PlanningFailed(f"{what} configuration must be 7 finite joint values, got {q}")
        # a measured start may sit a hair past a limit (the servo pressed against it by a load): it is
        # clamped; a goal must lie within the limits
        tol = START_LIMIT_TOL_RAD if what == "start" else 1e-6
        if not self.within_limits(q, tol):
            bad = [f"{assets.ARM_JOINTS[i]}={q[i]:.4f} not in [{self.low[i]:.3f}, {self.high[i]:.3f}]"
                   for i in range(7) if not self.low[i] - tol <= q[i] <= self.high[i] + tol]
            raise PlanningFailed(f"{what} configuration outside the joint limits: {'; '.join(bad)}")
        q = np.clip(q, self.low, self.high)
        if not allow_collision and self.in_collision(q):
            raise PlanningFailed(f"{what} configuration in collision: {self._describe(q)}")
        return q

    def plan(self, q_start, q_goal, timeout_s: float = 5.0, shortcut: bool = True,
             seed: int | None = None, padding_m: float | None = None, constraint=None) -> JointPath:
        """Collision-free joint path from ``q_start`` to ``q_goal`` (RRT-Connect, then shortcuts),
        keeping ``padding_m`` of clearance (default: the planner's ``padding_m``) where it can.
        ``constraint``: ``f(q) -> bool`` that every configuration checked along the path must also
        satisfy (e.g. a held container kept upright); both endpoints must satisfy it."""
        t0 = time.perf_counter()
        qs, qg = self._check_endpoint(q_start, "start"), self._check_endpoint(q_goal, "goal")
        for q, what in ((qs, "start"), (qg, "goal")):
            if constraint is not None and not constraint(q):
                raise PlanningFailed(f"the {what} configuration violates the path constraint")
        self._constraint = constraint
        try:
            return self._plan(qs, qg, t0, timeout_s, shortcut, seed, padding_m)
        finally:
            self._constraint = None

    def _plan(self, qs, qg, t0, timeout_s, shortcut, seed, padding_m) -> JointPath:
        pad = self.padding_m if padding_m is None else float(padding_m)
        if pad > 0 and (self.in_collision(qs, pad) or self.in_collision(qg, pad)):
            # an endpoint is closer than the padding (a grasp, a placement): keep what clearance it has
            pad = round(min(pad, 0.9 * self.min_distance(qs), 0.9 * self.min_distance(qg)), 4)
        rng = np.random.default_rng(self.seed if seed is None else seed)
        checks0 = self.n_checks
        deadline = t0 + timeout_s
        if self._edge_valid(qs, qg, pad):
            raw, iters = np.array([qs, qg]), 0
        else:
            raw, iters = self._rrt_connect(qs, qg, pad, rng, deadline, timeout_s)
        t_rrt = time.perf_counter()
        W = self._shortcut(raw, pad, rng) if shortcut else raw
        t_end = time.perf_counter()
        return JointPath(W, raw, {"rrt_s": t_rrt - t0, "shortcut_s": t_end - t_rrt, "planning_s": t_end - t0,
                                  "iterations": iters, "checks": self.n_checks - checks0, "padding_m": pad})

    def _rrt_connect(self, qs, qg, pad, rng, deadline, timeout_s):
        trees = [_Tree(qs), _Tree(qg)]
        it = 0
        while time.perf_counter() < deadline:
            it += 1
            a, b = trees[(it + 1) % 2], trees[it % 2]  # alternate which tree grows toward the sample
            status, ia = self._extend(a, rng.uniform(self.low, self.high), pad)
            if status == _TRAPPED:
                continue
            status, ib = self._connect(b, a.q[ia], pad)
            if status == _REACHED:
                pa, pb = a.path_to_root(ia), b.path_to_root(ib)
                W = pa[::-1] + pb[1:]
                if a is trees[1]:
                    W = W[::-1]
                return np.array(W), it
        raise PlanningFailed(f"RRT-Connect found no path in {timeout_s:.2f} s ({it} iterations, trees of "
                             f"{trees[0].n} and {trees[1].n} nodes): the goal may be enclosed by obstacles")

    def _extend(self, tree, q, pad):
        i = tree.nearest(q)
        qn = tree.q[i]
        d = q - qn
        dist = float(np.linalg.norm(d))
        if dist <= self.max_extend_rad:
            q_new, status = q, _REACHED
        else:
            q_new, status = qn + d * (self.max_extend_rad / dist), _ADVANCED
        if dist < 1e-12:
            return status, i
        if not self._edge_valid(qn, q_new, pad):
            return _TRAPPED, i
        return status, tree.add(q_new, i)

    def _connect(self, tree, q, pad):
        while True:
            status, i = self._extend(tree, q, pad)
            if status != _ADVANCED:
                return status, i

    def _shortcut(self, W: np.ndarray, pad: float, rng) -> np.ndarray:
        W = [np.asarray(w, float) for w in W]
        for _ in range(self.shortcut_iterations):
            if len(W) < 3:
                break
            cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(np.array(W), axis=0), axis=1))])
            s1, s2 = np.sort(rng.uniform(0.0, cum[-1], 2))
            i1 = min(int(np.searchsorted(cum, s1, side="right")) - 1, len(W) - 2)
            i2 = min(int(np.searchsorted(cum, s2, side="right")) - 1, len(W) - 2)
            if i1 == i2:
                continue
            q1 = W[i1] + (W[i1 + 1] - W[i1]) * ((s1 - cum[i1]) / max(cum[i1 + 1] - cum[i1], 1e-12))
            q2 = W[i2] + (W[i2 + 1] - W[i2]) * ((s2 - cum[i2]) / max(cum[i2 + 1] - cum[i2], 1e-12))
            if self._free(q1, pad) and self._edge_valid(q1, q2, pad):
                W = W[:i1 + 1] + [q1, q2] + W[i2 + 1:]
        # final pass: from each kept waypoint jump to the farthest one it sees
        out, i = [W[0]], 0
        while i < len(W) - 1:
            j = len(W) - 1
            while j > i + 1 and not self._edge_valid(W[i], W[j], pad):
                j -= 1
            out.append(W[j])
            i = j
        keep = [out[0]] + [w for prev, w in itertools.pairwise(out) if np.max(np.abs(w - prev)) > 1e-9]
        if len(keep) == 1:
            keep.append(out[-1])
        return np.array(keep)

    def plan_to_pose(self, q_start, T_arm_tcp: np.ndarray, timeout_s: float = 5.0, **kw) -> JointPath:
        """``plan`` to a collision-free IK solution of ``T_arm_tcp`` seeded at ``q_start``."""
        q_goal = self.ik(T_arm_tcp, q_seed=q_start)
        return self.plan(q_start, q_goal, timeout_s=timeout_s, **kw)

    def plan_cartesian(self, q_start, T_goal: np.ndarray, step_m: float = 0.005, rot_step_rad: float = 0.02,
                       max_jump_rad: float = 0.1, escape_start: bool = False,
                       escape_max_m: float = 0.15) -> JointPath:
        """Straight TCP line (and slerped orientation) from ``fk(q_start)`` to ``T_goal`` (arm frame):
        IK every ``step_m`` / ``rot_step_rad`` from the previous solution; fails with
        ``PlanningFailed`` on no IK, on a joint jump above ``max_jump_rad`` or on a collision.

        ``escape_start``: a start configuration in collision is accepted (moving away from where the
        arm already is: a hand whose perceived container overlaps it after placing, a held object
        touching its neighbour's model). Within the first ``escape_max_m`` of the line the arm may
        touch only what the start touches; from the first free waypoint on, the line must be free."""
        pin = self.pin
        q = self._check_endpoint(q_start, "start", allow_collision=escape_start)
        start_pairs = set(self.collision_pairs(q)) if escape_start else set()
        escaping = bool(start_pairs)
        T0, T1 = self.fk(q), np.asarray(T_goal, float)
        p0, p1 = T0[:3, 3], T1[:3, 3]
        w = pin.log3(T0[:3, :3].T @ T1[:3, :3])
        n = max(1, math.ceil(float(np.linalg.norm(p1 - p0)) / step_m),
                math.ceil(float(np.linalg.norm(w)) / rot_step_rad))
        W = [q]
        for k in range(1, n + 1):
            s = k / n
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = T0[:3, :3] @ pin.exp3(s * w), p0 + s * (p1 - p0)
            try:
                q_new = self._ik.solve(T, W[-1], restarts=0, use_home=False).q
            except IKError:
                raise PlanningFailed(f"cartesian line to {_pose_str(T1)}: no IK at {s:.0%} of the line "
                                     f"({_pose_str(T)})") from None
            jump = np.abs(q_new - W[-1])
            if jump.max() > max_jump_rad:
                j = int(np.argmax(jump))
                raise PlanningFailed(f"cartesian line to {_pose_str(T1)}: {assets.ARM_JOINTS[j]} jumps "
                                     f"{jump[j]:.3f} rad (> {max_jump_rad}) at {s:.0%} of the line (singularity "
                                     "or joint limit)")
            if escaping:
                travelled = float(np.linalg.norm(T[:3, 3] - p0))
                for t in (0.5, 1.0):
                    pairs = set(self.collision_pairs(W[-1] + (q_new - W[-1]) * t))
                    if pairs - start_pairs or (pairs and travelled > escape_max_m):
                        why = (f"still touching {sorted(pairs)} after {travelled:.3f} m (> {escape_max_m})"
                               if not pairs - start_pairs else f"new contact {sorted(pairs - start_pairs)}")
                        raise PlanningFailed(f"cartesian line to {_pose_str(T1)} leaving the start's contact "
                                             f"{sorted(start_pairs)}: {why} at {s:.0%} of the line")
                escaping = bool(pairs)
            elif not self._edge_valid(W[-1], q_new, 0.0):
                bad = next(W[-1] + (q_new - W[-1]) * t for t in np.linspace(0.0, 1.0, 21)[1:]
                           if self.in_collision(W[-1] + (q_new - W[-1]) * t))
                raise PlanningFailed(f"cartesian line to {_pose_str(T1)} in collision at {s:.0%} of the line: "
                                     f"{self._describe(bad)}")
            W.append(q_new)
        return JointPath(np.array(W), None, {"cartesian": True, "steps": n})

    # ---- time parameterisation -------------------------------------------------------------------

    def time_parameterize(self, path: JointPath | np.ndarray, velocity_scaling: float | None = None,
                          acceleration_scaling: float | None = None, max_tcp_speed_mps: float | None = None,
                          blend: bool = True, blend_angle_deg: float = 10.0, blend_max_rad: float = 0.05,
                          dt: float = 0.005) -> Trajectory:
        """Jerk-limited trajectory through the waypoints (see the module docstring): joint velocity
        limits from the URDF times ``velocity_scaling``, datasheet acceleration and jerk limits times
        ``acceleration_scaling``, TCP speed (checked every ``dt`` s) at most ``max_tcp_speed_mps``.
        With ``blend`` the arm passes without stopping through waypoints where the path turns by at
        most ``blend_angle_deg`` between segments no longer than ``blend_max_rad`` (a densely
        sampled Cartesian line): such a segment leaves the straight line by a fraction of its own
        short length. Long segments, which RRT paths are made of, always end at rest, so that they
        follow exactly the line that was collision-checked."""
        import ruckig

        if not isinstance(path, JointPath):
            path = JointPath(np.asarray(path, float))
        W = np.asarray(path.waypoints, float)
        keep = [0] + [i for i in range(1, len(W)) if np.max(np.abs(W[i] - W[i - 1])) > 1e-9]
        W = W[keep]
        vs = self.velocity_scaling if velocity_scaling is None else float(velocity_scaling)
        acs = self.acceleration_scaling if acceleration_scaling is None else float(acceleration_scaling)
        cap = self.max_tcp_speed_mps if max_tcp_speed_mps is None else float(max_tcp_speed_mps)
        vmax, amax, jmax = self.velocity_limits * vs, ACCELERATION_LIMITS * acs, JERK_LIMITS * acs
        if len(W) == 1:
            return Trajectory([_Hold(W[0])], np.zeros(1), 0.0, path, vmax, amax, jmax, cap)

        nseg = len(W) - 1
        U = np.zeros_like(W)  # pass-through directions, zero where the arm stops
        speed = np.zeros(len(W))
        if blend:
            U, speed = self._pass_speeds(W, vmax, amax, cap, math.cos(math.radians(blend_angle_deg)), blend_max_rad)
        scale = np.ones(nseg)
        otg, inp = ruckig.Ruckig(7), ruckig.InputParameter(7)
        otg1, inp1 = ruckig.Ruckig(1), ruckig.InputParameter(1)
        for attempt in range(12):
            segs, ratios = [], np.zeros(nseg)
            for s in range(nseg):
                c = scale[s]
                if speed[s] == 0 and speed[s + 1] == 0:
                    tr = _line_segment(otg1, inp1, W[s], W[s + 1], vmax * c, amax * c * c, jmax * c ** 3)
                else:
                    inp.current_position, inp.target_position = W[s].tolist(), W[s + 1].tolist()
                    inp.current_velocity = (U[s] * speed[s]).tolist()
                    inp.target_velocity = (U[s + 1] * speed[s + 1]).tolist()
                    inp.current_acceleration = inp.target_acceleration = [0.0] * 7
                    inp.max_velocity, inp.max_acceleration, inp.max_jerk = \
                        (vmax * c).tolist(), (amax * c * c).tolist(), (jmax * c ** 3).tolist()
                    inp.synchronization = ruckig.Synchronization.Time
                    tr = ruckig.Trajectory(7)
                    res = otg.calculate(inp, tr)
                    if res not in (ruckig.Result.Working, ruckig.Result.Finished):
                        raise PlanningFailed(f"ruckig failed on segment {s} of {nseg}: {res}")
                segs.append(tr)
                ratios[s] = self._max_tcp_speed(tr, dt) / cap
            bad = np.flatnonzero(ratios > 1.0)
            if len(bad) == 0:
                break
            for s in bad:
                k = 0.98 / ratios[s]
                scale[s] *= k
                speed[s] *= k
                speed[s + 1] *= k
            if attempt == 7:  # blending does not settle: stop at every waypoint, segments independent
                speed[:] = 0.0
                scale[:] = 1.0
        else:
            raise PlanningFailed(f"could not keep the tcp under {cap} m/s (worst segment at "
                                 f"{ratios.max() * cap:.3f} m/s)")
        durations = np.array([tr.duration for tr in segs])
        t_start = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
        return Trajectory(segs, t_start, float(durations.sum()), path, vmax, amax, jmax, cap)

    def _pass_speeds(self, W, vmax, amax, cap, cos_blend, max_len):
        """Directions and speeds (rad/s along the unit direction) at which to pass each waypoint:
        zero at the ends, at corners sharper than the blend angle and next to long segments; elsewhere
        bounded by the joint velocity limits, the TCP cap and what half the acceleration limit allows
        before the next stop."""
        n = len(W)
        U, speed = np.zeros_like(W), np.zeros(n)
        d = np.diff(W, axis=0)
        L = np.linalg.norm(d, axis=1)
        dirs = d / L[:, None]
        for i in range(1, n - 1):
            if float(dirs[i - 1] @ dirs[i]) < cos_blend or max(L[i - 1], L[i]) > max_len:
                continue
            u = dirs[i - 1] + dirs[i]
            u /= np.linalg.norm(u)
            au = np.abs(u) + 1e-12
            v_tcp = float(np.linalg.norm(self.tcp_velocity(W[i], u)))
            U[i] = u
            speed[i] = min(float(np.min(vmax / au)), 0.9 * cap / max(v_tcp, 1e-9))
        a_eff = 0.5 * np.array([float(np.min(amax / (np.abs(x) + 1e-12))) for x in dirs])
        for i in range(1, n):  # forward: reachable from the previous waypoint
            speed[i] = min(speed[i], math.sqrt(speed[i - 1] ** 2 + 2 * a_eff[i - 1] * L[i - 1]))
        for i in range(n - 2, -1, -1):  # backward: can still slow down for the next one
            speed[i] = min(speed[i], math.sqrt(speed[i + 1] ** 2 + 2 * a_eff[i] * L[i]))
        return U, speed

    def _max_tcp_speed(self, tr, dt: float) -> float:
        n = max(2, math.ceil(tr.duration / dt) + 1)
        best = 0.0
        for t in np.linspace(0.0, tr.duration, n):
            q, qd, _ = tr.at_time(float(t))
            best = max(best, float(np.linalg.norm(self.tcp_velocity(q, qd))))
        return best

    def check_trajectory(self, traj: Trajectory, dt: float = 0.005, padding_m: float = 0.0) -> float | None:
        """First time (s) at which the sampled trajectory (every ``dt``, and the end) collides, else None."""
        for t in traj.times(dt):
            q, _, _ = traj.sample(t)
            if self.in_collision(q, padding_m):
                return float(t)
        return None


def _line_segment(otg, inp, a: np.ndarray, b: np.ndarray, vmax, amax, jmax) -> _Line:
    """Rest-to-rest on the straight joint-space line a -> b: a 1-DoF ruckig profile of the arc length
    under the tightest of the joints' limits projected on the line. (7-DoF phase synchronisation
    does the same when it can, and silently falls back to time synchronisation, off the line, when
    the limiting joint's profile, scaled, breaks another joint's acceleration limit.)"""
    import ruckig

    d = b - a
    L = float(np.linalg.norm(d))
    u = d / L
    au = np.abs(u) + 1e-12
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [L], [0.0], [0.0]
    inp.max_velocity = [float(np.min(vmax / au))]
    inp.max_acceleration = [float(np.min(amax / au))]
    inp.max_jerk = [float(np.min(jmax / au))]
    tr = ruckig.Trajectory(1)
    res = otg.calculate(inp, tr)
    if res not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise PlanningFailed(f"ruckig failed on a {L:.3f} rad line: {res}")
    return _Line(a, u, tr)


class _Line:
    """A straight joint-space segment timed by a 1-DoF trajectory of its arc length."""

    def __init__(self, a: np.ndarray, u: np.ndarray, tr):
        self.a, self.u, self.tr, self.duration = a.copy(), u.copy(), tr, tr.duration

    def at_time(self, t: float):
        (s,), (sd,), (sdd,) = self.tr.at_time(t)
        return self.a + self.u * s, self.u * sd, self.u * sdd


class _Hold:
    """A zero-length segment (a path of one configuration)."""

    def __init__(self, q):
        self.q, self.duration = list(map(float, q)), 0.0

    def at_time(self, t):
        return self.q, [0.0] * len(self.q), [0.0] * len(self.q)


_TRAPPED, _ADVANCED, _REACHED = 0, 1, 2


class _Tree:
    def __init__(self, root: np.ndarray, capacity: int = 256):
        self.q = np.empty((capacity, len(root)))
        self.parent = np.empty(capacity, np.int64)
        self.q[0], self.parent[0], self.n = root, -1, 1

    def add(self, q: np.ndarray, parent: int) -> int:
        if self.n == len(self.q):
            self.q = np.concatenate([self.q, np.empty_like(self.q)])
            self.parent = np.concatenate([self.parent, np.empty_like(self.parent)])
        self.q[self.n], self.parent[self.n] = q, parent
        self.n += 1
        return self.n - 1

    def nearest(self, q: np.ndarray) -> int:
        return int(np.argmin(np.sum((self.q[:self.n] - q) ** 2, axis=1)))

    def path_to_root(self, i: int) -> list[np.ndarray]:
        out = []
        while i >= 0:
            out.append(self.q[i].copy())
            i = int(self.parent[i])
        return out


def _bisection_order(n: int) -> list[int]:
    """1..n, the end first, then midpoints of ever finer halvings."""
    order, seen = [n], {n, 0}
    spans = [(0, n)]
    while spans:
        nxt = []
        for a, b in spans:
            if b - a < 2:
                continue
            m = (a + b) // 2
            if m not in seen:
                order.append(m)
                seen.add(m)
            nxt += [(a, m), (m, b)]
        spans = nxt
    order += [i for i in range(1, n) if i not in seen]
    return order


def _pose_str(T: np.ndarray) -> str:
    import pinocchio as pin

    R = T[:3, :3]
    rpy = np.degrees(pin.rpy.matrixToRpy(R)) if np.allclose(R.T @ R, np.eye(3), atol=1e-6) else np.full(3, np.nan)
    return f"xyz={np.round(T[:3, 3], 3).tolist()} m rpy={np.round(rpy, 1).tolist()} deg (panda_link0)"
