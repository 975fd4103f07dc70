"""The TaMMa task runner: pick & place, stacking, pouring and tidy-up across tables, by composition
of a robot to command, a world to believe and an arm planner.

``TaskRunner(robot, world, planner)`` is the same code for the simulator's oracle (``world`` is the
simulator's ground truth: an upper bound, never a perception result), for the TaMMa policy
(``world`` is what perception estimated, ``robot`` the observation-driven proxy) and for the real
mobile Panda. It uses only the robot's commands and state (``interfaces.MobileManipulator``):

- navigation: ``choose_base_goal`` on the world's occupancy grid, ``plan_base_path``,
  and ``WaypointFollower`` driving the base through ``set_base_velocity`` one control period at a
  time, its commands ramped (gently while it carries something held by friction only);
- arm: ``PandaPlanner`` with the world's collision shapes mirrored into the arm frame (tables,
  obstacles and walls as boxes/cylinders, objects as ``grasps.object_shape``), ``rank_grasps``,
  RRT-Connect to the pre-grasp, straight Cartesian approach / lift / descent / retreat, ruckig
  trajectories streamed to ``set_arm_target`` every control period;
- grasping is physical: the fingers close and friction alone holds the object; the world is told
  (``on_grasp``, ``measure_hold``, ``holding``, ``on_release``, ``on_poured``) so that it can follow.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from tamma_lerobot.geometry.polygons import place_polygon, segment_point_distance
from tamma_lerobot.geometry.transforms import rot_z, trans, yaw_of
from tamma_lerobot.planning import grasps as G
from tamma_lerobot.planning.arm import PandaPlanner, PlanningFailed, UnreachablePose
from tamma_lerobot.planning.ik import IKError
from tamma_lerobot.planning.navigation import NavigationError, WaypointFollower, choose_base_goal, plan_base_path
from tamma_lerobot.robots.mobile_panda import assets, geometry
from tamma_lerobot.robots.mobile_panda.wrist_camera import cam_to_tcp_target, held_in_view, look_poses
from tamma_lerobot.vocabulary import LONG_TASK, POUR_SUCCESS_ML, SMALL_CATEGORIES, TASK_KINDS, Task

from .grasping import grasp_candidates
from .interfaces import Held, HoldLost, MobileManipulator, SkillFailure, World
from .placement import footprint_radius, free_spots, inside_spots, object_inside, object_on, surface_at
from .pouring import pour_frames, pour_pose_at

# an upright RRT (liquid inside) keeps the held axis within this of vertical at every checked
# configuration, inside the 25 deg the whole path is then checked against
UPRIGHT_PLAN_TILT_RAD = math.radians(20.0)
# measured: 9 mm along the fingers at 140 deg (long room 100); the put-down keeps that much more clearance
POUR_SLIP_M = 0.01
# a placed object is let go this high above its support: the grasp is known to a few mm (objects
# slide in the fingers), and pressing it down would push it into (or through) a thin support
PLACE_CLEARANCE_M = 0.006
# how far above its place the held object is brought before going straight down: the first where it
# can, the shorter one where the arm cannot reach that high (dev stack room 613: a cube to stack on
# 0.75 m from the arm's mount across a wide table, the pre-place out of reach from every base pose)
PLACE_APPROACH_M = (0.08, 0.04)
READY_Q = np.array(assets.READY_Q, float)
# base limits (m/s^2, rad/s^2, m/s, rad/s): the simulated base changes its velocity at once, so the
# runner ramps the commands, gently while it carries something held by friction only
_FREE_ACC = (2.0, 4.0, geometry.BASE_MAX_LIN_MPS, geometry.BASE_MAX_ANG_RPS)
_CARRY_ACC = (0.6, 1.5, 0.5, 1.0)
# carry poses over the base: (radius from the arm mount, height above it, azimuth from the mount's
# forward axis, on the side the object was grasped), the object behind the mount (0.12 m ahead of
# the base's centre): 0.09-0.13 m from the centre, well inside the 0.30 m footprint
CARRY_TUCKED = ((0.25, 0.65, math.radians(180.0)), (0.20, 0.55, math.radians(165.0)),
                (0.15, 0.55, math.radians(135.0)))
# turns about the vertical tried for each: a round body's grasp may turn, and which turn the arm
# reaches folded depends on the grasp (on dev pour rooms 407 and 408, of 8 turns x 4 radii x 2 heights
# x 7 azimuths of collision-free IK, these three poses with some turn kept the arm within the footprint)
CARRY_TURNS = tuple(math.radians(t) for t in (-135.0, -90.0, 135.0, 90.0, 180.0, -45.0, 45.0, 0.0))
# the arm's frames whose padded positions must stay over the base while it carries and turns, and the
# padding: about a Panda link's radius (its collision meshes are 0.12-0.13 m across)
CARRY_FRAMES = ("panda_link3", "panda_link4", "panda_link5", "panda_link7", "panda_hand", "panda_hand_tcp")
ARM_LINK_RADIUS_M = 0.065


@functools.lru_cache(maxsize=1)
def _kinematics():
    from tamma_lerobot.robots.mobile_panda.kinematics import PandaKinematics

    return PandaKinematics()


def _near_any(pose, others, within_m: float = 0.05) -> bool:
    """Whether the base pose ``pose`` stands within ``within_m`` (xy) of one of ``others``."""
    return any(float(np.hypot(pose[0] - o[0], pose[1] - o[1])) < within_m for o in others)


def grasp_family(grasp_name: str) -> str:
    """A grasp's family, its name without the yaw and pitch: ``cup/rim/yaw=45`` -> ``cup/rim``."""
    return grasp_name.split("/yaw=")[0]


def retry_order(ranked, tried: list[str]) -> list:
    """The grasp solutions of ``ranked`` not in ``tried`` (grasp names), those of a family no tried
    grasp belongs to first, each group in ``ranked``'s order. A rim pinch that closed on nothing
    says the perceived rim is off by more than the wall; the same pinch at another yaw rests on the
    same rim, while a grasp around the body tolerates the error (held-out test cups: two rim pinches
    in a row closed on nothing)."""
    fams = {grasp_family(t) for t in tried}
    left = [r for r in ranked if r.grasp.name not in tried]
    return sorted(left, key=lambda r: grasp_family(r.grasp.name) in fams)


@dataclass
class RunStats:
    steps: int = 0
    max_track_err_rad: float = 0.0
    track_errs: list = field(default_factory=list)
    plan_wall_s: float = 0.0
    unexpected_contacts: list = field(default_factory=list)


