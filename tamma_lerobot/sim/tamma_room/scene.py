"""The TaMMa room as MJCF, and its seeded randomisation.

Frames and units: metres, radians; the ``map`` frame has its origin at the centre of the room's floor,
z up; the room's inner wall faces are at x, y = +-``ROOM_HALF_M``. A subscene (table, shelf, sink) and
an obstacle have a frame on the floor at the centre of their footprint, rotated by their yaw; a shelf
or a sink faces its local +x (where the robot stands). See ``robots/mobile_panda/sim_world.md``.

Model: the layout's subscenes and obstacles are mocap bodies (static in the physics, posed at every
reset, so one compiled model serves every seed); obstacles a seed leaves out are parked under the floor.
Objects are free bodies; liquid particles translate on three slides. The robot is a base on slide-x,
slide-y and hinge-yaw joints carrying the Franka Panda at ``T_BASE_ARM``; the Panda's bodies, joints,
limits and inertials are read from the URDF in the ``example-robot-data`` wheel (the Panda description
is Apache-2.0) and its STL collision meshes serve as both visual and collision shapes (the visual meshes
are DAE, which MuJoCo cannot load).

Physics: 500 Hz, implicitfast, Newton solver on constraint islands (one island per touching group: the
liquid's island no longer slows every object down), elliptic friction cones with impratio 100
(``IMPRATIO``: the friction constraints' impedance 100x the normal ones'; at 10 a duck held
across its round body crept out of the 5 N pads within 35 s standing still), and multiccd so that
cylinders and boxes rest on several contact points.

Randomisation (``sample_layout``) is a pure function of the seed: subscene poses jitter around the
layout's nominal ones keeping the gaps between footprints in range, 2-3 boxes and 1-2 chairs are
placed "on the way" (often between two subscenes) while the robot's start and every subscene stay
reachable for the base (a grid check), and the objects are shared out over the subscenes and placed on
their surfaces without overlap at random yaw.

Generated rooms (``tables_<n>``, 3 <= n <= 10, object families only): each seed first draws the room
itself (``layout_spec``): n tables of drawn length, depth and height, at random poses with every pair
0.8 m apart, in a square room of ``AREA_PER_SUBSCENE_M2`` per table (``tables_10`` is the paper's
200 m^2 room of 10 subscenes), with obstacle slots for the fixed rooms' density of boxes and chairs;
then obstacles and objects as above (``family_room``: the three-table room's objects per table, times
n). Such a room has a model of its own.

Object families (opt-in, ``sample_family_layout``): the same seed's subscenes and obstacles, then an
object set drawn from ``tamma_lerobot.sim.tamma_room.families`` (``FAMILY_ROOMS``: instances per category
and what the long task anchors), shared out by random weights per subscene (the number per table
varies), a category's second instance often beside its first; ``scene_xml(objects=...)`` writes the
MJCF of that set, so a family room has a model of its own.
"""

from __future__ import annotations

import collections
import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import mujoco
import numpy as np

from tamma_lerobot.geometry.polygons import convex_gap, place_polygon, rect_polygon  # noqa: F401 (re-exported)
from tamma_lerobot.geometry.transforms import rot2  # noqa: F401 (re-exported)
from tamma_lerobot.robots.mobile_panda import assets, geometry

from . import objects as O

LAYOUTS = ("three_tables", "four_subscenes")
ROOM_HALF_M = 3.0
WALL_THICKNESS_M, WALL_HEIGHT_M = 0.10, 2.0
TIMESTEP_S = 0.002
# the liquid's contacts (time constant, damping ratio): 2 physics steps, the stiffest MuJoCo keeps
# stable, so a bead stops within ~4 mm (a container wall is 3-6 mm thick) instead of ~2 cm
LIQUID_SOLREF = (2 * TIMESTEP_S, 1.0)
PARK_Z_M = -20.0  # where absent obstacles wait, under the floor

# contact groups: contype = own bit, conaffinity = the groups it touches (MuJoCo ORs both ways)
G_STATIC, G_OBJECT, G_ARM, G_BASE, G_FLOOR = 1, 2, 4, 8, 16
AFFINITY = {
    G_FLOOR: G_OBJECT | G_ARM,
    G_STATIC: G_OBJECT | G_ARM | G_BASE,
    G_OBJECT: G_FLOOR | G_STATIC | G_OBJECT | G_ARM | G_BASE,
    G_ARM: G_FLOOR | G_STATIC | G_OBJECT,  # no self-collision, none with the base
    G_BASE: G_STATIC | G_OBJECT,  # the floor carries the base kinematically
}

# ---- robot -------------------------------------------------------------------------------------
BASE_MASS_KG = 40.0
BASE_ARMATURE = 1.0e3  # the base is kinematic; a heavy base keeps arm reactions from moving it in a substep
ARM_KP = (4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0)  # Nm/rad
ARM_KV = tuple(k / 10.0 for k in ARM_KP)  # Nm s/rad
ARM_ARMATURE, ARM_DAMPING = 0.1, 1.0
ARM_MAX_JOINT_SPEED = 2.61  # rad/s, the URDF's largest joint velocity limit (velocity set point range)
GRIPPER_KP = 1000.0  # N per metre of width error, capped at GRIPPER_FORCE_N per finger
FINGER_DAMPING = 50.0  # N s/m per finger: 0.1 m/s per finger at full force
# The pads are the URDF's "rubber tip" boxes; their friction decides grasps (priority over objects).
PAD_FRICTION = (1.5, 0.02, 0.0005)
# soft friction creeps: at impratio 10 a duck held across its round body slid out of the 5 N pads in
# ~35 s (held still, tidy-up room 107 dropped it on every 6.5 m drive); at 100, 0.5 mm per 10 s
IMPRATIO = 100.0
TCP_SITE = "panda_hand_tcp"
WRIST_CAMERA, VIEW_CAMERA = "wrist", "view"
_R_CV_TO_MJ = np.diag([1.0, -1.0, -1.0])  # OpenCV camera axes -> MuJoCo camera axes (and back)


def _f(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.ravel(v))


def mat_to_quat(R) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(R, float).reshape(9))
    return q


