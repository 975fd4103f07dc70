"""Grasp and place primitives per object category, for the Panda hand.

Object frame: z up, origin at the centre of the object's base (its footprint on the support);
``size = (sx, sy, sz)`` is the bounding box in that frame, in m. Round objects have ``sx`` (and
``sy``) as their diameter; a mug's handle is on +x (``sx = diameter + handle``), a pot's two handles
on +-x, a basket's handle arcs over it along y up to ``sz``.

TCP frame (``panda_hand_tcp``, between the fingertips): z is the approach axis (out of the hand),
y the closing axis of the fingers. A ``Grasp`` is a TCP pose ``T_obj_tcp`` plus the opening to
approach with, the pre-grasp offset back along the approach axis and the lift after closing.
Numbers from the hand model: the rubber tips reach ``FINGERTIP_PAST_TCP_M`` past the TCP and the
palm is ``PALM_BEHIND_TCP_M`` behind it; the opening is at most ``geometry.GRIPPER_MAX_WIDTH_M``.

``rank_grasps`` keeps the candidates the planner can reach without collision (pre-grasp with the
object in the scene, grasp with hand-object contact allowed) and orders them by joint distance.
Place primitives give ``T_target_obj`` (where the object's frame goes), ``place_tcp_poses`` turns
that and the grasp into TCP poses, ``pour_poses`` tilts a held container about its lip above a cup.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from tamma_lerobot.geometry.transforms import rot_y, rot_z, trans
from tamma_lerobot.robots.mobile_panda import geometry
from tamma_lerobot.vocabulary import CATEGORIES

FINGERTIP_PAST_TCP_M = 0.0096  # tip box bottom (0.0584 + 0.04525 + 0.00925) minus the TCP's 0.1034
PALM_BEHIND_TCP_M = 0.0375  # hand mesh bottom (z 0.066 in panda_hand) to the TCP
HAND_HALF_THICKNESS_M = 0.032  # hand mesh half extent along TCP x
MAX_WIDTH_M = geometry.GRIPPER_MAX_WIDTH_M
WIDTH_MARGIN_M = 0.02  # open this much wider than the part grasped (capped at MAX_WIDTH_M)
SUPPORT_CLEARANCE_M = 0.005  # fingertips and hand stay this far above the support


@dataclass(frozen=True)
class Grasp:
    """One candidate: TCP at ``T_obj_tcp`` (object frame), opened to ``width_m`` on the way in, closing
    on ``object_width_m``; pre-grasp ``pregrasp_m`` back along the approach (TCP z); lift ``lift_m``
    along the object's z after closing."""

    name: str
    T_obj_tcp: np.ndarray
    width_m: float
    object_width_m: float
    pregrasp_m: float = 0.08
    lift_m: float = 0.10
    #: open as wide as the hand goes where that is collision-free (``rank_grasps``): a grasp across a
    #: block closes on the whole object, whose estimated width and pose carry the perception's errors
    wide_first: bool = False

    @property
    def approach_obj(self) -> np.ndarray:
        return self.T_obj_tcp[:3, 2].copy()

    def T_obj_pregrasp(self) -> np.ndarray:
        return self.T_obj_tcp @ trans(0.0, 0.0, -self.pregrasp_m)

    def T_obj_lift(self) -> np.ndarray:
        """TCP after lifting, in the frame the object had before it was lifted."""
        return trans(0.0, 0.0, self.lift_m) @ self.T_obj_tcp

    def poses(self, T_x_obj: np.ndarray) -> dict[str, np.ndarray]:
        """Pre-grasp, grasp and lift TCP poses in frame x (lift along x's z: the object frame is
        assumed upright there)."""
        T = np.asarray(T_x_obj, float)
        grasp = T @ self.T_obj_tcp
        return {"pregrasp": T @ self.T_obj_pregrasp(), "grasp": grasp,
                "lift": trans(0.0, 0.0, self.lift_m) @ grasp}