class TaskRunner:
    """Runs TaMMa tasks with a mobile manipulator in a world: skills ``navigate_to_reach``, ``pick``,
    ``place`` (``on=`` / ``inside=`` / ``at=``), ``stack``, ``pour``, ``tidy_up``; ``run(task)``
    executes one task dict (see ``vocabulary.TASK_KINDS``) and judges it from the world's poses.
    Each skill raises ``SkillFailure`` with the failing stage.

    ``robot`` is commanded (``MobileManipulator``), ``world`` is believed (``World``: the
    simulator's ground truth for the oracle, perception's estimates for the policy), ``planner`` plans
    the arm (``PandaPlanner``, built when not given). ``placement_override`` ({"object", "target",
    "T_map_obj"}) is a placement to try first (the policy's imagined one).
    """

    def __init__(self, robot: MobileManipulator, world: World, planner: PandaPlanner | None = None, *,
                 standoffs_m=(0.55, 0.65, 0.75, 0.85), carry_max_lin_mps: float = 0.5, max_grasps: int = 4,
                 plan_timeout_s: float = 4.0, scene_radius_m: float = 1.4, max_base_candidates: int = 8,
                 verbose: bool = False, log_name: str = "runner", grasp_retries: int = 1, look: bool = True):
        self.robot = robot
        self.world = world
        self.planner = planner if planner is not None else PandaPlanner()
        self.standoffs_m = tuple(standoffs_m)
        self.carry_max_lin = float(carry_max_lin_mps)
        self.max_grasps, self.plan_timeout_s = int(max_grasps), float(plan_timeout_s)
        self.scene_radius_m = float(scene_radius_m)
        self.max_base_candidates = int(max_base_candidates)  # extra base poses tried beside the target
        self.verbose = verbose
        self.log_name = log_name
        self.held: Held | None = None
        self.placement_override: dict | None = None
        self.stats = RunStats()
        self.grasp_retries = int(grasp_retries)  # grasps that closed on nothing, tried again with the next
        self.grasp_log: list[dict] = []  # the grasps that closed on nothing
        self.look = bool(look)  # the closed-loop wrist look before a grasp, a place and a pour
        self.look_log: list[dict] = []  # every look (all tasks): what it looked at, why, how far it moved the pose
        self.events: list[tuple[float, str, str]] = []

    # ---- the world (where things are) -----------------------------------------------------------
    def objects(self) -> dict[str, dict]:
        return self.world.objects()

    def tables(self) -> dict[str, dict]:
        return self.world.tables()

    def spec(self, name: str):
        """The object's shape (``objects.shapes.ObjectSpec``: geoms, interior, footprint)."""
        return self.world.spec(name)

    def collision_shapes(self) -> list[dict]:
        return self.world.collision_shapes()

    def base_map(self):
        return self.world.base_map()

    def _log(self, stage: str, msg: str) -> None:
        self.events.append((self.robot.time_s, stage, msg))
        if self.verbose:
            print(f"[{self.log_name} {self.robot.time_s:7.1f}s] {stage}: {msg}", flush=True)

    # ---- low-level execution ---------------------------------------------------------------------
    def _step(self, n: int = 1) -> None:
        for _ in range(n):
            self.robot.step()
            self.stats.steps += 1

    def _execute(self, traj, hold_steps: int = 2, allowed: tuple = ()) -> float:
        """Stream ``traj`` to the arm servos, one sample per control period; returns the largest joint
        tracking error (rad) at the end of a period."""
        dt = self.robot.control_period_s
        n = max(1, math.ceil(traj.duration / dt - 1e-9))
        worst = 0.0
        for k in range(1, n + hold_steps + 1):
            q = traj.sample(min(k * dt, traj.duration))[0]
            self.robot.set_arm_target(q)
            self._step()
            worst = max(worst, float(np.abs(self.robot.arm_q() - q).max()))
            bad = [c for c in self.robot.arm_contacts() if not any(a in c[1] for a in allowed)]
            if bad and len(self.stats.unexpected_contacts) < 50:
                self.stats.unexpected_contacts.append((round(self.robot.time_s, 1), bad[0]))
        self.stats.track_errs.append(worst)
        self.stats.max_track_err_rad = max(self.stats.max_track_err_rad, worst)
        return worst

    def _gripper(self, width: float, max_s: float = 2.5) -> float:
        """Command the opening and step until the width stops changing (physical closing)."""
        self.robot.set_gripper(width)
        prev, still = self.robot.gripper_width(), 0
        for _ in range(max(1, int(max_s / self.robot.control_period_s))):
            self._step()
            w = self.robot.gripper_width()
            still = still + 1 if abs(w - prev) < 3e-4 else 0
            prev = w
            if still >= 2:
                break
        return self.robot.gripper_width()

    def _settle(self, max_s: float = 1.5) -> None:
        for _ in range(max(1, int(max_s / self.robot.control_period_s))):
            self._step()
            if self.robot.is_stable():
                break

    # ---- navigation ----------------------------------------------------------------------------------
    def _drive(self, path, goal_yaw: float, max_lin: float, timeout_s: float = 90.0, what=None) -> None:
        grid = self.base_map()
        # tight goal tolerances: the arm checks were made at the goal pose itself
        carrying = self.held is not None
        lin_acc, ang_acc, lin_max, ang_max = _CARRY_ACC if carrying else _FREE_ACC
        f = WaypointFollower(path, grid, goal_yaw=goal_yaw, max_lin_mps=min(max_lin, lin_max),
                             max_ang_rps=ang_max, pos_tol_m=0.02, yaw_tol_rad=0.02)
        dt = self.robot.control_period_s
        dv_max, dw_max = lin_acc * dt, ang_acc * dt  # acceleration limits
        v0 = w0 = 0.0
        t_end = self.robot.time_s + timeout_s
        try:
            while True:
                cmd = f.step(self.robot.base_pose())
                if cmd.done:
                    break
                v = float(np.clip(cmd.v_mps, v0 - dv_max, v0 + dv_max))
                w = float(np.clip(cmd.w_rps, w0 - dw_max, w0 + dw_max))
                v0, w0 = self.robot.set_base_velocity(v, w)
                self._step()
                if self.robot.time_s > t_end:
                    raise SkillFailure("navigate", what,
                                        f"the base did not reach its goal in {timeout_s:.0f} s")
        except NavigationError as err:
            raise SkillFailure("navigate", what, str(err)) from err
        finally:
            self.robot.set_base_velocity(0.0, 0.0)
        self._step()

    def base_pose_for(self, point_xyz, feasible=None, avoid=(), start=None):
        """A base pose from which the arm reaches ``point_xyz`` (map), without driving: the first
        candidate of the standoff rings ``standoffs_m`` (nearest to ``start``, default the robot's
        pose, first) that ``feasible(pose)`` accepts; poses within 5 cm of one in ``avoid`` are
        skipped. Returns ``(pose or None, what was tried, the candidates seen)``."""
        point = np.asarray(point_xyz, float)
        pose = self.robot.base_pose() if start is None else tuple(start)
        grid = self.base_map()
        tried, seen = [], []
        # choose_base_goal returns the candidate nearest the start in each standoff ring; rings around
        # points beside the target give other sides of it to try
        aims = [(hi, np.zeros(3)) for hi in self.standoffs_m] + [
            (hi, np.array([dx, dy, 0.0])) for hi in self.standoffs_m[1:3]
            for dx, dy in ((0.15, 0), (-0.15, 0), (0, 0.15), (0, -0.15))][:self.max_base_candidates]
        for hi, off in aims:
            try:
                cand = choose_base_goal(grid, point + off, pose, reach_m=1.0, standoff_m=(0.30, hi))
            except NavigationError as err:
                if not off.any():
                    tried.append(f"standoff <= {hi:.2f} m: {err}")
                continue
            if any(np.allclose(cand[:2], c[:2], atol=1e-6) for c in seen) or _near_any(cand, avoid):
                continue
            seen.append(cand)
            if feasible is None or feasible(cand):
                return cand, tried, seen
            tried.append(f"pose {np.round(cand, 2).tolist()} fails the arm check")
        return None, tried, seen

    def navigate_to_reach(self, point_xyz, feasible=None, what: str | None = None, avoid=(), stay=None
                          ) -> tuple[float, float, float]:
        """Drive the base to a pose from which the arm reaches ``point_xyz`` (map) (``base_pose_for``:
        ``feasible`` vets each candidate, poses near one in ``avoid`` are skipped); ``stay`` (default
        ``feasible``) vets the pose the base stands at, which it keeps if that passes. Returns the
        reached base pose."""
        point = np.asarray(point_xyz, float)
        pose = self.robot.base_pose()
        stay = feasible if stay is None else stay
        if (stay is not None and not _near_any(pose, avoid) and float(np.hypot(*(point[:2] - pose[:2]))) < 1.0
                and stay(pose)):
            self._log("navigate", f"{what}: already in reach at {np.round(pose, 2).tolist()}")
            return pose
        goal, tried, seen = self.base_pose_for(point, feasible, avoid)
        if goal is None:
            err = SkillFailure("navigate", what,
                                "no base pose from which the arm can do it: " + "; ".join(tried))
            err.arm_check = bool(seen)  # the base could get there: the arm could not do it from there
            raise err
        grid = self.base_map()
        try:
            path = plan_base_path(grid, pose[:2], goal[:2])
        except NavigationError as err:
            raise SkillFailure("navigate", what, str(err)) from err
        self._log("navigate", f"{what}: to {np.round(goal, 2).tolist()} ({path.length_m:.2f} m)")
        self._drive(path, goal[2], self.carry_max_lin if self.held else geometry.BASE_MAX_LIN_MPS, what=what)
        return self.robot.base_pose()

    def graspable_from_somewhere(self, name: str, purpose: str = "place") -> str | None:
        """Why no base pose lets the arm grasp ``name`` (one sentence), or None when one does; nothing
        moves. A task sampler uses it to draw only tasks some runner can do."""
        o = self.objects()[name]
        goal, tried, _ = self.base_pose_for(o["centre"], lambda p: bool(self._rank(name, p, 1, purpose)))
        return None if goal is not None else f"no base pose from which the arm grasps {name}: " + "; ".join(tried)

    def reachable_above(self, name: str, height_m: float = 0.15) -> str | None:
        """Why no base pose lets the hand reach, pointing down, ``height_m`` above the top of ``name``
        (where a place or a pour into it starts), or None when one does; nothing moves."""
        o = self.objects()[name]
        top = np.asarray(o["T_map_obj"], float)[:3, 3] + [0.0, 0.0, float(o["size"][2]) + height_m]

        def ok(p) -> bool:
            self._mirror(p)
            try:
                self.planner.ik(self._T_arm_map(p) @ G.top_down(top, 0.0), q_seed=self.robot.arm_q())
            except (UnreachablePose, IKError):
                return False
            return True

        goal, tried, _ = self.base_pose_for(top, ok)
        return None if goal is not None else f"no base pose from which the hand reaches above {name}: " + "; ".join(tried)

    def _reach(self, point, solve, n: int, what: str, stage: str, message: str, tries: int = 3,
               about: str | None = None):
        """Drive where ``solve(base_pose, 1)`` finds an arm solution, then ``solve(None, n)`` from the
        pose reached (the held object re-measured first). The base stops within 2 cm of the goal; when
        that is enough to lose the solution, another base pose is tried. ``about``: the object whose
        believed pose the solutions depend on; a new base pose is first sought from which they hold
        also with that object its ``position_spread_m`` farther away (where the look at the station may
        find it), and only where none exists one from which they hold for the belief (dev stack room
        613: the base stood 0.88 m from the cube to stack on, the look found it 21 mm farther, and no
        placement was left from there)."""
        point = np.asarray(point, float)
        spread = self.position_spread_m(about) if about is not None else 0.0

        def farther(p):  # the base moved back by the spread: the point that much farther from the arm
            d = point[:2] - np.asarray(p[:2], float)
            u = d / max(float(np.linalg.norm(d)), 1e-9)
            return (float(p[0] - spread * u[0]), float(p[1] - spread * u[1]), float(p[2]))

        avoid = []
        for _ in range(tries):
            # the arm check per candidate pose, once: the fallback pass meets the robust pass's candidates
            # again (the world is the same until the base drives)
            checked: dict[tuple, bool] = {}

            def plain(p, checked=checked) -> bool:
                key = tuple(round(float(v), 6) for v in p)
                if key not in checked:
                    checked[key] = bool(solve(p, 1))
                return checked[key]

            def robust(p) -> bool:
                return plain(p) and bool(solve(farther(p), 1))

            try:
                if spread > 0:
                    try:
                        self.navigate_to_reach(point, robust, what, avoid=avoid, stay=plain)
                    except SkillFailure as err:
                        if not getattr(err, "arm_check", False):
                            raise
                        self.navigate_to_reach(point, plain, what, avoid=avoid)
                else:
                    self.navigate_to_reach(point, plain, what, avoid=avoid)
            except SkillFailure as err:
                if getattr(err, "arm_check", False):  # an arm failure: name it by its stage
                    raise SkillFailure(stage, what, f"{message} from any base pose: {err.reason}") from err
                raise
            if self.held is not None:
                self._remeasure_hold()
            sols = solve(None, n)
            if sols:
                return sols
            avoid.append(self.robot.base_pose())
            self._log(stage, f"{what}: nothing plannable from the pose reached, trying another")
        raise SkillFailure(stage, what, f"{message} from the base poses reached")

    # ---- closed loop: look before acting ---------------------------------------------------------
    def _look(self, name: str, why: str, detailed=()) -> bool:
        """Aim the wrist camera at ``name`` from where the base stands (``wrist_camera.look_poses``,
        the first viewpoint the arm reaches), take a view and let the world update its pose from it
        (``World.look``). Returns whether the pose moved. The planner's scene is left as the skill's
        solutions saw it (``detailed``: a container's real geoms). Each look goes into ``look_log``. A robot
        without ``wrist_view()`` or a world without ``look()`` (the simulator's ground truth knows
        where things are) skips it."""
        # (a robot whose wrist camera gives no depth has no view to look with; asked without a frame read)
        if not self._can_look() or name not in self.objects():
            return False
        look = self.world.look
        objs = self.objects()
        o = objs[name]
        entry = {"object": name, "why": why, "t_s": round(self.robot.time_s, 1)}
        if self.held is not None:  # the camera rides on the hand: what it holds may fill the view
            frac, hides = self._held_in_view()
            if hides:
                entry.update(found=False, why_not=f"the held {self.held.name} stands in front of the wrist camera "
                                                  f"({100 * frac:.0f} % of its view)")
                self.look_log.append(entry)
                self._log("look", f"{name} ({why}): skipped, {entry['why_not']}")
                return False
        T_before = np.asarray(o["T_map_obj"], float).copy()
        ov = self.placement_override
        target = None if ov is None else ov.get("target")
        T_target_before = np.asarray(objs[target]["T_map_obj"], float).copy() if target in objs else None
        frame, why_not = self._view_of(o["centre"], name, "look", detailed)
        if frame is not None:
            res = look(name, frame)
            entry.update(res or {"found": False, "why_not": "the world cannot look"})
        else:
            entry.update(found=False, why_not=why_not)
        moved = bool(entry.get("found")) and entry.get("moved_mm", 0.0) > 0.0
        self.look_log.append(entry)
        self._log("look", f"{name} ({why}): " + (f"moved {entry['moved_mm']:.0f} mm" if moved
                                                  else entry.get("why_not", "where it was believed")))
        if T_target_before is not None and ((moved and target == name)
                                            or target in (entry.get("neighbours_moved") or ())):
            # the imagined placement moves with its target (looked at, or moved along with it)
            T_after = np.asarray(self.objects()[target]["T_map_obj"], float)
            ov["T_map_obj"] = T_after @ np.linalg.solve(T_target_before, np.asarray(ov["T_map_obj"], float))
        return moved

    def _held_in_view(self) -> tuple[float, bool]:
        """(share of the wrist view, whether it hides the view's centre) of the held object."""
        name = self.held.name
        return held_in_view(self.held.T_tcp_obj, self.objects()[name]["size"],
                            self.spec(name).params.get("bbox_centre_x", 0.0))

    def _can_look(self) -> bool:
        return bool(self.look and getattr(self.world, "look", None) is not None
                    and getattr(self.robot, "wrist_view", None) is not None
                    and getattr(self.robot, "has_wrist_depth", True))

    def _view_of(self, centre, what: str, stage: str = "look", detailed=()):
        """Aim the wrist camera at ``centre`` (map) from where the base stands (the first of
        ``wrist_camera.look_poses`` the arm plans to) and take a frame once the arm has stopped.
        Returns ``(frame, None)`` or ``(None, why not)``. A held container with liquid stays upright."""
        base = self.robot.base_pose()
        upright = self.held is not None and self._has_liquid(self.held.name)
        self._mirror(detailed=detailed)
        errors = []
        for T_map_cam in look_poses(centre, base):
            T_goal = cam_to_tcp_target(T_map_cam, base)
            try:
                traj = self._plan_to(self.robot.arm_q(), T_goal=T_goal, upright=upright, speed=0.25, what=what,
                                     stage=stage)
            except SkillFailure as err:
                errors.append(err.reason)
                continue
            held = (self.held.name,) if self.held is not None else ()
            self._execute(traj, allowed=held)
            self._step(2)  # a frame taken after the arm has stopped
            return self.robot.wrist_view(), None
        return None, "no reachable viewpoint: " + (errors[0] if errors else "none")

    def can_look_from(self, point, base_pose, n_poses: int = 6) -> bool:
        """Whether the arm, with the base at ``base_pose``, reaches one of the first ``n_poses`` camera
        poses of ``wrist_camera.look_poses`` aimed at ``point`` (IK in the mirrored scene; nothing moves)."""
        self._mirror(base_pose)
        for T_map_cam in look_poses(point, base_pose)[:n_poses]:
            try:
                self.planner.ik(cam_to_tcp_target(T_map_cam, base_pose), q_seed=READY_Q)
            except (UnreachablePose, IKError):
                continue
            return True
        return False

    def search_view(self, point, what: str):
        """Drive where the wrist camera can look at ``point`` (map; a part of a table the scan did not
        show), take a frame from there and bring the arm home. Returns ``(frame, None)`` or
        ``(None, why not)``; nothing here raises for an unreachable spot."""
        if getattr(self.robot, "wrist_view", None) is None or not getattr(self.robot, "has_wrist_depth", True):
            return None, "the wrist camera gives no depth"
        try:
            self._home(what)
            self.navigate_to_reach(point, lambda p: self.can_look_from(point, p), what=what)
            frame, why = self._view_of(point, what, "search")
            self._home(what)
        except SkillFailure as err:
            return None, err.reason
        return frame, why

    def _look_solve(self, obj: str, why: str, make, n: int, what: str, stage: str, message: str,
                    about: str | None = None, detailed=(), looks: int = 2):
        """Look at ``obj`` (``_look``) and, when the look moved it, solve again from where the base
        stands: ``make()`` gives ``(point, solve)`` for the world as it is now. Where nothing is left
        to solve from here the base drives again (``_reach``); a drive changes the localisation
        error the look had measured (dev tidy-up room 505: a cube found 72 mm off, the base drove
        3 m to reach it, and the grasp went by the old look; the hand struck a bottle beside it), so
        the look is repeated there, up to ``looks`` looks. Returns the solutions, or None when the
        first look moved nothing (the caller's stand)."""
        sols = None
        for _ in range(looks):
            if not self._look(obj, why, detailed):
                return sols
            point, solve = make()
            sols = solve(None, n)
            if sols:
                return sols
            self._log(stage, f"{what}: nothing plannable from here after the look, driving again")
            sols = self._reach(point, solve, n, what, stage, message, about=about)
        return sols

    # ---- the planner's mirror of the scene ---------------------------------------------------------
    def _T_arm_map(self, base_pose=None) -> np.ndarray:
        return np.linalg.inv(geometry.T_map_arm(self.robot.base_pose() if base_pose is None else base_pose))

    def _mirror(self, base_pose=None, exclude=(), detailed=()) -> None:
        """Fill the planner's scene (arm frame at ``base_pose``) from the world: static shapes and
        objects within ``scene_radius_m`` of the arm, objects as ``object_shape``; those in
        ``detailed`` (a container to put something in) as their real geoms."""
        pl = self.planner
        pl.clear()
        T_am = self._T_arm_map(base_pose)
        p_arm = np.linalg.inv(T_am)[:3, 3]
        # the floor under the arm (6 m across: more than the arm reaches), wherever in the room it stands
        pl.add_box("floor", (6.0, 6.0, 0.02), T_am @ trans(p_arm[0], p_arm[1], -0.011))
        for sh in self.collision_shapes():
            owner = sh["owner"]
            if owner == "floor" or (sh["dynamic"] and owner not in detailed):
                continue
            if self.held is not None and owner == self.held.name:
                continue
            T = T_am @ sh["T"]
            ext = float(np.linalg.norm(sh["size"])) if sh["type"] == "box" else float(sum(sh["size"]))
            far = np.linalg.norm(sh["T"][:2, 3] - p_arm[:2]) - ext / 2 > self.scene_radius_m
            if owner != "wall" and far:
                continue
            if sh["type"] == "box":
                pl.add_box(sh["name"], sh["size"], T)
            elif sh["type"] == "cylinder":
                pl.add_cylinder(sh["name"], sh["size"][0], sh["size"][1], T)
            elif sh["type"] == "sphere":
                pl.add_sphere(sh["name"], sh["size"][0], T)
        for name, o in self.objects().items():
            if name in exclude or name in detailed or (self.held is not None and name == self.held.name):
                continue
            if np.linalg.norm(o["centre"][:2] - p_arm[:2]) > self.scene_radius_m:
                continue
            G.add_object(pl, name, o["category"], o["size"], T_am @ o["T_map_obj"])

    def _support_names(self, table: str | None) -> list[str]:
        return [n for n in self.planner.objects() if table and n.startswith(table + "/")]

    # ---- planning helpers --------------------------------------------------------------------------
    def _timed(self, fn, *a, **kw):
        t0 = time.perf_counter()
        try:
            return fn(*a, **kw)
        finally:
            self.stats.plan_wall_s += time.perf_counter() - t0

    def _liquid_ml(self, name: str) -> float:
        return float(self.world.liquid_ml(name))

    def _has_liquid(self, name: str) -> bool:
        """A container with liquid in it (kept upright while it moves)."""
        return self.spec(name).interior is not None and self._liquid_ml(name) > 0.0

    def _upright_within(self, max_tilt_rad: float):
        """``f(q) -> bool``: the held object's axis within ``max_tilt_rad`` of vertical at ``q``."""
        if self.held is None:
            return None
        R_tcp_obj, c, fk = self.held.T_tcp_obj[:3, :3], math.cos(max_tilt_rad), self.planner.fk
        return lambda q: float((fk(q)[:3, :3] @ R_tcp_obj)[2, 2]) >= c

    def _tilt_ok(self, W: np.ndarray, max_tilt_rad: float) -> bool:
        upright = self._upright_within(max_tilt_rad)
        return upright is None or all(upright(q) for q in W)

    def _plan_to(self, q0, T_goal=None, q_goal=None, upright: bool = False, speed: float | None = None,
                 what=None, stage="plan"):
        """A trajectory from ``q0`` to the TCP pose ``T_goal`` or the joints ``q_goal``. With a pose goal
        or ``upright``, straight Cartesian lines first (``upright``: also via a point above the goal,
        turning about the vertical), which keep a held container's orientation; else RRT-Connect. With
        ``upright``, RRT paths that tilt the held container more than 25 deg (liquid inside) are
        rejected."""
        pl = self.planner
        errors = []
        if T_goal is not None or upright:
            try:
                W = self._lines_to(q0, T_goal, q_goal, upright, errors)
                return self._timed(pl.time_parameterize, W, max_tcp_speed_mps=speed)
            except PlanningFailed:
                pass
        if q_goal is None:
            try:
                q_goal = self._timed(pl.ik, T_goal, q_seed=q0)
            except UnreachablePose as err:
                raise SkillFailure(stage, what, f"{'; '.join(errors)}; IK: {err}") from err
        # an object that may have slid in the hand gets that much more clearance while it can
        slack = self.held.slack_m if self.held is not None else 0.0
        for attempt in range(6 if upright else 2):
            pad = pl.padding_m + (slack if attempt == 0 else 0.0)
            # upright: after two free tries, RRT is held to the upright configurations themselves
            keep = self._upright_within(UPRIGHT_PLAN_TILT_RAD) if upright and attempt >= 2 else None
            try:
                path = self._timed(pl.plan, q0, q_goal, timeout_s=self.plan_timeout_s, seed=attempt,
                                   padding_m=pad, constraint=keep)
            except PlanningFailed as err:
                errors.append(f"rrt: {err}")
                continue
            if upright and not self._tilt_ok(path.interpolate(0.05), math.radians(25)):
                errors.append("rrt: path tilts the held container")
                continue
            return self._timed(pl.time_parameterize, path, max_tcp_speed_mps=speed)
        raise SkillFailure(stage, what, "; ".join(errors))

    def _lines_to(self, q0, T_goal=None, q_goal=None, upright: bool = False,
                  errors: list | None = None) -> np.ndarray:
        """Joint waypoints from ``q0`` to ``T_goal`` / ``q_goal`` by straight Cartesian lines (``upright``:
        also via a point above the goal); raises ``PlanningFailed`` when none works (each route's
        reason appended to ``errors``)."""
        pl = self.planner
        errors = [] if errors is None else errors
        T_end = np.asarray(T_goal, float) if T_goal is not None else pl.fk(q_goal)
        routes = [[T_end]]
        if upright:
            T_via = T_end.copy()
            T_via[2, 3] = max(T_end[2, 3], pl.fk(q0)[2, 3]) + 0.05
            routes.append([T_via, T_end])
        for route in routes:
            try:
                W = [np.asarray(q0, float)]
                for T in route:
                    W.extend(self._timed(pl.plan_cartesian, W[-1], T, step_m=0.01, rot_step_rad=0.04,
                                         max_jump_rad=0.15).waypoints[1:])
                if q_goal is not None and np.abs(W[-1] - q_goal).max() > 1e-3:
                    # the line ended in another arm configuration: join the goal's, if near and free
                    seg = np.linspace(W[-1], q_goal, max(2, int(np.abs(q_goal - W[-1]).max() / 0.02) + 1))
                    if np.abs(q_goal - W[-1]).max() > 0.3 or any(pl.in_collision(q) for q in seg[1:]) or (
                            upright and not self._tilt_ok(seg, math.radians(25))):
                        raise PlanningFailed("the line ends in another arm configuration than the goal's")
                    W.append(np.asarray(q_goal, float))
                return np.array(W)
            except PlanningFailed as err:
                errors.append(f"cartesian ({len(route)} lines): {err}")
        raise PlanningFailed("; ".join(errors[-len(routes):]))

    def _cartesian(self, q0, T_goal, speed: float = 0.1, what=None, stage="plan", escape: bool = False):
        """A straight TCP line; ``escape``: moving away from where the arm is (lift, retreat after
        release), so a start in contact with the world model is left, not refused."""
        try:
            path = self._timed(self.planner.plan_cartesian, q0, T_goal, step_m=0.005, escape_start=escape)
            return self._timed(self.planner.time_parameterize, path, max_tcp_speed_mps=speed)
        except PlanningFailed as err:
            raise SkillFailure(stage, what, f"straight line: {err}") from err

    def _home(self, what=None) -> None:
        """Arm back to READY_Q (the driving pose) when it is not there."""
        q = self.robot.arm_q()
        if np.abs(q - READY_Q).max() < 0.02:
            return
        self._mirror()
        self.planner.finger_width_m = min(self.robot.gripper_width(), geometry.GRIPPER_MAX_WIDTH_M)
        try:
            traj = self._plan_to(q, q_goal=READY_Q, what=what, stage="home")
        except SkillFailure:
            # boxed in near the table (the RRT start tree cannot grow): up first, then home
            T_up = trans(0.0, 0.0, 0.10) @ self.planner.fk(q)
            up = self._cartesian(q, T_up, speed=0.1, what=what, stage="home", escape=True)
            self._execute(up)
            traj = self._plan_to(self.robot.arm_q(), q_goal=READY_Q, what=what, stage="home")
        self._execute(traj)

    # ---- grasp candidates ---------------------------------------------------------------------------
    def _grasp_candidates(self, o: dict, purpose: str = "place") -> list[G.Grasp]:
        return grasp_candidates(o, self.spec(o["name"]), purpose)

    def _rank(self, name: str, base_pose=None, max_results: int = 1, purpose: str = "place"):
        o = self.objects()[name]
        self._mirror(base_pose)
        T_arm_obj = self._T_arm_map(base_pose) @ o["T_map_obj"]
        cands = self._grasp_candidates(o, purpose)
        return self._timed(G.rank_grasps, self.planner, cands, T_arm_obj, q_seed=self.robot.arm_q(),
                           object_name=name, max_results=max_results, check_approach=True)

    # ---- skills ----------------------------------------------------------------------------------------
    def pick(self, name: str, purpose: str = "place") -> Held:
        """Drive to ``name``, grasp it physically, lift it and bring it to the carry pose. ``purpose``
        narrows the grasps: "pour" (a level grip on a bottle's body), "deep" (from above, to put it
        into a deep container), "place" (any)."""
        if self.held is not None:
            raise SkillFailure("pick", name, f"already holding {self.held.name!r}")
        objs = self.objects()
        if name not in objs:
            raise SkillFailure("pick", name, f"no such object (have {sorted(objs)})")
        o = objs[name]
        if not self._grasp_candidates(o, purpose):
            # no primitive of its category fits the hand (the query let it through on its fused
            # footprint less the fusion's slack): say so, not "from no base pose"
            dims = " x ".join(f"{1000 * float(v):.0f}" for v in o["size"])
            raise SkillFailure("grasp_plan", name, f"no grasp fits it: a {o['category']} estimated {dims} mm, and "
                                                   f"the hand opens {1000 * geometry.GRIPPER_MAX_WIDTH_M:.0f} mm "
                                                   f"(a grasp keeps {1000 * G.OPENING_CLEARANCE_M:.0f} mm of it free)")
        self._home(name)
        solve = lambda p, n: self._rank(name, p, n, purpose)  # noqa: E731
        ranked = self._reach(o["centre"], solve, self.max_grasps, name, "grasp_plan",
                             "no reachable, collision-free grasp", about=name)
        make = lambda: (self.objects()[name]["centre"], solve)  # noqa: E731
        ranked = self._look_solve(name, "grasp", make, self.max_grasps, name, "grasp_plan",
                                  "no reachable, collision-free grasp", about=name) or ranked
        pl = self.planner
        tried: list[str] = []
        for attempt in range(1 + self.grasp_retries):
            r, to_pre, approach = self._plan_grasp(name, ranked, tried)
            self._log("pick", f"{name}: grasp {r.grasp.name}" + (f" (retry {attempt})" if attempt else ""))
            self.robot.set_gripper(r.grasp.width_m)
            self._execute(to_pre)
            self._execute(approach, allowed=(name,))
            z0 = float(self.objects()[name]["T_map_obj"][2, 3])
            width = self._gripper(0.0)
            if width >= max(0.0025, 0.4 * r.grasp.object_width_m):  # a 4 mm cup wall squeezes to ~3.7 mm
                break
            # verified empty: open, back out along the approach, look again, and try the next grasp once
            self._gripper(geometry.GRIPPER_MAX_WIDTH_M)
            tried.append(r.grasp.name)
            self.grasp_log.append({"object": name, "grasp": r.grasp.name, "closed_mm": round(width * 1000, 1)})
            if attempt == self.grasp_retries:
                raise SkillFailure("grasp", name, f"the fingers closed to {width * 1000:.1f} mm: nothing between "
                                   f"them ({len(tried)} grasps tried: {', '.join(tried)})")
            with pl.allowing(name):
                back = self._cartesian(self.robot.arm_q(), pl.fk(r.q_pregrasp), speed=0.08, what=name,
                                       stage="grasp", escape=True)
            self._execute(back, allowed=(name,))
            # the fingers found nothing where the object was believed: look again before the retry
            # (dev tidy-up room 508: the look before the grasp had not found the cube, 90 mm off,
            # and the retry went to the same belief)
            ranked = (self._look_solve(name, "regrasp", make, self.max_grasps, name, "grasp_plan",
                                       "no reachable, collision-free grasp", about=name)
                      or self._rank(name, None, self.max_grasps, purpose))
        o = self.objects()[name]
        T_map_tcp = self.robot.T_map_tcp()
        T_tcp_obj = self.world.on_grasp(name, np.linalg.solve(T_map_tcp, o["T_map_obj"]))
        grasp = dataclasses.replace(r.grasp, T_obj_tcp=np.linalg.inv(T_tcp_obj))
        shape, T_obj_shape = G.object_shape(o["category"], o["size"])
        support = self._support_names(o["table"])
        pl.finger_width_m = min(width, geometry.GRIPPER_MAX_WIDTH_M)
        pl.attach(name, T_tcp_obj @ T_obj_shape, shape, allow=support)
        self.held = Held(name, grasp, width, T_tcp_obj)
        try:
            q = self.robot.arm_q()
            T_lift = trans(0.0, 0.0, r.grasp.lift_m) @ pl.fk(q)
            lift = self._cartesian(q, T_lift, speed=0.08, what=name, stage="lift", escape=True)
            self._execute(lift, allowed=(name,))
            dz = float(self.objects()[name]["T_map_obj"][2, 3]) - z0
            if dz < 0.5 * r.grasp.lift_m:
                raise SkillFailure("lift", name, f"the object rose {dz * 100:.1f} cm of "
                                    f"{r.grasp.lift_m * 100:.0f} cm: it slipped out of the fingers")
            for s in support:
                pl.disallow(name, s)
            self._to_carry(name)
        except SkillFailure:
            self._abort_hold()
            raise
        self._log("pick", f"{name}: held, width {width * 1000:.1f} mm")
        return self.held

    def _plan_grasp(self, name: str, ranked, tried: list[str]):
        """The first of ``ranked`` (grasp solutions) not in ``tried`` whose path to its pre-grasp and
        straight approach plan: ``(solution, path to the pre-grasp, approach)``. After a grasp that
        closed on nothing, grasps of another family come first (:func:`retry_order`)."""
        pl, q0 = self.planner, self.robot.arm_q()
        errors = []
        for r in retry_order(ranked, tried):
            pl.finger_width_m = r.grasp.width_m
            try:
                to_pre = self._plan_to(q0, q_goal=r.q_pregrasp, what=name, stage="grasp_plan")
                with pl.allowing(name):
                    approach = self._cartesian(r.q_pregrasp, r.T_arm_tcp, speed=0.08, what=name,
                                               stage="grasp_plan")
            except SkillFailure as err:
                errors.append(f"{r.grasp.name}: {err.reason}")
                continue
            return r, to_pre, approach
        raise SkillFailure("grasp_plan", name, "; ".join(errors) or f"no grasp left untried (tried {tried})")

    def _remeasure_hold(self) -> None:
        """Ask the world where the held object is in the hand now (it can slide a little in the
        fingers while the base drives) and update the grasp and the planner's attached shape."""
        h = self.held
        try:
            T_tcp_obj = self.world.measure_hold(h.name, h.T_tcp_obj)
        except HoldLost as err:
            self._abort_hold()
            raise SkillFailure("carry", h.name, str(err)) from err
        if T_tcp_obj is None:
            return
        slip = float(np.linalg.norm(T_tcp_obj[:3, 3] - h.T_tcp_obj[:3, 3]))
        self._log("hold", f"{h.name} moved {slip * 1000:.0f} mm in the hand: grasp re-measured")
        h.T_tcp_obj = T_tcp_obj
        h.grasp = dataclasses.replace(h.grasp, T_obj_tcp=np.linalg.inv(T_tcp_obj))
        o = self.objects()[h.name]
        shape, T_obj_shape = G.object_shape(o["category"], o["size"])
        self.planner.detach()
        self.planner.attach(h.name, T_tcp_obj @ T_obj_shape, shape)

    def _abort_hold(self) -> None:
        """Open the hand and forget the hold: the object dropped (or is let go) where it is."""
        self.robot.set_gripper(geometry.GRIPPER_MAX_WIDTH_M)
        self._step(5)
        self.planner.detach()
        self._release(None)

    def _release(self, support_z: float | None) -> None:
        h, self.held = self.held, None
        if h is not None:
            self.world.on_release(h.name, h.T_tcp_obj, support_z)

    def _holding(self, name: str, tol_m: float = 0.02) -> bool:
        """The object still sits where the grasp put it relative to the TCP (as the world can tell)."""
        return self.world.holding(name, self.held.T_tcp_obj, tol_m)

    def _beyond_base_m(self, q, held_size_m=None) -> float:
        """How far (m, horizontally) the arm at ``q`` and the object it holds (its size (x, y, z) m;
        None: the arm alone) reach beyond the base's footprint (``geometry.BASE_RADIUS_M`` from its
        centre): the links' frames padded by ``ARM_LINK_RADIUS_M`` and the object's footprint. At 0
        or less, turning in place sweeps nothing that the base's own path did not clear."""
        kin = _kinematics()
        T_base_arm = geometry.T_BASE_ARM
        reach = max(float(np.hypot(*(T_base_arm @ kin.T_arm(q, f))[:2, 3])) + ARM_LINK_RADIUS_M
                    for f in CARRY_FRAMES)
        if held_size_m is not None and self.held is not None:
            T_base_obj = T_base_arm @ kin.T_arm(q, "panda_hand_tcp") @ self.held.T_tcp_obj
            reach = max(reach, float(np.hypot(*T_base_obj[:2, 3])) + 0.5 * float(np.hypot(*held_size_m[:2])))
        return reach - geometry.BASE_RADIUS_M

    def _to_carry(self, name: str) -> None:
        """Pull the held object back over the base, upright, its bottom 0.55-0.65 m above the arm
        mount (0.95 m or more above the floor: clear of the tables and what stands on them). Tucked
        first: the object behind the mount (``CARRY_TUCKED``), turned about the vertical with its
        grasp (``CARRY_TURNS``) to the first pose whose collision-free IK keeps the arm and the object
        over the base's footprint (``_beyond_base_m`` <= 0): held out toward where it was grasped, the
        arm reached 0.29 m beyond it, and while the base turned in place beside a table the elbow
        struck its top and the bottle dropped (dev pour room 407). Held out only when no tucked pose
        is plannable."""
        pl = self.planner
        q = self.robot.arm_q()
        T_arm_tcp = pl.fk(q)
        T_arm_obj = T_arm_tcp @ self.held.T_tcp_obj
        az = math.atan2(T_arm_obj[1, 3], T_arm_obj[0, 3])
        side = 1.0 if az >= 0 else -1.0
        upright = self._has_liquid(name)
        size = self.objects()[name]["size"]
        errors = []

        def goal(rad: float, z: float, a: float, turn: float) -> np.ndarray:
            T_goal_obj = T_arm_obj.copy()
            T_goal_obj[:3, :3] = rot_z(a - az + turn)[:3, :3] @ T_arm_obj[:3, :3]  # the grasp turns with it
            T_goal_obj[:3, 3] = (rad * math.cos(a), rad * math.sin(a), max(z, T_arm_obj[2, 3]))
            return T_goal_obj @ self.held.grasp.T_obj_tcp

        goals = []
        for rad, z, a in CARRY_TUCKED:
            for turn in CARRY_TURNS:
                T_goal = goal(rad, z, side * a, turn)
                try:
                    q_goal = pl.ik(T_goal, q_seed=q)
                except (UnreachablePose, IKError):
                    continue
                if self._beyond_base_m(q_goal, size) <= 0:
                    goals.append((T_goal, q_goal))
                    break
            if goals:
                break
        tucked = len(goals)
        goals += [(goal(rad, z, az, 0.0), None) for rad, z in ((0.40, 0.55), (0.35, 0.55), (0.45, 0.50),
                                                                (0.30, 0.60), (0.50, 0.45))]
        for k, (T_goal, q_goal) in enumerate(goals):
            try:
                traj = self._plan_to(q, T_goal, q_goal=q_goal, upright=upright, speed=0.15, what=name,
                                     stage="carry")
            except SkillFailure as err:
                errors.append(err.reason)
                continue
            if k < tucked and self._beyond_base_m(traj.sample(traj.duration)[0], size) > 0:
                errors.append("the tucked carry pose's plan reaches beyond the base")
                continue
            self._execute(traj, allowed=(name,))
            if not self._holding(name):
                raise SkillFailure("carry", name,
                                    "the object slipped in the hand on the way to the carry pose")
            return
        raise SkillFailure("carry", name, "no carry pose: " + " | ".join(errors[:2]))

    # ---- placing -----------------------------------------------------------------------------------
    def _interior_floor(self, name: str) -> float:
        it = self.spec(name).interior
        return float(it.profile[0][0] if it.kind == "revolved" else it.dims[2])

    def _place_goals(self, name: str, on=None, inside=None, at=None, table=None
                     ) -> tuple[list, np.ndarray, list]:
        """Candidate object poses (map) for the placement, the point to drive to and the planner names
        the held object may touch at the end of its descent; ``placement_override`` first."""
        goals, point, touch = self._placement_candidates(name, on, inside, at, table)
        ov = self.placement_override
        if ov is not None and ov.get("object") == name and (on or inside) in (ov.get("target"), None):
            T = np.asarray(ov["T_map_obj"], float)
            goals = [T] + [g for g in goals if np.linalg.norm(g[:3, 3] - T[:3, 3]) > 1e-6]
        return goals, point, touch

    def _placement_candidates(self, name: str, on=None, inside=None, at=None, table=None
                              ) -> tuple[list, np.ndarray, list]:
        objs = self.objects()
        spec = self.spec(name)
        goals = []
        yaws = [k * math.pi / 4 for k in range(8)]
        if on is not None:
            if on not in objs:
                raise SkillFailure("place_plan", name, f"no target {on!r}")
            t = objs[on]
            for a in yaws:
                goals.append(t["T_map_obj"] @ G.place_on_top(t["size"], a, clearance_m=PLACE_CLEARANCE_M))
            return goals, t["centre"] + [0, 0, t["size"][2] / 2], [on]
        if inside is not None:
            if inside not in objs or self.spec(inside).interior is None:
                raise SkillFailure("place_plan", name, f"{inside!r} is not a container here")
            c = objs[inside]
            Tc = c["T_map_obj"]
            floor = self._interior_floor(inside)
            # on the floor where the planner lets the hand in; else released with the hand (its body
            # is 20 cm wide along the closing axis) above the rim, and the object drops the last cm
            hx, hy, back = G.HAND_HALF_THICKNESS_M, 0.105, G.PALM_BEHIND_TCP_M
            corners = np.array([[x, y, z, 1.0] for x in (-hx, hx) for y in (-hy, hy)
                                for z in (-back, -back - 0.06)])
            hand_low = float((corners @ self.held.grasp.T_obj_tcp.T)[:, 2].min())
            z_low = floor + 2 * PLACE_CLEARANCE_M  # a thin floor (the basket's 6 mm): never press on it
            z_high = max(z_low, self.spec(inside).size[2] + 0.01 - hand_low)
            # other objects already inside: keep the footprint away from theirs
            others = []
            for n2, o2 in objs.items():
                if n2 in (name, inside):
                    continue
                p = np.linalg.solve(Tc, np.r_[o2["T_map_obj"][:3, 3] + [0, 0, 0.005], 1.0])[:3]
                if self.spec(inside).interior.contains(p[None])[0]:
                    Tl = np.linalg.solve(Tc, o2["T_map_obj"])
                    fp = self.spec(n2).footprint
                    others.append(place_polygon(fp, Tl[0, 3], Tl[1, 3], yaw_of(Tl)))
            scored = []
            for x, y, a, key in inside_spots(spec, self.spec(inside), others, yaws):
                for z in sorted({z_low, z_high}):
                    scored.append((z, *key, Tc @ trans(x, y, z) @ rot_z(a)))
            scored.sort(key=lambda s: s[:3])
            goals = [s[3] for s in scored]
            if not goals:
                raise SkillFailure("place_plan", name, f"{name!r} does not fit inside {inside!r}")
            names = [f"{inside}/g{k}" for k in range(len(self.spec(inside).geoms))]
            return goals, c["centre"], names
        if at is not None:
            x, y = float(at[0]), float(at[1])
            tab, h = self._surface_at(x, y, table)
            for a in yaws:
                goals.append(trans(x, y, h + PLACE_CLEARANCE_M) @ rot_z(a))
            return goals, np.array([x, y, h + spec.size[2] / 2]), [f"{tab}/top"]
        raise SkillFailure("place_plan", name, "say where: on=, inside= or at=")

    def _surface_at(self, x: float, y: float, table: str | None = None) -> tuple[str, float]:
        hit = surface_at(self.tables(), x, y, table)
        if hit is None:
            raise SkillFailure("place_plan", None, f"({x:.2f}, {y:.2f}) is on no table surface")
        return hit

    def free_spots(self, table: str, name: str, near_xy=None, step_m: float = 0.04,
                   gap_m: float = 0.03, keep_m: dict | None = None) -> list:
        """(x, y) on ``table`` where ``name``'s footprint keeps ``gap_m`` from every other object
        (``gap_m + keep_m[other]`` from those ``keep_m`` names) and 4 cm from the edge, nearest
        ``near_xy`` first (``placement.free_spots``)."""
        return free_spots(self.tables()[table], self.objects(), self.spec, name, near_xy, step_m, gap_m, keep_m)

    def position_spread_m(self, name: str) -> float:
        """How far ``name``'s believed position may be from where it is (the world's
        ``position_spread_m``; a world that knows the truth, or does not say, gives 0)."""
        f = getattr(self.world, "position_spread_m", None)
        return float(f(name)) if f is not None else 0.0

    def _release_width(self) -> float:
        """Opening that lets go of the held object without reaching far out (neighbours, walls)."""
        return min(self.held.width_m + 0.015, geometry.GRIPPER_MAX_WIDTH_M)

    def _place_solutions(self, goals, base_pose=None, max_results: int = 1, detailed=()):
        """IK-feasible (pre-place, place) joint pairs for the candidate object poses, approached from
        ``PLACE_APPROACH_M[0]`` above, or where none is, from the shorter approaches after it."""
        self._mirror(base_pose, detailed=detailed)
        T_am = self._T_arm_map(base_pose)
        q_seed = self.robot.arm_q()
        held = self.objects()[self.held.name]
        out = []
        for approach in PLACE_APPROACH_M:
            self._place_solutions_at(goals, T_am, q_seed, held, approach, max_results, detailed, out)
            if out:
                break
        return sorted(out, key=lambda s: s[0])

    def _place_solutions_at(self, goals, T_am, q_seed, held, approach_m, max_results, detailed, out) -> None:
        """Append to ``out`` the solutions of ``goals`` approached from ``approach_m`` above."""
        pl = self.planner
        for T_map_obj in goals:
            poses = G.place_tcp_poses(T_am @ T_map_obj, self.held.grasp, approach_m=approach_m)
            try:
                q_pre = self._timed(pl.ik, poses["preplace"], q_seed=q_seed)
                with contextlib.ExitStack() as st:
                    for n in detailed:
                        geoms = [f"{n}/g{k}" for k in range(len(self.spec(n).geoms))]
                        st.enter_context(pl.allowing(self.held.name, geoms))
                    q_pl = self._timed(pl.ik, poses["place"], q_seed=q_pre, restarts=0)
            except (UnreachablePose, IKError):
                continue
            if np.abs(q_pl - q_pre).max() > 0.6:
                continue
            w0 = pl.finger_width_m
            pl.finger_width_m = self._release_width()  # the fingers open a little there
            try:
                if pl.in_collision(q_pl) or self._blocks_home(held, T_am @ T_map_obj):
                    continue
            finally:
                pl.finger_width_m = w0
            out.append((float(np.linalg.norm(q_pre - q_seed)), T_map_obj, poses, q_pre, q_pl))
            if len(out) >= max_results:
                break

    def _blocks_home(self, o: dict, T_arm_obj: np.ndarray) -> bool:
        """The object ``o`` (an ``objects()`` entry) put down at ``T_arm_obj`` would stand where the
        hand is in the driving pose (``READY_Q``, from the same base pose): the arm could let go but
        never get home. A tall bottle put down 45 cm in front of the base does that."""
        pl = self.planner
        G.add_object(pl, "_placed", o["category"], o["size"], T_arm_obj)
        try:
            pairs = pl.collision_pairs(READY_Q)
        finally:
            pl.remove("_placed")
        return any("_placed" in p and o["name"] not in p for p in pairs)

    def place(self, name: str | None = None, on: str | None = None, inside: str | None = None, at=None,
              table: str | None = None, drive: bool = True) -> dict:
        """Put the held object down: ``on`` another object's top, ``inside`` a container, or ``at``
        (x, y) on a table; ``drive=False``: from where the base stands, or not at all. Returns the
        object's entry in the world after it came to rest."""
        if self.held is None or (name is not None and name != self.held.name):
            raise SkillFailure("place", name, "not holding it")
        name = self.held.name
        self._remeasure_hold()
        goals, point, touch = self._place_goals(name, on, inside, at, table)
        detailed = (inside,) if inside else ()
        pl = self.planner
        if drive:
            sols = self._reach(point, lambda p, n: self._place_solutions(goals, p, n, detailed), 6, name,
                               "place_plan", "no reachable placement", about=on or inside)
        else:
            sols = self._place_solutions(goals, None, 6, detailed)
            if not sols:
                raise SkillFailure("place_plan", name, "no reachable placement from where the base stands")
        if on or inside:  # look at the support or the container; the placement follows it
            now = {}

            def make():
                now["goals"] = g = self._place_goals(name, on, inside, at, table)
                return g[1], lambda p, n: self._place_solutions(g[0], p, n, detailed)

            again = self._look_solve(on or inside, "place", make, 6, name, "place_plan",
                                     "no reachable placement", about=on or inside, detailed=detailed)
            if again is not None:
                sols, (goals, point, touch) = again, now["goals"]
        upright = self._has_liquid(name)
        errors, plan = [], None
        touch_all = list(touch) + ([n for n in pl.objects() if inside and n.startswith(inside + "/")])
        for _, T_map_obj, poses, q_pre, q_pl in sols:
            try:
                try:
                    to_pre = self._plan_to(self.robot.arm_q(), q_goal=q_pre, upright=upright, speed=0.15,
                                           what=name, stage="place_plan")
                except SkillFailure:
                    if not upright or self._liquid_ml(name) > 60.0:
                        raise
                    # a few beads left (after pouring): tipping them out beats not putting it down
                    to_pre = self._plan_to(self.robot.arm_q(), q_goal=q_pre, speed=0.15, what=name,
                                           stage="place_plan")
                with contextlib.ExitStack() as st:
                    for n in touch_all:
                        st.enter_context(pl.allowing(name, [n]))
                    down = self._cartesian(q_pre, poses["place"], speed=0.06, what=name, stage="place_plan")
            except SkillFailure as err:
                errors.append(err.reason)
                continue
            plan = (T_map_obj, poses, to_pre, down)
            break
        if plan is None:
            raise SkillFailure("place_plan", name, " | ".join(errors[:3]))
        T_map_obj, poses, to_pre, down = plan
        self._log("place", f"{name}: {'on ' + on if on else 'inside ' + inside if inside else f'at {at}'}")
        self._execute(to_pre, allowed=(name,))
        if not self._holding(name):
            self._abort_hold()
            raise SkillFailure("carry", name, "dropped on the way to the place pose")
        self._execute(down, allowed=(name, *(touch or ())))
        self._gripper(self._release_width())
        q = self.robot.arm_q()
        pl.detach(q)
        grasp = self.held.grasp
        if inside:  # released low or above the rim: it comes to rest on the container's floor
            support_z = float(self.objects()[inside]["T_map_obj"][2, 3]) + self._interior_floor(inside)
        else:  # released PLACE_CLEARANCE_M above the table or the other object's top
            support_z = float(T_map_obj[2, 3]) - PLACE_CLEARANCE_M
        self._release(support_z)
        pl.finger_width_m = min(self.robot.gripper_width(), geometry.GRIPPER_MAX_WIDTH_M)
        T_retreat = pl.fk(q) @ trans(0.0, 0.0, -grasp.pregrasp_m)
        try:
            with pl.allowing(name):
                up = self._cartesian(q, T_retreat, speed=0.1, what=name, stage="release", escape=True)
            self._execute(up)
        except SkillFailure:
            up = trans(0.0, 0.0, 0.06) @ pl.fk(q)  # straight up instead
            with pl.allowing(name):
                self._execute(self._cartesian(q, up, speed=0.1, what=name, stage="release", escape=True))
        self._settle()
        self._home(name)
        return self.objects()[name]

    # ---- judging from the world's poses --------------------------------------------------------------
    def is_on(self, a: str, b: str, tol_z: float = 0.015) -> bool:
        return object_on(self.objects(), self.spec(b), a, b, tol_z)

    def is_inside(self, a: str, container: str) -> bool:
        return object_inside(self.objects(), self.spec(container), a, container)

    # ---- composite skills ------------------------------------------------------------------------------
    def _pick_purpose(self, container: str | None) -> str:
        spec = (self.spec(container) if container in self.objects() else None) if container else None
        return "deep" if spec is not None and spec.interior is not None and spec.size[2] > 0.08 else "place"

    def pick_place(self, obj: str, target: str) -> dict:
        """'Move the A to the B': into B when it is a container, else on top of it."""
        self.pick(obj, purpose=self._pick_purpose(target))
        if self.spec(target).interior is not None:
            self.place(obj, inside=target)
            ok = self.is_inside(obj, target)
        else:
            self.place(obj, on=target)
            ok = self.is_on(obj, target)
        return {"success": ok}

    def stack(self, a: str, b: str) -> dict:
        """Put ``a`` on top of ``b``."""
        self.pick(a)
        self.place(a, on=b)
        return {"success": self.is_on(a, b)}

    def _pour_frames(self, T_obj_tcp: np.ndarray) -> list[np.ndarray]:
        return pour_frames(T_obj_tcp)

    def _chain(self, q0, poses, step_m: float = 0.005) -> np.ndarray:
        """Joint waypoints through TCP ``poses`` by straight Cartesian lines from ``q0``."""
        W = [np.asarray(q0, float)]
        for T in poses:
            W.extend(self._timed(self.planner.plan_cartesian, W[-1], T, step_m=step_m, rot_step_rad=0.03,
                                 max_jump_rad=0.3).waypoints[1:])
        return np.array(W)

    def _clear_of(self, W: np.ndarray, margin_m: float) -> bool:
        """plan_cartesian checks for contact only: keep a margin for the servos' lag under the load."""
        return min(self._timed(self.planner.min_distance, q) for q in W[::3]) >= margin_m

    def _pour_plans(self, cup: str, base_pose=None, max_results: int = 1, tilt_deg: float = 140.0):
        """Pouring motions over ``cup`` from ``base_pose``: [(cost, W_up, W_pour)], two joint paths
        through ``pour_poses`` sequences. The lip pivots over the cup's near rim. Up to 90 deg of tilt
        (nothing runs out yet) it pivots high, where the hand's palm, as wide as the pour direction is
        long, clears the cup beside the bottle; then the tilted bottle comes down until its lip is just
        above the rim (the beads leave the neck at ~0.5 m/s: from higher they fly over the cup) and
        tilts on to ``tilt_deg``."""
        pl = self.planner
        objs = self.objects()
        self._mirror(base_pose)
        T_am = self._T_arm_map(base_pose)
        T_arm_cup = T_am @ objs[cup]["T_map_obj"]
        held_size = tuple(self.spec(self.held.name).size)  # the body: clearance over the rim
        cup_size = objs[cup]["size"]
        if self.spec(cup).category in ("mug", "pot"):
            # the lip goes over the rim of the round body, not over its handles' bounding box: over the
            # pot's (3.5 cm outside its rim) the first beads fell beside it
            cup_size = (cup_size[1], cup_size[1], cup_size[2])
        q_seed = self.robot.arm_q()
        out, later = [], []  # later: no straight upright way from the arm's pose to the pour's start
        p_cup = T_arm_cup[:3, 3]
        face = math.atan2(-p_cup[1], -p_cup[0]) - yaw_of(T_arm_cup)  # the cup side facing the arm (cup frame)
        tilts_low = np.linspace(90.0, tilt_deg, max(2, round((tilt_deg - 90.0) / 9.0)) + 1)
        for T_o_tcp in self._pour_frames(self.held.grasp.T_obj_tcp):
            for d in (0, 45, -45, 90, -90, 135, -135, 180):
                side = face + math.radians(d)
                at = functools.partial(self._pour_pose_at, T_arm_cup, cup_size, held_size, T_o_tcp, side)
                try:
                    high = G.pour_poses(T_arm_cup, cup_size, held_size, T_o_tcp, tilt_deg=90.0, steps=7,
                                        side_yaw=side, clearance_m=0.11, inset_m=0.0, return_upright=False)
                    q0 = self._timed(pl.ik, high[0], q_seed=q_seed)
                    W_up = self._chain(q0, high[1:])
                    if not self._clear_of(W_up, 0.015):
                        continue
                except (UnreachablePose, IKError, PlanningFailed):
                    continue
                for lo in (0.01, 0.02, 0.035):
                    try:
                        W_down = self._chain(W_up[-1], [at(lo, 90.0)])
                        W_pour = self._chain(W_down[-1], [at(lo, th) for th in tilts_low[1:]])
                    except (UnreachablePose, IKError, PlanningFailed):
                        continue
                    if not (self._clear_of(W_down, 0.01) and self._clear_of(W_pour, 0.01)):
                        continue
                    cost = float(np.linalg.norm(q0 - q_seed))
                    try:  # the full bottle must get there upright: RRT's paths mostly tilt it (pour room 104)
                        self._lines_to(q_seed, q_goal=q0, upright=True)
                        out.append((cost, np.concatenate([W_up, W_down[1:]]), W_pour))
                    except PlanningFailed:
                        later.append((cost, np.concatenate([W_up, W_down[1:]]), W_pour))
                    break
                if len(out) >= max_results:
                    return out
        return (sorted(out, key=lambda s: s[0]) + sorted(later, key=lambda s: s[0]))[:max(max_results, len(out))]

    _pour_pose_at = staticmethod(pour_pose_at)

    def pour(self, bottle: str, cup: str, tilt_deg: float = 140.0, hold_s: float = 3.0) -> dict:
        """Pick the bottle, tilt it over the cup (``pour_poses``), bring it upright and put it down on
        the cup's table. Success: more than ``POUR_SUCCESS_ML`` ml in the cup."""
        objs = self.objects()
        if self.spec(bottle).interior is None or self.spec(cup).interior is None:
            raise SkillFailure("pour", bottle, f"{bottle!r} and {cup!r} must both be containers")
        self.pick(bottle, purpose="pour")
        solve = lambda p, n: self._pour_plans(cup, p, n, tilt_deg)  # noqa: E731
        plans = self._reach(objs[cup]["centre"], solve, 3, bottle, "pour", "no reachable pouring sequence over the cup",
                            about=cup)
        if self._can_look() and self._held_in_view()[1] and self._set_down_to_look(bottle, cup):
            # the cup seen with the hand free; the bottle picked again where it was put down
            self.pick(bottle, purpose="pour")
            plans = self._reach(self.objects()[cup]["centre"], solve, 3, bottle, "pour",
                                "no reachable pouring sequence over the cup", about=cup)
        else:
            plans = self._look_solve(cup, "pour", lambda: (self.objects()[cup]["centre"], solve), 3, bottle,
                                     "pour", "no reachable pouring sequence over the cup", about=cup) or plans
        errors, chosen = [], None
        for _, W_up, W_pour in plans:
            try:
                to_first = self._plan_to(self.robot.arm_q(), q_goal=W_up[0], upright=True, speed=0.15,
                                         what=bottle, stage="pour")
            except SkillFailure as err:
                errors.append(err.reason)
                continue
            chosen = (to_first, W_up, W_pour)
            break
        if chosen is None:
            raise SkillFailure("pour", bottle, " | ".join(errors[:3]))
        to_first, W_up, W_pour = chosen
        tp = self.planner.time_parameterize
        self._log("pour", f"{bottle} -> {cup}: tilt to {tilt_deg:.0f} deg")
        self._execute(to_first, allowed=(bottle,))
        self._execute(self._timed(tp, W_up, velocity_scaling=0.3, max_tcp_speed_mps=0.1), allowed=(bottle,))
        self._execute(self._timed(tp, W_pour, velocity_scaling=0.1, max_tcp_speed_mps=0.05),
                      hold_steps=int(hold_s / self.robot.control_period_s), allowed=(bottle,))
        self._execute(self._timed(tp, W_pour[::-1], velocity_scaling=0.3, max_tcp_speed_mps=0.1),
                      allowed=(bottle,))
        self._execute(self._timed(tp, W_up[::-1], velocity_scaling=0.4, max_tcp_speed_mps=0.15),
                      allowed=(bottle,))
        self._settle()
        self.world.on_poured(bottle, cup)
        if self.held is not None:  # tilted to 140 deg, the bottle may have slid along the fingers
            self.held.slack_m = POUR_SLIP_M
        poured = self._liquid_ml(cup)
        if not self._holding(bottle):
            self._abort_hold()
            return {"success": poured > POUR_SUCCESS_ML, "liquid_ml": poured, "put_down": False}
        self._log("pour", f"{poured:.0f} ml in {cup}")
        tab = self.objects()[cup]["table"]
        spots = self._spots_before_arm(tab, bottle, clear_of=cup)
        put_down = False
        for xy in spots:
            try:
                self.place(bottle, at=xy, table=tab)
                put_down = True
                break
            except SkillFailure as err:
                if err.stage not in ("place_plan", "navigate"):
                    raise
                self._log("place_plan", f"{bottle} at {np.round(xy, 2).tolist()}: {err.reason}")
        if not put_down:
            raise SkillFailure("place_plan", bottle,
                                f"no free reachable spot on {tab} to put the bottle down")
        poured = self._liquid_ml(cup)
        return {"success": poured > POUR_SUCCESS_ML, "liquid_ml": poured, "put_down": put_down}

    def _spots_before_arm(self, table: str, name: str, clear_of: str | None = None, n: int = 6) -> list:
        """Up to ``n`` ``free_spots`` of ``table`` for ``name``, nearest the point 0.45 m ahead of the
        arm's base (map xy) first: where the arm puts a thing down without driving. ``clear_of``: an
        object to leave alone (the cup of a pour). Spots that keep its ``position_spread_m`` on top
        of the usual gap, and do not stand between the arm and it (where they would hide it from the
        wrist camera), come first: put down beside a cup believed 6 cm off, a bottle knocked it over
        (dev pour room 401). The usual spots follow, for tables where no such spot is in reach."""
        x, y, yaw = self.robot.base_pose()
        xy_arm = geometry.T_map_arm((x, y, yaw))[:2, 3]
        ahead = xy_arm + 0.45 * np.array([math.cos(yaw), math.sin(yaw)])
        o = self.objects().get(clear_of) if clear_of is not None else None
        if o is None:
            return self.free_spots(table, name, near_xy=ahead)[:n]
        spread = self.position_spread_m(clear_of)
        far = self.free_spots(table, name, near_xy=ahead, keep_m={clear_of: spread})
        c = np.asarray(o["T_map_obj"], float)[:2, 3]
        off_line = footprint_radius(self.spec(name)) + footprint_radius(self.spec(clear_of)) + spread
        free = [p for p in far if float(segment_point_distance(xy_arm, c, p)[0]) >= off_line]
        out = free[:n]
        more = far + (self.free_spots(table, name, near_xy=ahead) if spread > 0.0 and len(far) < n else [])
        for p in more:  # the far spots on the camera's line next, then (only where they run out) the usual ones
            if len(out) >= n:
                break
            if not any(np.allclose(p, q) for q in out):
                out.append(p)
        return out

    def _set_down_to_look(self, bottle: str, cup: str) -> bool:
        """The held bottle hides the wrist camera's view, and the cup's believed pose carries the
        scan's and the base's errors: put the bottle down upright on the cup's table beside the base,
        clear of the cup and of the camera's line to it (``_spots_before_arm(clear_of=cup)``), look
        at the cup with the hand free, and say whether that was done (the bottle is then on the
        table; when no spot takes it, it stays in the hand and the cup is poured into where it is
        believed)."""
        tab = self.objects()[cup]["table"]
        spots = self._spots_before_arm(tab, bottle, clear_of=cup, n=4)
        # from the pouring station first: the look's correction holds where the base does not drive
        # between the look and the pour (dev pour room 409 drove 2.6 m to put the bottle down and 1.3 m
        # back to pour, its base error drifting on the way); driving to a spot is the fallback
        for xy, drive in [(p, False) for p in spots] + [(p, True) for p in spots[:2]]:
            try:
                self.place(bottle, at=xy, table=tab, drive=drive)
            except SkillFailure as err:
                if err.stage not in ("place_plan", "navigate"):
                    raise
                self._log("look", f"{bottle} could not be put down at {np.round(xy, 2).tolist()}: {err.reason}")
                continue
            self._look(cup, "pour (the bottle put down)")
            return True
        return False

    def tidy_up(self, table: str, into: str = "basket", categories=SMALL_CATEGORIES) -> dict:
        """Every object of ``categories`` on ``table`` into (or onto) the receptacle ``into``."""
        todo = [n for n, o in self.objects().items() if o["table"] == table and o["category"] in categories
                and n != into]
        if not todo:
            raise SkillFailure("tidy_up", table, f"nothing of {categories} on {table}")
        container = self.spec(into).interior is not None
        done = []
        failure = None
        for n in todo:
            try:
                self.pick(n, purpose=self._pick_purpose(into))
                if container:
                    self.place(n, inside=into)
                else:
                    self.place(n, on=into)
            except SkillFailure as err:
                failure = err
                break
            done.append(n)
        inside = [n for n in todo if (self.is_inside(n, into) if container else self.is_on(n, into))]
        out = {"success": len(inside) == len(todo), "objects": todo, "inside": inside}
        if failure is not None:
            failure.result = out
            raise failure
        return out

    # ---- tasks --------------------------------------------------------------------------------------
    def _dispatch(self, task: Task) -> dict:
        kind = task.get("kind")
        if kind == "pick_place":
            return self.pick_place(task["object"], task["target"])
        if kind == "stack":
            return self.stack(task["object"], task["target"])
        if kind == "pour":
            return self.pour(task["object"], task["target"])
        if kind == "tidy_up":
            return self.tidy_up(task["table"], task.get("into", "basket"))
        if kind == LONG_TASK:
            return self.run_steps(task["steps"])
        raise ValueError(f"unknown task kind {kind!r}: use one of {(*TASK_KINDS, LONG_TASK)}")

    def run_steps(self, steps: list[Task]) -> dict:
        """A long task: its steps one after the other. The first step that fails stops it
        (``SkillFailure`` with the step named in its stage, e.g. ``step2/grasp``); success when every
        step succeeded."""
        results = []
        for k, st in enumerate(steps, 1):
            try:
                res = self._dispatch(st)
            except SkillFailure as err:
                err.stage = f"step{k}/{err.stage}"
                err.result = {**(err.result or {}), "steps": results}
                raise
            results.append({"task": dict(st), "success": bool(res.get("success"))})
            if not res.get("success"):
                err = SkillFailure(f"step{k}/verify", st.get("object", st.get("table", "?")),
                                    f"step {k} ({st['kind']}) ran but its goal does not hold")
                err.result = {"steps": results}
                raise err
        return {"success": all(r["success"] for r in results), "steps": results}

    def run(self, task: Task) -> dict:
        """Run one task dict: ``{"kind": "pick_place" | "stack" | "pour", "object": A, "target": B}``
        or ``{"kind": "tidy_up", "table": T, "into": basket}``. Returns success (judged from the
        world's poses), time_s (the robot's clock), wall_s, stage (None, or where it failed) and message."""
        kind = task.get("kind")
        t0, w0 = self.robot.time_s, time.perf_counter()
        self.events.clear()
        k_look = len(self.look_log)
        out = {"task": dict(task), "kind": kind, "success": False, "stage": None, "message": ""}
        try:
            out.update(self._dispatch(task))
            if not out["success"]:
                out["stage"] = "verify"
                out["message"] = "the motions ran but the world's state does not meet the goal"
        except SkillFailure as err:
            out.update(err.result or {})
            out["success"] = False
            out["stage"], out["message"] = err.stage, str(err)
        finally:
            self.robot.set_base_velocity(0.0, 0.0)
        if self.held is not None:
            self._abort_hold()
        out["time_s"] = self.robot.time_s - t0
        out["wall_s"] = time.perf_counter() - w0
        out["max_track_err_rad"] = self.stats.max_track_err_rad
        out["empty_grasps"] = list(self.grasp_log)  # verified empty, each followed by one retry at most
        out["looks"] = self.look_log[k_look:]  # this task's closed-loop looks: object, why, found, moved_mm
        return out