def rpy_matrix(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _origin(el) -> np.ndarray:
    T = np.eye(4)
    o = el.find("origin") if el is not None else None
    if o is not None:
        T[:3, :3] = rpy_matrix([float(v) for v in o.get("rpy", "0 0 0").split()])
        T[:3, 3] = [float(v) for v in o.get("xyz", "0 0 0").split()]
    return T


@dataclass
class _Link:
    name: str
    mass: float = 0.0
    T_inertial: np.ndarray = field(default_factory=lambda: np.eye(4))
    inertia: tuple = (0, 0, 0, 0, 0, 0)  # ixx iyy izz ixy ixz iyz
    collisions: list = field(default_factory=list)  # (T_link_geom, kind, data)


@dataclass
class _Joint:
    name: str
    type: str
    parent: str
    child: str
    T: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    effort: float


@functools.cache
def read_panda_urdf() -> tuple[dict, list]:
    """Links and joints of the Panda URDF (example-robot-data), as parsed numbers."""
    root = ET.parse(assets.panda_urdf()).getroot()
    links = {}
    for el in root.findall("link"):
        lk = _Link(el.get("name"))
        ine = el.find("inertial")
        if ine is not None:
            lk.mass = float(ine.find("mass").get("value"))
            lk.T_inertial = _origin(ine)
            i = ine.find("inertia")
            lk.inertia = tuple(float(i.get(k)) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"))
        for col in el.findall("collision"):
            g = col.find("geometry")
            if g.find("mesh") is not None:
                path = str(assets.resolve_mesh(g.find("mesh").get("filename")))
                lk.collisions.append((_origin(col), "mesh", path))
            elif g.find("box") is not None:
                size = [float(v) for v in g.find("box").get("size").split()]
                lk.collisions.append((_origin(col), "box", size))
        links[lk.name] = lk
    joints = []
    for el in root.findall("joint"):
        lim = el.find("limit")
        ax = el.find("axis")
        joints.append(_Joint(
            el.get("name"), el.get("type"), el.find("parent").get("link"), el.find("child").get("link"),
            _origin(el), np.array([float(v) for v in (ax.get("xyz") if ax is not None else "1 0 0").split()]),
            float(lim.get("lower", 0)) if lim is not None else 0.0,
            float(lim.get("upper", 0)) if lim is not None else 0.0,
            float(lim.get("effort", 0)) if lim is not None else 0.0))
    return links, joints


def panda_joint_limits() -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the 7 arm joints (rad), from the URDF."""
    _, joints = read_panda_urdf()
    by = {j.name: j for j in joints}
    return (np.array([by[n].lower for n in assets.ARM_JOINTS]),
            np.array([by[n].upper for n in assets.ARM_JOINTS]))


def T_hand_tcp() -> np.ndarray:
    _, joints = read_panda_urdf()
    return next(j.T for j in joints if j.child == "panda_hand_tcp").copy()


def camera_xml(name: str, width: int, height: int, pos=(0, 0, 0), quat=(1, 0, 0, 0)) -> str:
    """A camera whose projection equals ``geometry.camera_intrinsics(width, height)`` exactly.

    MuJoCo puts the principal point at the image centre, (W - 1) / 2 in pixel-centre coordinates;
    the D435 intrinsics sit half a (scaled) pixel right of and below it. ``principalpixel`` shifts
    it: MuJoCo's x offset runs opposite to the image u axis (measured), y with v.
    """
    K = geometry.camera_intrinsics(width, height)
    du, dv = K["cx"] - (width - 1) / 2, K["cy"] - (height - 1) / 2
    pitch = 1e-5  # any sensor pixel pitch: MuJoCo only uses the ratios
    return (f'<camera name="{name}" pos="{_f(pos)}" quat="{_f(quat)}" resolution="{width} {height}" '
            f'sensorsize="{_f((width * pitch, height * pitch))}" focalpixel="{_f((K["fx"], K["fy"]))}" '
            f'principalpixel="{_f((-du, dv))}"/>')


def robot_xml(width: int, height: int) -> tuple[str, str, str]:
    """(asset, body, actuation) MJCF pieces of the base + Panda."""
    links, joints = read_panda_urdf()
    children: dict[str, list[_Joint]] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j)
    limits = dict(zip(assets.ARM_JOINTS, zip(*panda_joint_limits())))
    meshes: dict[str, str] = {}
    out: list[str] = []

    def geoms_of(lk: _Link, T_body_link: np.ndarray) -> None:
        for k, (Tg, kind, data) in enumerate(lk.collisions):
            T = T_body_link @ Tg
            pose = f'pos="{_f(T[:3, 3])}" quat="{_f(mat_to_quat(T[:3, :3]))}"'
            if kind == "mesh":
                mname = f"{lk.name}_mesh"
                meshes[mname] = data
                out.append(f'<geom name="{lk.name}/col{k}" type="mesh" mesh="{mname}" {pose} class="panda"/>')
            else:
                cls = "pad" if "finger" in lk.name and Tg[2, 3] > 0.04 else "panda_finger"
                out.append(f'<geom name="{lk.name}/col{k}" type="box" size="{_f(np.array(data) / 2)}" {pose} '
                           f'class="{cls}"/>')

    def inertial_of(lk: _Link, T_body_link: np.ndarray) -> str:
        T = T_body_link @ lk.T_inertial
        ixx, iyy, izz, ixy, ixz, iyz = lk.inertia
        R = T[:3, :3]
        I = R @ np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]) @ R.T  # in the body frame
        full = (I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2])
        return f'<inertial pos="{_f(T[:3, 3])}" mass="{lk.mass}" fullinertia="{_f(full)}"/>'

    def body(link: str, T_parent_body: np.ndarray, joint: _Joint | None) -> None:
        lk = links[link]
        out.append(f'<body name="{link}" pos="{_f(T_parent_body[:3, 3])}" '
                   f'quat="{_f(mat_to_quat(T_parent_body[:3, :3]))}" gravcomp="1">')
        out.append(inertial_of(lk, np.eye(4)))
        if joint is not None:
            if joint.type in ("revolute", "continuous"):
                lo, hi = limits[joint.name]
                out.append(f'<joint name="{joint.name}" type="hinge" axis="{_f(joint.axis)}" '
                           f'range="{lo} {hi}" '
                           f'armature="{ARM_ARMATURE}" damping="{ARM_DAMPING}" actuatorgravcomp="true" '
                           f'actuatorfrcrange="{-joint.effort} {joint.effort}"/>')
            else:  # the fingers
                out.append(f'<joint name="{joint.name}" type="slide" axis="{_f(joint.axis)}" '
                           f'range="{joint.lower} {joint.upper}" armature="0.01" damping="{FINGER_DAMPING}" '
                           'actuatorgravcomp="true"/>')
        geoms_of(lk, np.eye(4))
        if link == "panda_hand":
            R = geometry.T_HAND_CAM[:3, :3] @ _R_CV_TO_MJ
            out.append(camera_xml(WRIST_CAMERA, width, height, geometry.T_HAND_CAM[:3, 3], mat_to_quat(R)))
        fixed_children(link, np.eye(4))
        out.append("</body>")

    def fixed_children(link: str, T_body_link: np.ndarray) -> None:
        """Children of ``link`` (whose frame is T_body_link in the current body)."""
        for j in children.get(link, []):
            T = T_body_link @ j.T
            ch = links[j.child]
            if j.type != "fixed":
                body(j.child, T, j)
            elif ch.mass > 0 or ch.collisions:
                body(j.child, T, None)
            else:  # massless frame (panda_link8, panda_hand_tcp): a site; its children join this body
                out.append(f'<site name="{j.child}" pos="{_f(T[:3, 3])}" quat="{_f(mat_to_quat(T[:3, :3]))}" '
                           'size="0.005" group="4"/>')
                fixed_children(j.child, T)

    r, h = geometry.BASE_RADIUS_M, geometry.BASE_HEIGHT_M
    m = BASE_MASS_KG
    ixx = m * (3 * r * r + h * h) / 12
    out.append(f"""<body name="base" pos="0 0 0">
  <joint name="base_x" type="slide" axis="1 0 0" armature="{BASE_ARMATURE}"/>
  <joint name="base_y" type="slide" axis="0 1 0" armature="{BASE_ARMATURE}"/>
  <joint name="base_yaw" type="hinge" axis="0 0 1" armature="{BASE_ARMATURE}"/>
  <inertial pos="0 0 {h / 2}" mass="{m}" diaginertia="{ixx} {ixx} {m * r * r / 2}"/>
  <geom name="base/body" type="cylinder" size="{r} {h / 2 - 0.03}" pos="0 0 {h / 2 + 0.03}" class="base"/>
  <geom name="base/skirt" type="cylinder" size="{r - 0.02} 0.015" pos="0 0 0.015" class="base"
        rgba="0.1 0.1 0.11 1"/>
  <geom name="base/lidar" type="cylinder" size="0.04 0.02" pos="0.2 0 {h + 0.02}" class="base_vis"/>
  <geom name="base/front" type="box" size="0.02 0.08 0.01" pos="{r - 0.03} 0 {h - 0.02}" class="base_vis"
        rgba="0.9 0.5 0.1 1"/>""")
    T0 = geometry.T_BASE_ARM
    body("panda_link0", T0, None)
    out.append("</body>")
    asset = "\n    ".join(f'<mesh name="{n}" file="{p}"/>' for n, p in meshes.items())
    lo, hi = panda_joint_limits()
    # PD with velocity feed-forward: a position servo (kp) plus a velocity servo (kv) whose set point is
    # the target trajectory's velocity, so a ramp is tracked without the kv * velocity lag
    acts = "\n    ".join(
        f'<position name="{j}" joint="{j}" kp="{ARM_KP[i]}" ctrlrange="{lo[i]} {hi[i]}"/>\n    '
        f'<velocity name="{j}_vel" joint="{j}" kv="{ARM_KV[i]}" '
        f'ctrlrange="{-ARM_MAX_JOINT_SPEED} {ARM_MAX_JOINT_SPEED}"/>'
        for i, j in enumerate(assets.ARM_JOINTS))
    f1, f2 = assets.FINGER_JOINTS
    F = geometry.GRIPPER_FORCE_N
    act = f"""<tendon>
    <fixed name="gripper"><joint joint="{f1}" coef="1"/><joint joint="{f2}" coef="1"/></fixed>
  </tendon>
  <equality>
    <joint joint1="{f2}" joint2="{f1}" polycoef="0 1 0 0 0" solref="0.005 1"/>
  </equality>
  <actuator>
    {acts}
    <position name="gripper" tendon="gripper" kp="{GRIPPER_KP}" ctrlrange="0 {geometry.GRIPPER_MAX_WIDTH_M}"
              forcelimited="true" forcerange="{-F} {F}"/>
  </actuator>"""
    return asset, "\n".join(out), act


# ---- subscenes and obstacles ------------------------------------------------------------------
@dataclass(frozen=True)
class Surface:
    """A support rectangle of a subscene, in its local frame; ``clearance``: the free height above it
    (None: open)."""

    name: str
    centre: tuple
    size: tuple
    height: float
    clearance: float | None = None
    placeable: bool = True  # False: a support only (the sink's basin), nothing is placed there at reset


@dataclass(frozen=True)
class SubsceneSpec:
    name: str
    kind: str  # table | shelf | sink
    size: tuple  # footprint (local x, local y)
    height: float  # top surface height
    rgba: tuple = (0.62, 0.47, 0.32, 1.0)

    def surfaces(self) -> tuple[Surface, ...]:
        lx, ly = self.size
        if self.kind == "table":
            return (Surface("top", (0.0, 0.0), (lx, ly), self.height),)
        if self.kind == "shelf":
            return (Surface("level_0", (0.005, 0.0), (lx - 0.01, ly - 2 * SHELF_T), SHELF_LEVELS[0],
                            SHELF_LEVELS[1] - SHELF_T - SHELF_LEVELS[0]),
                    Surface("level_1", (0.0, 0.0), (lx, ly), SHELF_LEVELS[1]))
        if self.kind == "sink":
            (x0, x1), (y0, y1) = SINK_BASIN_X, SINK_BASIN_Y
            return (Surface("counter", (0.0, 0.24), (0.54, 0.44), self.height),
                    Surface("basin", ((x0 + x1) / 2, (y0 + y1) / 2), (x1 - x0, y1 - y0), SINK_BASIN_BOTTOM,
                            self.height - SINK_BASIN_BOTTOM, placeable=False))
        raise ValueError(self.kind)

    def geoms(self) -> list[tuple[str, O.Geom]]:
        lx, ly = self.size
        hx, hy, h = lx / 2, ly / 2, self.height
        out = []
        if self.kind == "table":
            t = 0.03
            out.append(("top", O.Geom("box", (hx, hy, t / 2), (0, 0, h - t / 2))))
            leg, metal = 0.0225, (0.3, 0.3, 0.32, 1)
            for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
                out.append((f"leg{i}", O.Geom("box", (leg, leg, (h - t) / 2),
                                             (sx * (hx - 0.06), sy * (hy - 0.06), (h - t) / 2), rgba=metal)))
        elif self.kind == "shelf":
            t = SHELF_T
            top = SHELF_LEVELS[1]
            out.append(("side_l", O.Geom("box", (hx, t / 2, (top - t) / 2), (0, hy - t / 2, (top - t) / 2))))
            out.append(("side_r", O.Geom("box", (hx, t / 2, (top - t) / 2), (0, -hy + t / 2, (top - t) / 2))))
            out.append(("back", O.Geom("box", (0.005, hy - t, (top - t) / 2),
                                       (-hx + 0.005, 0, (top - t) / 2))))
            out.append(("board_0", O.Geom("box", (hx - 0.005, hy - t, t / 2), (0.005, 0, 0.10 - t / 2))))
            out.append(("board_1", O.Geom("box", (hx - 0.005, hy - t, t / 2),
                                          (0.005, 0, SHELF_LEVELS[0] - t / 2))))
            out.append(("board_2", O.Geom("box", (hx, hy, t / 2), (0, 0, top - t / 2))))
        elif self.kind == "sink":
            zb, zt = SINK_BASIN_BOTTOM, h
            (bx0, bx1), (by0, by1) = SINK_BASIN_X, SINK_BASIN_Y
            stone = (0.78, 0.78, 0.76, 1.0)

            def block(name, x0, x1, y0, y1, z0, z1, rgba):
                out.append((name, O.Geom("box", ((x1 - x0) / 2, (y1 - y0) / 2, (z1 - z0) / 2),
                                         ((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2), rgba=rgba)))

            block("cabinet", -hx, hx, -hy, hy, 0.0, zb - 0.005, (0.92, 0.92, 0.9, 1))
            block("basin_floor", bx0, bx1, by0, by1, zb - 0.005, zb, (0.7, 0.72, 0.75, 1))
            block("counter_l", -hx, hx, -hy, by0, zb - 0.005, zt, stone)
            block("counter_r", -hx, hx, by1, hy, zb - 0.005, zt, stone)
            block("counter_f", bx1, hx, by0, by1, zb - 0.005, zt, stone)
            block("counter_b", -hx, bx0, by0, by1, zb - 0.005, zt, stone)
            steel = (0.7, 0.72, 0.75, 1)
            fx, fy = (-hx + bx0) / 2, (by0 + by1) / 2
            out.append(("faucet", O.Geom("cylinder", (0.015, 0.12), (fx, fy, zt + 0.12), rgba=steel)))
            out.append(("spout", O.Geom("box", (0.07, 0.012, 0.01), (fx + 0.07, fy, zt + 0.23), rgba=steel)))
        return out


SHELF_T = 0.02
SHELF_LEVELS = (0.42, 0.82)  # top faces of the middle and the top board
SINK_BASIN_BOTTOM = 0.68
SINK_BASIN_X, SINK_BASIN_Y = (-0.17, 0.17), (-0.42, -0.02)  # basin opening in the sink frame


@dataclass(frozen=True)
class ObstacleSpec:
    name: str
    kind: str  # box | chair
    size: tuple  # footprint (x, y) and height

    def geoms(self) -> list[tuple[str, O.Geom]]:
        lx, ly, h = self.size
        if self.kind == "box":
            cardboard = (0.72, 0.55, 0.35, 1)
            return [("body", O.Geom("box", (lx / 2, ly / 2, h / 2), (0, 0, h / 2), rgba=cardboard))]
        seat_h, t, leg = 0.45, 0.03, 0.015
        wood = (0.45, 0.3, 0.18, 1)
        out = [("seat", O.Geom("box", (lx / 2, ly / 2, t / 2), (0, 0, seat_h - t / 2), rgba=wood)),
               ("back", O.Geom("box", (0.012, ly / 2, (h - seat_h) / 2),
                               (-lx / 2 + 0.012, 0, (seat_h + h) / 2), rgba=wood))]
        for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
            p = (sx * (lx / 2 - 0.03), sy * (ly / 2 - 0.03), (seat_h - t) / 2)
            out.append((f"leg{i}", O.Geom("cylinder", (leg, (seat_h - t) / 2), p, rgba=wood)))
        return out


OBSTACLE_SLOTS = (
    ObstacleSpec("box_0", "box", (0.45, 0.35, 0.50)),
    ObstacleSpec("box_1", "box", (0.40, 0.40, 0.40)),
    ObstacleSpec("box_2", "box", (0.30, 0.50, 0.60)),
    ObstacleSpec("chair_0", "chair", (0.44, 0.44, 0.90)),
    ObstacleSpec("chair_1", "chair", (0.44, 0.44, 0.90)),
)
N_BOXES_RANGE, N_CHAIRS_RANGE = (2, 3), (1, 2)  # inclusive


# ---- layouts ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class LayoutSpec:
    name: str
    subscenes: tuple  # SubsceneSpec
    nominal: dict  # name -> (x, y, yaw)
    # jitter in the subscene's own frame: name -> ((dx lo, hi), (dy lo, hi), (dyaw lo, hi))
    jitter: dict
    gap_range: tuple  # footprint gaps (m) that must lie in this range: every pair's, or each nearest one's
    min_gap: float  # and every pair's gap is at least this
    all_pairs: bool  # True: gap_range holds for every pair; False: for each subscene's nearest neighbour
    objects: tuple  # object names
    anchors: dict  # object name -> (subscene, surface) fixed by the layout's long task
    robot_start: tuple  # (x, y, yaw)
    room_half: float = ROOM_HALF_M  # the inner wall faces are at x, y = +-room_half
    obstacle_slots: tuple = OBSTACLE_SLOTS  # ObstacleSpec: the model's obstacle bodies
    n_boxes: tuple = N_BOXES_RANGE  # how many of the slots' boxes a seed puts in the room (inclusive)
    n_chairs: tuple = N_CHAIRS_RANGE


TABLE_JITTER = ((-0.15, 0.15), (-0.15, 0.15), (-math.radians(10), math.radians(10)))
WALL_JITTER = ((0.0, 0.05), (-0.15, 0.15), (-math.radians(3), math.radians(3)))
OBSTACLE_TABLE_GAP_M = 0.15
OBSTACLE_GAP_M = 0.25
WALL_MARGIN_M = 0.05
PLACE_EDGE_MARGIN_M = 0.03  # object footprints keep this far inside a surface
PLACE_GAP_M = 0.02  # and this far from each other
APPROACH_BAND_M = (geometry.BASE_RADIUS_M + 0.05, geometry.BASE_RADIUS_M + 0.20)

LAYOUT_SPECS = {
    "three_tables": LayoutSpec(
        "three_tables",
        (SubsceneSpec("table_0", "table", (1.2, 0.7), 0.75, (0.62, 0.47, 0.32, 1)),
         SubsceneSpec("table_1", "table", (0.9, 0.6), 0.72, (0.85, 0.85, 0.82, 1)),
         SubsceneSpec("table_2", "table", (0.8, 0.8), 0.70, (0.42, 0.3, 0.2, 1))),
        # a triangle with 1.0 m between the footprints at the nominal poses
        {"table_0": (0.0, 1.27, 0.0), "table_1": (-1.02, -0.50, math.radians(60)),
         "table_2": (1.01, -0.47, math.radians(-60))},
        {"table_0": TABLE_JITTER, "table_1": TABLE_JITTER, "table_2": TABLE_JITTER},
        (0.8, 1.2), 0.8, True,
        ("bottle", "red_cup", "blue_cup", "green_mug", "white_mug", "plate", "bowl", "basket", "red_cube",
         "green_cube", "blue_cube", "yellow_cube", "sponge", "duck", "toy_car"),
        {},
        (0.0, -2.2, math.pi / 2),
    ),
    "four_subscenes": LayoutSpec(
        "four_subscenes",
        (SubsceneSpec("shelf", "shelf", (0.36, 0.8), SHELF_LEVELS[1], (0.9, 0.88, 0.84, 1)),
         SubsceneSpec("sink", "sink", (0.6, 1.0), 0.86, (0.78, 0.78, 0.76, 1)),
         SubsceneSpec("table_a", "table", (1.2, 0.7), 0.75, (0.62, 0.47, 0.32, 1)),
         SubsceneSpec("table_b", "table", (0.8, 0.8), 0.72, (0.42, 0.3, 0.2, 1))),
        # shelf and sink stand with their backs 0.10 m off the north and the east wall
        {"shelf": (-1.3, ROOM_HALF_M - 0.10 - 0.18, -math.pi / 2),
         "sink": (ROOM_HALF_M - 0.10 - 0.30, 0.8, math.pi),
         "table_a": (-1.2, 1.2, 0.0), "table_b": (0.95, -0.45, 0.0)},
        {"shelf": WALL_JITTER, "sink": WALL_JITTER, "table_a": TABLE_JITTER, "table_b": TABLE_JITTER},
        (0.7, 1.3), 0.7, False,
        ("bottle", "pot", "sponge", "basket", "red_cup", "blue_mug", "plate", "red_cube", "green_cube",
         "yellow_cube", "duck", "toy_car"),
        {"bottle": ("shelf", "level_1"), "pot": ("table_a", "top"), "sponge": ("sink", "counter"),
         "basket": ("table_b", "top")},
        (-0.6, -2.2, math.pi / 2),
    ),
}


# ---- generated rooms: ``tables_<n>`` -------------------------------------------------------------
#: ``tables_<n>``: a room drawn per seed with n tables (``N_TABLES_RANGE``) of drawn sizes and heights,
#: in a square room of ``AREA_PER_SUBSCENE_M2`` per table, with obstacles at the fixed layouts' density
GENERATED_PREFIX = "tables_"
N_TABLES_RANGE = (3, 10)  # inclusive
#: the paper's appendix room: about 200 m^2 for 10 subscenes
AREA_PER_SUBSCENE_M2 = 20.0
#: side tables (0.6 x 0.5 m) to desks and dining tables (1.4 x 0.9 m), 0.65-0.80 m high: inside what the
#: Panda reaches from the base at both ends (the fixed layouts' surfaces span 0.42-0.86 m)
TABLE_LENGTH_RANGE_M, TABLE_DEPTH_RANGE_M, TABLE_HEIGHT_RANGE_M = (0.6, 1.4), (0.5, 0.9), (0.65, 0.80)
TABLE_RGBA = ((0.62, 0.47, 0.32, 1), (0.85, 0.85, 0.82, 1), (0.42, 0.3, 0.2, 1), (0.55, 0.55, 0.58, 1),
              (0.75, 0.62, 0.45, 1))
#: every pair of tables at least the three-table room's 0.8 m apart (the base passes between them), and
#: each one's nearest within 4 m (a room, not tables scattered along the walls)
GENERATED_GAP_RANGE_M = (0.8, 4.0)
GENERATED_WALL_GAP_M = 0.6  # a table's footprint stays this far from the walls (the base gets round it)
GENERATED_START_GAP_M = 1.0  # and this far from the robot's start
#: the fixed layouts' obstacle density: 2-3 boxes and 1-2 chairs in 36 m^2
BOXES_PER_M2 = (2 / 36, 3 / 36)
CHAIRS_PER_M2 = (1 / 36, 2 / 36)


#: ``tables``: the number of tables drawn per seed too, uniformly in this range (inclusive)
VARYING_TABLES, VARYING_TABLES_RANGE = "tables", (3, 6)


def generated_tables(layout: str) -> tuple[int, int] | None:
    """The inclusive range of table counts of a generated layout (``tables_<n>``: (n, n); ``tables``:
    ``VARYING_TABLES_RANGE``), None for a fixed layout; raises on a name that is neither."""
    if layout in LAYOUT_SPECS:
        return None
    if layout == VARYING_TABLES:
        return VARYING_TABLES_RANGE
    head, _, tail = str(layout).partition(GENERATED_PREFIX)
    lo, hi = N_TABLES_RANGE
    if head == "" and tail.isdigit() and lo <= int(tail) <= hi:
        return int(tail), int(tail)
    raise ValueError(f"unknown layout {layout!r}: use one of {LAYOUTS}, {GENERATED_PREFIX}<n> with n in {lo}..{hi} "
                     f"or {VARYING_TABLES} ({VARYING_TABLES_RANGE[0]}-{VARYING_TABLES_RANGE[1]} tables; generated rooms "
                     "need objects=families)")


def _generated_spec(n: int, rng: np.random.Generator) -> LayoutSpec:
    """The spec of one ``tables_<n>`` room: the tables' sizes, heights and poses, the room's size and its
    obstacle slots, all drawn from ``rng``."""
    half = 0.5 * math.sqrt(n * AREA_PER_SUBSCENE_M2)
    start = (0.0, -half + 0.8, math.pi / 2)
    names = [f"table_{i}" for i in range(n)]
    lo, hi = GENERATED_GAP_RANGE_M
    for _ in range(500):
        subs = tuple(SubsceneSpec(nm, "table", (round(float(rng.uniform(*TABLE_LENGTH_RANGE_M)), 3),
                                                round(float(rng.uniform(*TABLE_DEPTH_RANGE_M)), 3)),
                                  round(float(rng.uniform(*TABLE_HEIGHT_RANGE_M)), 3),
                                  TABLE_RGBA[int(rng.integers(len(TABLE_RGBA)))]) for nm in names)
        poses: dict = {}
        feet: list = []
        for s in subs:
            for _ in range(200):
                p = rng.uniform(-half, half, 2)
                yaw = float(rng.uniform(-math.pi / 2, math.pi / 2))
                F = rect_polygon(p, s.size, yaw)
                if not _inside_room(F, GENERATED_WALL_GAP_M, half):
                    continue
                if convex_gap(F, O._circle(geometry.BASE_RADIUS_M) + np.asarray(start[:2])) < GENERATED_START_GAP_M:
                    continue
                if feet and min(convex_gap(F, Q) for Q in feet) < lo:
                    continue
                poses[s.name] = (float(p[0]), float(p[1]), yaw)
                feet.append(F)
                break
            else:
                break
        if len(poses) < n or _gaps(subs, poses).min(1).max() > hi:
            continue
        area = (2 * half) ** 2
        n_boxes = tuple(max(1, round(r * area)) for r in BOXES_PER_M2)
        n_chairs = tuple(max(1, round(r * area)) for r in CHAIRS_PER_M2)
        # as many slots as the room may hold, cycling through the fixed rooms' box and chair shapes
        boxes = [o for o in OBSTACLE_SLOTS if o.kind == "box"]
        chairs = [o for o in OBSTACLE_SLOTS if o.kind == "chair"]
        slots = tuple(ObstacleSpec(f"box_{i}", "box", boxes[i % len(boxes)].size) for i in range(n_boxes[1]))
        slots += tuple(ObstacleSpec(f"chair_{i}", "chair", chairs[i % len(chairs)].size) for i in range(n_chairs[1]))
        return LayoutSpec(f"{GENERATED_PREFIX}{n}", subs, poses, {s.name: ((0, 0), (0, 0), (0, 0)) for s in subs},
                          GENERATED_GAP_RANGE_M, lo, False, (), {}, start, half, slots, n_boxes, n_chairs)
    raise RuntimeError(f"no arrangement of {n} tables met the gaps {GENERATED_GAP_RANGE_M} m in {500} draws")


def layout_spec(layout: str, rng: np.random.Generator | None = None) -> LayoutSpec:
    """The spec of ``layout``: a fixed one's, or a generated room's drawn from ``rng`` (required): the
    number of tables first where the layout lets it vary."""
    counts = generated_tables(layout)
    if counts is None:
        return LAYOUT_SPECS[layout]
    if rng is None:
        raise ValueError(f"layout {layout!r} is drawn per room: pass the room's rng")
    lo, hi = counts
    return _generated_spec(lo if lo == hi else int(rng.integers(lo, hi + 1)), rng)


@dataclass(frozen=True)
class ObjectPlacement:
    subscene: str
    surface: str
    x: float
    y: float
    z: float  # bottom of the object (= surface height)
    yaw: float


@dataclass(frozen=True)
class RoomLayout:
    """One sampled room: poses (x, y, yaw) in the map frame."""

    layout: str
    subscenes: dict
    obstacles: dict  # present obstacles only
    objects: dict  # name -> ObjectPlacement
    robot_start: tuple
    spec: LayoutSpec | None = None  # the layout's spec (a generated room's own)


# ---- sampling -----------------------------------------------------------------------------------
def subscene_footprint(spec: SubsceneSpec, pose) -> np.ndarray:
    return rect_polygon(pose[:2], spec.size, pose[2])


def _gaps(specs, poses) -> np.ndarray:
    n = len(specs)
    G = np.full((n, n), np.inf)
    P = [subscene_footprint(s, poses[s.name]) for s in specs]
    for i in range(n):
        for j in range(i + 1, n):
            G[i, j] = G[j, i] = convex_gap(P[i], P[j])
    return G


def subscene_gaps(layout: str, poses: dict) -> dict:
    """Footprint gaps (m) between every pair of subscenes: {(a, b): gap}."""
    specs = LAYOUT_SPECS[layout].subscenes
    G = _gaps(specs, poses)
    return {(a.name, b.name): float(G[i, j])
            for i, a in enumerate(specs) for j, b in enumerate(specs) if i < j}


def _inside_room(P: np.ndarray, margin: float, half: float = ROOM_HALF_M) -> bool:
    return bool(np.all(np.abs(P) <= half - margin))


def _sample_subscenes(spec: LayoutSpec, rng) -> dict:
    lo, hi = spec.gap_range
    for _ in range(500):
        poses = {}
        for s in spec.subscenes:
            x0, y0, a0 = spec.nominal[s.name]
            (dxl, dxh), (dyl, dyh), (dal, dah) = spec.jitter[s.name]
            d = rot2(a0) @ [rng.uniform(dxl, dxh), rng.uniform(dyl, dyh)]
            poses[s.name] = (x0 + d[0], y0 + d[1], a0 + rng.uniform(dal, dah))
        if not all(_inside_room(subscene_footprint(s, poses[s.name]), 0.02, spec.room_half) for s in spec.subscenes):
            continue
        G = _gaps(spec.subscenes, poses)
        g = G[np.triu_indices(len(G), 1)] if spec.all_pairs else G.min(1)
        if np.all((g >= lo) & (g <= hi)) and G.min() >= spec.min_gap:
            return poses
    raise RuntimeError(f"no subscene arrangement of {spec.name!r} met the gap range {spec.gap_range}")


def _grid(res: float = 0.05, half: float = ROOM_HALF_M):
    c = np.arange(-half + res / 2, half, res)
    X, Y = np.meshgrid(c, c)  # [iy, ix]
    return X, Y


def _rect_distance(X, Y, centre, size, yaw) -> np.ndarray:
    """Distance of grid points to a rotated rectangle (0 inside)."""
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = X - centre[0], Y - centre[1]
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    ex, ey = np.maximum(np.abs(lx) - size[0] / 2, 0), np.maximum(np.abs(ly) - size[1] / 2, 0)
    return np.hypot(ex, ey)


def base_reachability(spec: LayoutSpec, subscenes: dict, obstacles: dict, res: float = 0.05) -> dict:
    """Fraction of each subscene's approach band (base centre 0.35-0.50 m from its footprint; the
    front only for a shelf/sink) where the base fits and which it can reach from its start pose."""
    from scipy import ndimage

    L = spec.room_half
    X, Y = _grid(res, L)
    occ = np.zeros(X.shape, bool)
    rects = [(subscenes[s.name][:2], s.size, subscenes[s.name][2]) for s in spec.subscenes]
    rects += [(obstacles[o.name][:2], o.size[:2], obstacles[o.name][2])
              for o in spec.obstacle_slots if o.name in obstacles]
    for c, sz, yaw in rects:
        occ |= _rect_distance(X, Y, c, sz, yaw) <= res / 2
    padded = np.pad(occ, 1, constant_values=True)  # the walls
    clear = ndimage.distance_transform_edt(~padded)[1:-1, 1:-1] * res
    free = clear >= geometry.BASE_RADIUS_M + 0.02
    labels, _ = ndimage.label(free)
    sx, sy = spec.robot_start[:2]
    ix, iy = int((sx + L) / res), int((sy + L) / res)
    start_label = labels[iy, ix]
    reach = (labels == start_label) & (start_label > 0)
    out = {"start_free": bool(free[iy, ix])}
    for s in spec.subscenes:
        x, y, yaw = subscenes[s.name]
        d = _rect_distance(X, Y, (x, y), s.size, yaw)
        band = (d >= APPROACH_BAND_M[0]) & (d <= APPROACH_BAND_M[1])
        if s.kind != "table":  # only in front of it
            lx = math.cos(yaw) * (X - x) + math.sin(yaw) * (Y - y)
            band &= lx > s.size[0] / 2
        band &= np.all(np.abs(np.stack([X, Y])) < L - geometry.BASE_RADIUS_M, axis=0)
        out[s.name] = float((band & reach).sum() / max(int(band.sum()), 1))
    return out


MIN_REACHABLE_FRACTION = 0.5


def _sample_obstacles(spec: LayoutSpec, subscenes: dict, rng) -> dict:
    boxes = [o for o in spec.obstacle_slots if o.kind == "box"]
    chairs = [o for o in spec.obstacle_slots if o.kind == "chair"]
    L = spec.room_half
    foot = [subscene_footprint(s, subscenes[s.name]) for s in spec.subscenes]
    start = np.asarray(spec.robot_start[:2])
    names = [s.name for s in spec.subscenes]
    for _ in range(100):
        chosen = boxes[: rng.integers(spec.n_boxes[0], spec.n_boxes[1] + 1)]
        chosen += chairs[: rng.integers(spec.n_chairs[0], spec.n_chairs[1] + 1)]
        placed: dict = {}
        polys = []
        for o in chosen:
            for _ in range(200):
                if rng.uniform() < 0.6:  # on the way between two subscenes
                    a, b = rng.choice(len(names), 2, replace=False)
                    pa, pb = np.array(subscenes[names[a]][:2]), np.array(subscenes[names[b]][:2])
                    t = rng.uniform(0.35, 0.65)
                    n = rot2(math.pi / 2) @ ((pb - pa) / np.linalg.norm(pb - pa))
                    p = pa + t * (pb - pa) + rng.uniform(-0.6, 0.6) * n
                else:
                    p = rng.uniform(-L + 0.4, L - 0.4, 2)
                yaw = rng.uniform(-math.pi, math.pi)
                P = rect_polygon(p, o.size[:2], yaw)
                if not _inside_room(P, WALL_MARGIN_M, L):
                    continue
                if min(convex_gap(P, F) for F in foot) < OBSTACLE_TABLE_GAP_M:
                    continue
                if polys and min(convex_gap(P, Q) for Q in polys) < OBSTACLE_GAP_M:
                    continue
                if convex_gap(P, O._circle(geometry.BASE_RADIUS_M) + start) < 0.3:
                    continue
                placed[o.name] = (float(p[0]), float(p[1]), float(yaw))
                polys.append(P)
                break
        if len(placed) != len(chosen):
            continue
        r = base_reachability(spec, subscenes, placed)
        if r.pop("start_free") and min(r.values()) >= MIN_REACHABLE_FRACTION:
            return placed
    raise RuntimeError(f"no obstacle arrangement of {spec.name!r} left every subscene reachable")


def _surface_rect(sub: SubsceneSpec, surf: Surface, pose) -> tuple[np.ndarray, float]:
    """(centre xy in the map, yaw) of a surface."""
    c = np.asarray(pose[:2]) + rot2(pose[2]) @ np.asarray(surf.centre)
    return c, pose[2]


def _try_place(obj: O.ObjectSpec, sub: SubsceneSpec, surf: Surface, pose, placed_polys: list, rng,
               tries: int = 150):
    if surf.clearance is not None and obj.height_m > surf.clearance - 0.12:
        return None
    c, yaw_s = _surface_rect(sub, surf, pose)
    hx, hy = surf.size[0] / 2 - PLACE_EDGE_MARGIN_M, surf.size[1] / 2 - PLACE_EDGE_MARGIN_M
    R_s = rot2(yaw_s)
    r_obj = float(np.max(np.linalg.norm(obj.footprint, axis=1)))
    for _ in range(tries):
        u = rng.uniform([-hx, -hy], [hx, hy])
        yaw = rng.uniform(-math.pi, math.pi)
        p = c + R_s @ u
        P = place_polygon(obj.footprint, p[0], p[1], yaw)
        Pl = (P - c) @ R_s  # in the surface frame
        if np.any(np.abs(Pl[:, 0]) > hx) or np.any(np.abs(Pl[:, 1]) > hy):
            continue
        if any(np.linalg.norm(q[1] - p) < r_obj + q[2] + PLACE_GAP_M and convex_gap(P, q[0]) < PLACE_GAP_M
               for q in placed_polys):
            continue
        placed_polys.append((P, p, r_obj))
        return ObjectPlacement(sub.name, surf.name, float(p[0]), float(p[1]), float(surf.height), float(yaw))
    return None


def _sample_objects(spec: LayoutSpec, subscenes: dict, rng) -> dict:
    cat = O.catalogue()
    subs = {s.name: s for s in spec.subscenes}
    polys: dict = {}  # (subscene, surface) -> placed polygons
    out: dict = {}

    def place_on(name, sub_name, surfaces) -> bool:
        sub = subs[sub_name]
        order = list(surfaces)
        rng.shuffle(order)
        for surf in order:
            placed = polys.setdefault((sub_name, surf.name), [])
            pl = _try_place(cat[name], sub, surf, subscenes[sub_name], placed, rng)
            if pl is not None:
                out[name] = pl
                return True
        return False

    for name, (sub_name, surf_name) in spec.anchors.items():
        surf = next(s for s in subs[sub_name].surfaces() if s.name == surf_name)
        if not place_on(name, sub_name, [surf]):
            raise RuntimeError(f"could not place {name!r} on {sub_name}/{surf_name}")
    rest = [n for n in spec.objects if n not in spec.anchors]
    # share the rest out evenly over the subscenes (a shuffled balanced assignment), place biggest first
    names = [s.name for s in spec.subscenes]
    share = [names[i % len(names)] for i in range(len(rest))]
    rng.shuffle(share)
    rest.sort(key=lambda n: -float(np.prod(cat[n].size[:2])))
    for name, first in zip(rest, share):
        others = [s for s in names if s != first]
        rng.shuffle(others)
        if not any(place_on(name, s, [f for f in subs[s].surfaces() if f.placeable])
                   for s in [first, *others]):
            raise RuntimeError(f"no room for {name!r} on any subscene of {spec.name!r}")
    return out


def sample_layout(layout: str, rng: np.random.Generator) -> RoomLayout:
    """Subscene poses, obstacles and object placements for ``layout`` from ``rng``."""
    if generated_tables(layout) is not None:
        raise ValueError(f"layout {layout!r} draws its tables per room and holds object families: "
                         "use objects='families' (--env.objects=families)")
    spec = LAYOUT_SPECS[layout]
    subscenes = _sample_subscenes(spec, rng)
    obstacles = _sample_obstacles(spec, subscenes, rng)
    objs = _sample_objects(spec, subscenes, rng)
    return RoomLayout(layout, subscenes, obstacles, objs, tuple(spec.robot_start), spec)


# ---- object families (opt-in: ``TammaRoomSim(objects="families")``) ----------------------------
@dataclass(frozen=True)
class FamilyRoom:
    """What a family room of a layout holds: per category an inclusive range of instances (the
    first instance of a category is its primary), and the categories whose primary the layout's
    long task fixes on a surface (as ``LayoutSpec.anchors`` does by name)."""

    counts: dict  # category -> (min, max)
    anchors: dict  # category -> (subscene, surface)
    required: tuple = ("bottle",)  # categories whose primary must be placed (the bottle holds the liquid)


FAMILY_ROOMS = {
    "three_tables": FamilyRoom(
        {"bottle": (1, 1), "basket": (1, 1), "plate": (1, 2), "bowl": (1, 2), "pot": (0, 1), "cup": (1, 3),
         "mug": (1, 2), "cube": (2, 4), "sponge": (1, 2), "toy": (1, 3)},
        {}),
    "four_subscenes": FamilyRoom(
        {"bottle": (1, 1), "pot": (1, 1), "sponge": (1, 2), "basket": (1, 1), "plate": (1, 1), "bowl": (0, 1),
         "cup": (1, 2), "mug": (1, 2), "cube": (2, 4), "toy": (1, 3)},
        {"bottle": ("shelf", "level_1"), "pot": ("table_a", "top"), "sponge": ("sink", "counter"),
         "basket": ("table_b", "top")}),
}


def family_room(layout: str, spec: LayoutSpec | None = None) -> FamilyRoom:
    """What a family room of ``layout`` holds: a fixed layout's ``FAMILY_ROOMS`` entry; a generated
    room of n tables (``spec``'s; without it the layout's largest n) the three-table room's counts per
    table, times n (at most as many instances of a category as its smaller split's palette has
    colours, so that instructions can name each; one bottle: the liquid starts in it), no anchors."""
    from .families import COLOURS

    counts = generated_tables(layout)
    if counts is None:
        return FAMILY_ROOMS[layout]
    n = len(spec.subscenes) if spec is not None else counts[1]
    base = FAMILY_ROOMS["three_tables"].counts
    counts = {}
    for c, (lo, hi) in base.items():
        cap = min(len(p) for p in COLOURS[c].values())
        counts[c] = (1, 1) if c == "bottle" else (min(round(lo * n / 3), cap), min(max(hi, round(hi * n / 3)), cap))
    return FamilyRoom(counts, {})


#: a category's second instance goes to its primary's subscene first this often (a same-category
#: distractor on one table: the instruction's colour is what tells them apart)
SAME_TABLE_DISTRACTOR_P = 0.5
#: Dirichlet concentration of the subscenes' shares of a room's objects: at 1 a three-table room put
#: all 14 objects on one table now and then (no cross-table task); at 2 the shares still vary
SHARE_CONCENTRATION = 2.0


def primaries(specs: dict) -> dict[str, str]:
    """category -> the name of its first instance in ``specs`` (a family set's primaries)."""
    out: dict[str, str] = {}
    for name, spec in specs.items():
        out.setdefault(spec.category, name)
    return out


def _home_subscenes(specs: dict, names: list[str], fixed: dict, rng) -> dict[str, str]:
    """The subscene each object is tried on first (``fixed``: the anchored ones'): a category's second
    instance its primary's with ``SAME_TABLE_DISTRACTOR_P``; the others drawn by the room's shares
    (Dirichlet weights over the subscenes, so the number of objects per subscene varies) among the
    subscenes that hold none of its category yet, where any is left (cross-table tasks need them
    apart: two cubes on one table are no stack task)."""
    weights = rng.dirichlet(np.full(len(names), SHARE_CONCENTRATION))
    prim = primaries(specs)
    seen: collections.Counter = collections.Counter()
    home: dict[str, str] = {}
    for name, spec in specs.items():
        seen[spec.category] += 1
        if name in fixed:
            home[name] = fixed[name]
            continue
        if seen[spec.category] == 2 and rng.uniform() < SAME_TABLE_DISTRACTOR_P:
            home[name] = home[prim[spec.category]]
            continue
        taken = {home[n] for n, sp in specs.items() if n in home and sp.category == spec.category}
        free = np.array([s not in taken for s in names])
        w = weights * free if free.any() else weights
        home[name] = names[int(rng.choice(len(names), p=w / w.sum()))]
    return home


def _place_family_objects(spec: LayoutSpec, room: FamilyRoom, subscenes: dict, specs: dict, rng) -> dict:
    """Placements of a family object set: the anchored primaries on their surfaces, then the rest
    biggest first on their home subscene, else another; an object with no room anywhere is left out
    of the room (a required one raises)."""
    subs = {s.name: s for s in spec.subscenes}
    polys: dict = {}
    out: dict = {}

    def place_on(name, sub_name, surfaces) -> bool:
        order = list(surfaces)
        rng.shuffle(order)
        for surf in order:
            pl = _try_place(specs[name], subs[sub_name], surf, subscenes[sub_name],
                            polys.setdefault((sub_name, surf.name), []), rng)
            if pl is not None:
                out[name] = pl
                return True
        return False

    prim = primaries(specs)
    for category, (sub_name, surf_name) in room.anchors.items():
        surf = next(f for f in subs[sub_name].surfaces() if f.name == surf_name)
        if category in prim and not place_on(prim[category], sub_name, [surf]):
            raise RuntimeError(f"could not place {prim[category]!r} on {sub_name}/{surf_name}")
    names = [s.name for s in spec.subscenes]
    fixed = {prim[c]: sub for c, (sub, _) in room.anchors.items() if c in prim}
    home = _home_subscenes(specs, names, fixed, rng)
    required = {prim[c] for c in room.required if c in prim}
    rest = sorted((n for n in specs if n not in out), key=lambda n: (n not in required,
                                                                      -float(np.prod(specs[n].size[:2]))))
    for name in rest:
        others = [s for s in names if s != home[name]]
        rng.shuffle(others)
        if not any(place_on(name, s, [f for f in subs[s].surfaces() if f.placeable])
                   for s in [home[name], *others]) and name in required:
            raise RuntimeError(f"no room for {name!r} on any subscene of {spec.name!r}")
    return out


def sample_family_layout(layout: str, rng: np.random.Generator,
                         split: str = "train") -> tuple[RoomLayout, dict]:
    """A room of object families: subscenes and obstacles as ``sample_layout`` draws them from the same
    ``rng`` (a seed gives the catalogue room's tables and obstacles), then an object set of ``split``
    (``families.sample_objects`` with ``FAMILY_ROOMS[layout]``'s counts) placed on them.
    Returns the layout and the specs of the objects placed (those the room's MJCF holds), in order."""
    from . import families

    spec = layout_spec(layout, rng)  # a generated room's tables first
    room = family_room(layout, spec)
    subscenes = _sample_subscenes(spec, rng)
    obstacles = _sample_obstacles(spec, subscenes, rng)
    specs = families.sample_objects(room.counts, rng, split)
    placed = _place_family_objects(spec, room, subscenes, specs, rng)
    kept = {n: s for n, s in specs.items() if n in placed}
    objs = {n: placed[n] for n in kept}
    return RoomLayout(layout, subscenes, obstacles, objs, tuple(spec.robot_start), spec), kept


# ---- MJCF ---------------------------------------------------------------------------------------
def _geom_xml(name: str, g: O.Geom, cls: str, rgba=None, extra: str = "") -> str:
    col = g.rgba if g.rgba is not None else rgba
    c = f' rgba="{_f(col)}"' if col is not None else ""
    return (f'<geom name="{name}" type="{g.type}" size="{_f(g.size)}" pos="{_f(g.pos)}" quat="{_f(g.quat)}" '
            f'class="{cls}"{c}{extra}/>')


def object_body_xml(spec: O.ObjectSpec) -> str:
    """A free body of the object's geoms at one density (so that they add up to its mass); its own
    friction where the spec has one (``params["friction"]``: family instances), else the class's."""
    dens = spec.density()
    extra = f' density="{dens:.6g}"'
    if "friction" in spec.params:
        extra += f' friction="{_f(spec.params["friction"])}"'
    lines = [f'<body name="{spec.name}" pos="0 0 {PARK_Z_M}">', f'  <freejoint name="{spec.name}"/>']
    for i, g in enumerate(spec.geoms):
        lines.append("  " + _geom_xml(f"{spec.name}/g{i}", g, "object", spec.rgba, extra))
    lines.append("</body>")
    return "\n".join(lines)


def liquid_xml(n: int = O.LIQUID_PARTICLES) -> str:
    """The particles translate only (three slides: 3 dofs instead of a free joint's 6 keep the
    solver's liquid island small) and touch frictionlessly, so they never need to spin."""
    return "\n".join(
        f'<body name="liquid_{i:02d}">'
        + "".join(f'<joint name="liquid_{i:02d}_{a}" type="slide" axis="{ax}" class="liquid"/>'
                  for a, ax in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1")))
        + f'<geom name="liquid_{i:02d}" type="sphere" size="{O.LIQUID_RADIUS_M}" class="liquid"/></body>'
        for i in range(n))


def _static_body_xml(name: str, geoms, rgba) -> str:
    lines = [f'<body name="{name}" mocap="true" pos="0 0 {PARK_Z_M}">']
    lines += ["  " + _geom_xml(f"{name}/{gname}", g, "static", rgba) for gname, g in geoms]
    lines.append("</body>")
    return "\n".join(lines)


def room_xml(half: float = ROOM_HALF_M) -> str:
    L, t, H = half, WALL_THICKNESS_M, WALL_HEIGHT_M
    walls = [("wall_n", (0, L + t / 2), (L + t, t / 2)), ("wall_s", (0, -L - t / 2), (L + t, t / 2)),
             ("wall_e", (L + t / 2, 0), (t / 2, L)), ("wall_w", (-L - t / 2, 0), (t / 2, L))]
    out = [f'<geom name="floor" type="plane" size="{L + t} {L + t} 0.1" material="floor" class="floor"/>']
    out += [f'<geom name="{n}" type="box" pos="{x} {y} {H / 2}" size="{hx} {hy} {H / 2}" material="wall" '
            'class="static"/>' for n, (x, y), (hx, hy) in walls]
    return "\n    ".join(out)


def scene_xml(layout: str, width: int = 640, height: int = 480, objects: dict | None = None,
              spec: LayoutSpec | None = None) -> str:
    """Complete MJCF of ``layout`` (every pose is set by the simulator at reset) with the layout's
    catalogue objects, or the specs ``objects`` (name -> ``ObjectSpec``: a family room's set); ``spec``:
    a generated room's own (``RoomLayout.spec``)."""
    if spec is None:
        if generated_tables(layout) is not None:
            raise ValueError(f"layout {layout!r} is drawn per room: pass its spec (RoomLayout.spec)")
        spec = LAYOUT_SPECS[layout]
    r_asset, r_body, r_act = robot_xml(width, height)
    subs = "\n".join(_static_body_xml(s.name, s.geoms(), s.rgba) for s in spec.subscenes)
    obst = "\n".join(_static_body_xml(o.name, o.geoms(), None) for o in spec.obstacle_slots)
    if objects is None:
        cat = O.catalogue()
        objs = "\n".join(object_body_xml(cat[n]) for n in spec.objects)
    else:
        objs = "\n".join(object_body_xml(o) for o in objects.values())
    ca = {g: f'contype="{g}" conaffinity="{AFFINITY[g]}"' for g in AFFINITY}
    L = spec.room_half
    zfar_m, extent = max(12.0, 3.0 * L), 10.0  # the room's diagonal from a corner at most
    return f"""<mujoco model="tamma_room_{layout}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP_S}" integrator="implicitfast" cone="elliptic" impratio="{IMPRATIO:g}">
    <flag multiccd="enable" island="enable"/>
  </option>
  <statistic center="0 0 1" extent="{extent}"/>
  <visual>
    <global offwidth="{max(int(width), 640)}" offheight="{max(int(height), 480)}"/>
    <quality shadowsize="0"/>
    <map znear="{0.01 / extent}" zfar="{zfar_m / extent}"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.35 0.35 0.35" specular="0.05 0.05 0.05"/>
  </visual>
  <asset>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.58 0.52 0.46" rgb2="0.50 0.45 0.40" width="256"
             height="256" mark="random" random="0.03" markrgb="0.35 0.32 0.3"/>
    <material name="floor" texture="floor" texrepeat="{4 * L:g} {4 * L:g}"/>
    <texture name="wall" type="2d" builtin="flat" rgb1="0.86 0.85 0.80" width="256" height="256" mark="random"
             random="0.02" markrgb="0.6 0.6 0.58"/>
    <material name="wall" texture="wall" texrepeat="{2 * L:g} 2"/>
    {r_asset}
  </asset>
  <default>
    <default class="floor"><geom {ca[G_FLOOR]} friction="0.8 0.01 0.001"/></default>
    <default class="static"><geom {ca[G_STATIC]} friction="0.8 0.01 0.001"/></default>
    <default class="object"><geom {ca[G_OBJECT]} friction="{_f(O.OBJECT_FRICTION)}" condim="4"/></default>
    <default class="liquid">
      <!-- priority: the liquid's frictionless condim=1 wins over a container's condim and friction, and
           its stiff solref too: at MuJoCo's default 20 ms time constant a bead at 1 m/s sank ~2 cm into
           a 4 mm container wall and came out on the other side (LIQUID_SOLREF) -->
      <geom {ca[G_OBJECT]} condim="1" priority="2" solref="{_f(LIQUID_SOLREF)}" mass="{O.LIQUID_MASS_KG}"
            rgba="{_f(O.LIQUID_RGBA)}"/>
      <joint damping="{O.LIQUID_DAMPING}"/>
    </default>
    <default class="base"><geom {ca[G_BASE]} rgba="0.22 0.22 0.24 1"/></default>
    <default class="base_vis"><geom contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1"/></default>
    <default class="panda">
      <geom {ca[G_ARM]} rgba="0.95 0.95 0.95 1" friction="0.8 0.01 0.001"/>
      <default class="panda_finger"><geom rgba="0.25 0.25 0.27 1"/></default>
      <default class="pad">
        <geom rgba="0.12 0.12 0.12 1" friction="{_f(PAD_FRICTION)}" condim="4" priority="1"
              solref="0.01 1" solimp="0.95 0.99 0.001"/>
      </default>
    </default>
  </default>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 3" dir="0.3 0.2 -1" diffuse="0.4 0.4 0.4"
           castshadow="false"/>
    <light name="fill" directional="true" pos="0 0 3" dir="-0.3 -0.4 -1" diffuse="0.2 0.2 0.2"
           castshadow="false"/>
    {room_xml(L)}
    <body name="view_rig" mocap="true" pos="0 0 1.5">
      {camera_xml(VIEW_CAMERA, width, height)}
    </body>
{subs}
{obst}
{r_body}
{objs}
{liquid_xml()}
  </worldbody>
  {r_act}
</mujoco>"""