# ---- pose helpers --------------------------------------------------------------------------------

def _frame(p, approach, closing) -> np.ndarray:
    z = np.asarray(approach, float)
    z = z / np.linalg.norm(z)
    y = np.asarray(closing, float)
    y = y - (y @ z) * z
    y = y / np.linalg.norm(y)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = np.cross(y, z), y, z, p
    return T


def top_down(p, closing_yaw: float) -> np.ndarray:
    """TCP at ``p`` pointing down, fingers closing along (cos yaw, sin yaw, 0)."""
    return _frame(p, [0.0, 0.0, -1.0], [math.cos(closing_yaw), math.sin(closing_yaw), 0.0])


def side(p, azimuth: float, pitch: float = 0.0) -> np.ndarray:
    """TCP at ``p`` approaching from azimuth ``azimuth`` (the hand comes in from (cos, sin, 0)),
    tilted down by ``pitch``, fingers closing horizontally (tangent), hand x up."""
    c, s = math.cos(azimuth), math.sin(azimuth)
    a = [-c * math.cos(pitch), -s * math.cos(pitch), -math.sin(pitch)]
    return _frame(p, a, [-s, c, 0.0])


#: a part wider than the hand's opening less this is not taken (the fingers need room to come down)
OPENING_CLEARANCE_M = 0.005


def _opening(part_width: float) -> float | None:
    """Opening for a part ``part_width`` wide, None when the hand cannot take it."""
    if part_width > MAX_WIDTH_M - OPENING_CLEARANCE_M:
        return None
    return min(part_width + WIDTH_MARGIN_M, MAX_WIDTH_M)


def _tip_z(z: float) -> float:
    """A top-down TCP height that keeps the fingertips off the support."""
    return max(z, FINGERTIP_PAST_TCP_M + SUPPORT_CLEARANCE_M)


def _yaws(n: int, offset: float = 0.0) -> list[float]:
    return [offset + 2 * math.pi * k / n for k in range(n)]


def _side_body(name: str, diameter: float, z: float, n_yaw: int = 8, pitches_deg=(0.0, 30.0)) -> list[Grasp]:
    """Around a vertical round body at height ``z``; TCP pulled out so the palm clears the body."""
    w = _opening(diameter)
    if w is None:
        return []
    r = diameter / 2
    z = max(z, HAND_HALF_THICKNESS_M + SUPPORT_CLEARANCE_M)
    out = []
    for pitch in map(math.radians, pitches_deg):
        for yaw in _yaws(n_yaw):
            d = max(0.0, r + 0.008 - PALM_BEHIND_TCP_M)  # radial offset of the TCP
            c, s = math.cos(yaw), math.sin(yaw)
            p = [d * c * math.cos(pitch), d * s * math.cos(pitch), z + d * math.sin(pitch)]
            out.append(Grasp(f"{name}/yaw={math.degrees(yaw):.0f}/pitch={math.degrees(pitch):.0f}",
                             side(p, yaw, pitch), w, diameter))
    return out


def _rim(name: str, radius: float, top: float, wall_m: float = 0.006, depth_m: float = 0.012,
         n_yaw: int = 8) -> list[Grasp]:
    """Pinch a vertical rim of radius ``radius`` (outer) from above, fingers closing radially."""
    out = []
    for yaw in _yaws(n_yaw):
        rr = radius - wall_m / 2
        p = [rr * math.cos(yaw), rr * math.sin(yaw), _tip_z(top - depth_m)]
        out.append(Grasp(f"{name}/yaw={math.degrees(yaw):.0f}", top_down(p, yaw), 0.04, wall_m))
    return out


def _across_box(name: str, sx: float, sy: float, z: float, yaws_per_axis: int = 2) -> list[Grasp]:
    """Top-down on a box, closing across x and/or y (those that fit), each both ways round."""
    out = []
    for width, base_yaw in ((sx, 0.0), (sy, math.pi / 2)):
        w = _opening(width)
        if w is None:
            continue
        for k in range(yaws_per_axis):
            yaw = base_yaw + math.pi * k
            out.append(Grasp(f"{name}/yaw={math.degrees(yaw):.0f}", top_down([0.0, 0.0, _tip_z(z)], yaw), w, width,
                             wide_first=True))
    return out


# ---- per category ----------------------------------------------------------------------------------

def cup_grasps(size) -> list[Grasp]:
    d, _, h = size
    return _side_body("cup/side", d, 0.6 * h) + _rim("cup/rim", d / 2, h)


def mug_grasps(size, handle_m: float | None = None) -> list[Grasp]:
    sx, sy, h = size
    d = sy
    handle = handle_m if handle_m is not None else (sx - sy if sx > sy + 1e-6 else 0.035)
    xh = d / 2 + handle / 2
    out = [Grasp("mug/handle/side", side([xh, 0.0, h / 2], 0.0, 0.0), 0.04, 0.012),
           Grasp("mug/handle/top", top_down([xh, 0.0, _tip_z(h - 0.015)], math.pi / 2), 0.04, 0.012),
           Grasp("mug/handle/top-flipped", top_down([xh, 0.0, _tip_z(h - 0.015)], -math.pi / 2), 0.04, 0.012)]
    return out + _rim("mug/rim", d / 2, h) + _side_body("mug/side", d, 0.6 * h)


def bottle_grasps(size, neck_diameter_m: float | None = None, neck_z_m: float | None = None) -> list[Grasp]:
    """Around the body at 0.4 of the height, and around the neck: half-way up it when ``neck_z_m``
    (where the neck starts, above the shoulder's cone) is known, else at 0.8 of the height."""
    d, _, h = size
    neck = neck_diameter_m if neck_diameter_m is not None else min(0.03, d)
    z_neck = (neck_z_m + h) / 2 if neck_z_m is not None else 0.8 * h
    return _side_body("bottle/body", d, 0.4 * h) + _side_body("bottle/neck", neck, z_neck)


def plate_grasps(size) -> list[Grasp]:
    d, _, h = size
    out = []
    for yaw in _yaws(8):
        rr = d / 2 - 0.01
        p = [rr * math.cos(yaw), rr * math.sin(yaw), _tip_z(h - 0.005)]
        out.append(Grasp(f"plate/edge/yaw={math.degrees(yaw):.0f}", top_down(p, yaw), 0.04, 0.02, lift_m=0.08))
    return out


def basket_grasps(size, handle_thickness_m: float = 0.015) -> list[Grasp]:
    _, _, h = size
    p = [0.0, 0.0, h - 0.015]
    return [Grasp(f"basket/handle/yaw={deg}", top_down(p, math.radians(deg)), 0.05, handle_thickness_m, lift_m=0.12)
            for deg in (0, 180)]


def cube_grasps(size) -> list[Grasp]:
    sx, sy, h = size
    z = h - min(0.02, h / 2)
    return _across_box("cube/top", sx, sy, z)


def pot_grasps(size, handle_m: float | None = None) -> list[Grasp]:
    sx, sy, h = size
    d = sy
    handle = handle_m if handle_m is not None else (max(sx - sy, 0.0) / 2 or 0.03)
    xh = d / 2 + handle / 2
    out = [Grasp(f"pot/handle/{'+' if s > 0 else '-'}x", top_down([s * xh, 0.0, _tip_z(h - 0.015)], 0.0), 0.04,
                 0.015) for s in (1.0, -1.0)]
    return out + _rim("pot/rim", d / 2, h, wall_m=0.005)


def sponge_grasps(size) -> list[Grasp]:
    sx, sy, h = size
    return _across_box("sponge/top", sx, sy, h - min(0.015, h / 2))


def toy_grasps(size) -> list[Grasp]:
    sx, sy, h = size
    return _across_box("toy/top", sx, sy, h / 2)


GRASPS: dict[str, Callable[..., list[Grasp]]] = {
    "cup": cup_grasps, "mug": mug_grasps, "bottle": bottle_grasps, "plate": plate_grasps,
    "basket": basket_grasps, "cube": cube_grasps, "pot": pot_grasps, "sponge": sponge_grasps, "toy": toy_grasps,
}
#: The categories with grasp primitives: every category but the bowl, which no task picks up (it is only
#: ever a place target, ``vocabulary.PLACE_TARGETS``).
GRASP_CATEGORIES: tuple[str, ...] = tuple(c for c in CATEGORIES if c != "bowl")


def grasps(category: str, size, **kw) -> list[Grasp]:
    """The grasp candidates for an object of ``category`` with bounding box ``size`` (m)."""
    if category not in GRASPS:
        raise KeyError(f"no grasp primitives for {category!r} (have {', '.join(GRASP_CATEGORIES)})")
    size = tuple(float(v) for v in size)
    if len(size) != 3 or min(size) <= 0:
        raise ValueError(f"size must be three positive extents (m), got {size}")
    return GRASPS[category](size, **kw)


def object_shape(category: str, size) -> tuple[object, np.ndarray]:
    """A convex collision shape for the object and its pose in the object frame: a cylinder for the
    round categories (body only, handles left out; a bowl's rim), a box otherwise, a basket's up to its full
    height (its walls' top: a box of 0.6 of it let a path carry the bottle's bottom into the rim
    of a 12 cm basket, pour room 108; a grasp of its handle is allowed to touch it anyway)."""
    from tamma_lerobot.planning import arm

    sx, sy, sz = (float(v) for v in size)
    if category in ("cup", "bottle", "plate", "bowl"):  # a bowl's box reached 3 cm past its rim (room 508)
        return arm.cylinder(sx / 2, sz), trans(0.0, 0.0, sz / 2)
    if category in ("mug", "pot"):
        return arm.cylinder(sy / 2, sz), trans(0.0, 0.0, sz / 2)
    return arm.box((sx, sy, sz)), trans(0.0, 0.0, sz / 2)


def add_object(planner, name: str, category: str, size, T_arm_obj: np.ndarray) -> None:
    """Put the object's collision shape in the planner's scene."""
    shape, T_obj_shape = object_shape(category, size)
    planner.add_shape(name, shape, np.asarray(T_arm_obj, float) @ T_obj_shape)


# ---- ranking --------------------------------------------------------------------------------------

@dataclass
class RankedGrasp:
    grasp: Grasp
    T_arm_tcp: np.ndarray
    q_grasp: np.ndarray
    q_pregrasp: np.ndarray
    cost: float  # joint distance seed -> grasp plus pre-grasp -> grasp (rad)


def _prior(g: Grasp, T_arm_obj: np.ndarray, shoulder: np.ndarray) -> float:
    """Cheap ordering before IK: approaching along the shoulder-to-object direction, hand x pointing
    away from the arm, is what the Panda does easily."""
    T = T_arm_obj @ g.T_obj_tcp
    d = T[:3, 3] - shoulder
    d3 = d / np.linalg.norm(d)
    dh = np.array([d[0], d[1], 0.0])
    dh = dh / max(np.linalg.norm(dh), 1e-9)
    return float(T[:3, 2] @ d3 + 0.3 * T[:3, 0] @ dh)


def rank_grasps(planner, candidates: Iterable[Grasp], T_arm_obj: np.ndarray, q_seed=None,
                object_name: str | None = None, max_results: int | None = None,
                check_approach: bool = False) -> list[RankedGrasp]:
    """IK-feasible candidates, cheapest first. The pre-grasp must be collision-free with everything
    (the object too, when it is in the scene as ``object_name``); at the grasp the hand may touch
    the object. ``check_approach`` also plans the straight approach line and the straight lift from
    the grasp (the hand may touch the object on both). A ``wide_first`` candidate is tried with the
    hand open to its widest first, at its own opening only where that is not free. Stops after
    ``max_results`` feasible ones (tried in a reach-friendly order)."""
    from tamma_lerobot.planning.arm import PlanningFailed, UnreachablePose
    from tamma_lerobot.robots.mobile_panda.assets import READY_Q

    T_arm_obj = np.asarray(T_arm_obj, float)
    q_seed = np.array(READY_Q if q_seed is None else q_seed, float)
    shoulder = np.asarray(planner.shoulder, float)
    order = sorted(candidates, key=lambda g: -_prior(g, T_arm_obj, shoulder))

    def touching():
        return planner.allowing(object_name) if object_name else contextlib.nullcontext()

    width0 = planner.finger_width_m
    out: list[RankedGrasp] = []
    try:
        for g0 in order:
            poses = g0.poses(T_arm_obj)
            # a block is taken with the hand open wide where the fingers are free there (dev tidy-up
            # room 500: a 46 x 59 mm block estimated ~50 mm across, opened to 70 mm, its grasp 7 mm
            # off after the look: a finger came down on it); else at the candidate's own opening
            widths = (MAX_WIDTH_M, g0.width_m) if g0.wide_first and g0.width_m < MAX_WIDTH_M else (g0.width_m,)
            for width in widths:
                g = dataclasses.replace(g0, width_m=width) if width != g0.width_m else g0
                planner.finger_width_m = width
                try:
                    with touching():
                        q_g = planner.ik(poses["grasp"], q_seed=q_seed)
                    try:  # close to the grasp solution first, so that the approach is a short straight move
                        q_p = planner.ik(poses["pregrasp"], q_seed=q_g, restarts=0)
                    except UnreachablePose:
                        q_p = planner.ik(poses["pregrasp"], q_seed=q_g)
                    if check_approach:
                        with touching():
                            planner.plan_cartesian(q_p, poses["grasp"])
                            # and the lift after it: at the edge of the arm's reach a grasp can be
                            # reached whose straight lift runs into a joint limit (dev tidy-up room
                            # 501: joint 4 jumped at the end of a car's lift, 0.71 m out from the base)
                            planner.plan_cartesian(q_g, poses["lift"], escape_start=True)
                except (UnreachablePose, PlanningFailed):
                    continue
                cost = float(np.linalg.norm(q_g - q_seed) + np.linalg.norm(q_p - q_g))
                out.append(RankedGrasp(g, poses["grasp"], q_g, q_p, cost))
                break
            if max_results is not None and len(out) >= max_results:
                break
    finally:
        planner.finger_width_m = width0
    return sorted(out, key=lambda r: r.cost)


# ---- place primitives ---------------------------------------------------------------------------------

def place_on_top(target_size, yaw: float = 0.0, clearance_m: float = 0.002) -> np.ndarray:
    """``T_target_obj`` stacking the object's base on the target's top surface (target frame = its
    base centre, z up), turned by ``yaw``."""
    return trans(0.0, 0.0, float(target_size[2]) + clearance_m) @ rot_z(yaw)


def place_inside(obj_size, container_size, yaw: float = 0.0, wall_m: float = 0.01, floor_m: float = 0.01,
                 clearance_m: float = 0.005) -> np.ndarray:
    """``T_container_obj`` standing the object on the container's inner floor (basket, pot, bowl).
    Raises ``ValueError`` when its footprint (turned by ``yaw``) does not fit inside the walls."""
    ox, oy = float(obj_size[0]), float(obj_size[1])
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    fx, fy = c * ox + s * oy, s * ox + c * oy
    ix, iy = float(container_size[0]) - 2 * wall_m, float(container_size[1]) - 2 * wall_m
    if fx > ix or fy > iy:
        raise ValueError(f"object footprint {fx:.3f} x {fy:.3f} m does not fit inside {ix:.3f} x {iy:.3f} m")
    return trans(0.0, 0.0, floor_m + clearance_m) @ rot_z(yaw)


def place_on_table(xy, table_top_z: float, yaw: float = 0.0, clearance_m: float = 0.002) -> np.ndarray:
    """``T_arm_obj`` standing the object at ``xy`` (arm frame) on a table whose top is at
    ``table_top_z`` (arm frame)."""
    return trans(float(xy[0]), float(xy[1]), float(table_top_z) + clearance_m) @ rot_z(yaw)


def place_tcp_poses(T_arm_obj: np.ndarray, grasp: Grasp, approach_m: float = 0.08) -> dict[str, np.ndarray]:
    """TCP poses to put the held object (grasped with ``grasp``) down at ``T_arm_obj``: above it by
    ``approach_m``, at it, then retreating back along the approach axis after opening."""
    place = np.asarray(T_arm_obj, float) @ grasp.T_obj_tcp
    return {"preplace": trans(0.0, 0.0, approach_m) @ place, "place": place,
            "retreat": place @ trans(0.0, 0.0, -grasp.pregrasp_m)}


def pour_poses(T_arm_target: np.ndarray, target_size, held_size, T_obj_tcp: np.ndarray,
               tilt_deg: float = 110.0, steps: int = 6, side_yaw: float | None = None,
               clearance_m: float = 0.02, inset_m: float = 0.015, return_upright: bool = True) -> list[np.ndarray]:
    """TCP poses pouring from a held container into a target cup.

    The held object (bounding box ``held_size``, grasped at ``T_obj_tcp``) comes upright beside
    the target on the side ``side_yaw`` (target frame; default: the side facing the arm), its lip
    ``inset_m`` inside the target's rim, then tilts about the lip in ``steps`` steps to ``tilt_deg``
    (and back with ``return_upright``). The lip is put as low as keeps the held object (its
    bounding box, sampled) ``clearance_m`` above the target's rim wherever it is over the target
    and above the support (the target's base plane) elsewhere.
    """
    T_arm_target = np.asarray(T_arm_target, float)
    r_t, h_t = float(target_size[0]) / 2, float(target_size[2])
    hx, hy, hh = (float(v) for v in held_size)
    if side_yaw is None:  # the held object between the arm and the target
        p = -T_arm_target[:3, :3].T @ T_arm_target[:3, 3]  # arm origin in the target frame
        side_yaw = math.atan2(p[1], p[0])
    lip_obj = np.array([hx / 2, 0.0, hh])  # the held object pours over its +x rim
    g = np.linspace(-0.5, 0.5, 5)
    gz = np.linspace(0.0, 1.0, 9)
    pts = np.array([[x * hx, y * hy, z * hh] for x in g for y in g for z in gz
                    if abs(x) == 0.5 or abs(y) == 0.5 or z in (0.0, 1.0)])  # the bounding box's surface
    # in the side frame (target frame turned so the held object sits on -x), the lip is at x_lip
    x_lip = -(r_t - inset_m)
    thetas = list(np.linspace(0.0, math.radians(tilt_deg), max(2, steps)))
    if return_upright:
        thetas += thetas[-2::-1]
    out = []
    for th in thetas:
        R = rot_y(th)  # +x of the held object goes down: it pours toward the target
        rel = (R[:3, :3] @ (pts - lip_obj).T).T  # relative to the lip
        over = np.hypot(rel[:, 0] + x_lip, rel[:, 1]) < r_t + 0.01
        z_lip = max(h_t + clearance_m, float(np.max(clearance_m - rel[:, 2])))
        if over.any():
            z_lip = max(z_lip, float(np.max(h_t + clearance_m - rel[over, 2])))
        T_side_obj = trans(x_lip, 0.0, z_lip) @ R @ trans(*(-lip_obj))
        out.append(T_arm_target @ rot_z(side_yaw + math.pi) @ T_side_obj @ np.asarray(T_obj_tcp, float))
    return out
