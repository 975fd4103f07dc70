"""Scans of the simulated room as perception's posed views (``perception.views.RGBDView``).

- ``sim_scan(sim)``: the scan plan of the ``tamma_scanner`` teleoperator (``scan_plan.plan_views``:
  base stations around each subscene, IK-reachable wrist views aimed at it, plus room overviews)
  rendered with the simulator's wrist sensor placed at each planned camera pose, without driving
  there, and without the robot (it still stands at its start). The images are what the robot would
  record at those poses (but for its own arm and base, which the views aimed at a table rarely
  show); the time it takes to drive is not spent.
- ``driven_scan(sim)``: the scan recorded by driving: the ``tamma_scanner`` teleoperator's own
  program runs against a ``tamma_mobile_panda`` (``base_action=goal``, the ``sim`` backend) whose
  backend is the given simulator (``SharedSimBackend``: the same room, not a new one), frame by frame
  at the control rate as ``lerobot-record`` runs it; the wrist frame at each view the scanner marks
  is the view. Returns the views and a report of the simulated time it took. By default the room is
  then put back in the state it was in before the scan (see ``driven_scan``).
- ``look_around_views(sim, centre)``: a ring of views aimed at one point (tests and benchmarks).

``sim_scan`` and ``look_around_views`` do not step the simulator: it stays in the state they were
rendered in.
"""

from __future__ import annotations

import math
import time
import uuid

import numpy as np

from tamma_lerobot import rig as rigs
from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics
from tamma_lerobot.geometry.transforms import pose_error
from tamma_lerobot.perception.views import RGBDView
from tamma_lerobot.planning.arm import PandaPlanner
from tamma_lerobot.sim.tamma_room.base_map import sim_base_map, sim_pois
from tamma_lerobot.sim.tamma_room.robot_backend import RoomWristView, SimMobileBackend
from tamma_lerobot.teleoperators.scanner.scan_plan import ScanTarget, look_at, plan_room_views, plan_views


def sim_scan(sim, n_views: int = 20, room_views: int = 3, targets: list[dict] | None = None, planner=None,
             seed: int | None = None, subscenes: list[str] | None = None,
             size: tuple[int, int] | None = None) -> list[RGBDView]:
    """Scan every subscene of a ``TammaRoomSim`` (``n_views`` planned views each) plus ``room_views``
    overviews from the robot's current base pose. ``targets`` are the scan targets (rough subscene
    positions ``{name, x, y, z}``; by default the simulated map app's POIs, within 10 cm). ``size`` =
    (width, height) of the scan views (the wrist camera's own resolution by default)."""
    planner = planner if planner is not None else PandaPlanner()
    grid = sim_base_map(sim)
    seed = getattr(sim, "episode_seed", 0) if seed is None else seed
    targets = sim_pois(sim, seed if seed is not None else 0) if targets is None else targets
    views: list[RGBDView] = []
    for t in targets:
        if subscenes is not None and t["name"] not in subscenes:
            continue
        target = ScanTarget.from_dict(t)
        for i, v in enumerate(plan_views(planner, grid, target, n_views=n_views)):
            views.append(_render(sim, v.T_map_cam, target.name, f"{target.name}/{i:02d}", v.base_pose, size))
    if room_views:
        for i, v in enumerate(plan_room_views(planner, grid, sim.base_pose(), n_views=room_views)):
            views.append(_render(sim, v.T_map_cam, "room", f"room/{i:02d}", v.base_pose, size))
    return views


def _render(sim, T_map_cam, subscene, name, base_pose, size=None) -> RGBDView:
    # the camera is placed, not carried there: the robot still stands at its start, where a robot
    # recording this view would not be (a view aimed over a table near the start showed its base as
    # an object: catalogue room 0, a 'white bottle' on table_1 at the robot's start)
    f = sim.render_view(T_map_cam, size=size, hide_robot=True)
    return RGBDView(f["rgb"], f["depth"].astype(np.float32), np.asarray(f["T_map_cam"], float),
                    PinholeIntrinsics.from_dict(f["intrinsics"]), subscene,
                    {"name": name, "base_pose": tuple(float(x) for x in base_pose), "robot_hidden": True})


# ---- the scan recorded by driving ---------------------------------------------------------------


class DrivenScanError(RuntimeError):
    """A driven scan failed; the message (one line) names the subscene and the cause."""


class SharedSimBackend(SimMobileBackend):
    """``tamma_mobile_panda``'s ``sim`` backend on an existing ``TammaRoomSim`` (an env's room of this
    episode) instead of one it builds: ``connect`` publishes that simulator on ``rig`` (as
    ``SimMobileBackend.connect`` does its own), ``disconnect`` stops the robot and withdraws it, and
    never closes or resets the simulator. Navigation is ``SimMobileBackend``'s (A* on ``grid``, the
    base's map, by default ``sim_base_map(sim)``; ``WaypointFollower``)."""

    def __init__(self, sim, rig: str, grid=None):
        super().__init__(sim.layout_name, int(sim.episode_seed or 0), 1.0 / sim.control_period_s, sim.width,
                         sim.height, rig)
        self._room = sim
        self._grid = grid  # SimMobileBackend.base_map builds sim_base_map(sim) when None

    def connect(self) -> None:
        self.sim = self._room
        self._view = RoomWristView(self.sim)
        rigs.publish(self.rig, "sim", self._view)
        rigs.publish(self.rig, "room_sim", self.sim)

    def disconnect(self) -> None:
        if self.sim is not None:
            self.safe_stop()
        rigs.withdraw(self.rig, "sim", getattr(self, "_view", None))
        rigs.withdraw(self.rig, "room_sim", self.sim)
        self.sim = None

    def pois(self) -> list[dict]:
        return sim_pois(self._s(), int(self._s().episode_seed or 0))

    # a refused goal (no path, outside the fence) raises from send_action; the scanner learns of it
    # from the state it reads next, as on hardware, where the agent's MoveTo action ends "failed"
    def mark_goal_failed(self) -> None:
        self._goal, self._follower, self._goal_status = None, None, "failed"

    def clear_goal_failure(self) -> None:
        if self._goal_status == "failed":
            self._goal_status = "idle"


class _RoomState:
    """The simulator's whole dynamic state (MuJoCo's integration state: time, qpos, qvel, act, ctrl,
    mocap, warm start; plus the Python side of its commands), to put the room back after a scan."""

    _ATTRS = ("_base_pose", "_cmd", "_target_prev", "_target")

    def __init__(self, sim):
        import mujoco

        self.sim, self._spec = sim, mujoco.mjtState.mjSTATE_INTEGRATION
        self._state = np.empty(mujoco.mj_stateSize(sim.model, self._spec))
        mujoco.mj_getState(sim.model, sim.data, self._state, self._spec)
        self._attrs = {a: _copied(getattr(sim, a)) for a in self._ATTRS if hasattr(sim, a)}
        self.objects = _object_points(sim)

    def restore(self) -> None:
        import mujoco

        sim = self.sim
        mujoco.mj_setState(sim.model, sim.data, self._state, self._spec)
        for a, v in self._attrs.items():
            setattr(sim, a, _copied(v))
        mujoco.mj_forward(sim.model, sim.data)


def _copied(v):
    return np.copy(v) if isinstance(v, np.ndarray) else v


def _object_points(sim) -> dict[str, np.ndarray]:
    """Each object's origin (bottom centre) and bounding-box centre (a tipped object moves the latter)."""
    return {o["name"]: np.stack([np.asarray(o["T_map_obj"], float)[:3, 3], np.asarray(o["centre"], float)])
            for o in sim.ground_truth_objects()}


def driven_scan(sim, n_views: int = 20, room_views: int = 3, size: tuple[int, int] | None = None,
                targets: list[dict] | None = None, subscenes: list[str] | None = None, n_stations: int = 5,
                seed: int | None = None, grid=None, rig: str | None = None, restore: bool = True,
                settle_frames: int = 2, planner_seed: int = 0, max_subscene_s: float = 900.0,
                max_object_motion_m: float = 0.002) -> tuple[list[RGBDView], dict]:
    """Record the scan of ``sim`` by driving the robot through the room: the ``tamma_scanner``
    teleoperator (``views_per_target=n_views``, ``stations=n_stations``, ``room_views``) drives a
    ``tamma_mobile_panda`` (``base_action=goal``, safety clipping as configured by default) on this
    very simulator (``SharedSimBackend``), one control period per action, one episode per subscene of
    ``targets`` (default: ``sim_pois``, as ``sim_scan``; ``subscenes`` keeps only those names) and then
    the room overview episode (from the map's most open spot, where the scanner takes it; none when
    ``room_views`` is 0).

    At each frame the scanner marks (``scan_pending_view``) the view is the wrist frame of that instant:
    ``sim.render_wrist()`` when ``size`` (width, height) is the wrist camera's (or None), else
    ``sim.render_view(T_map_cam, size=size)`` at the wrist camera's actual pose. Views are named
    ``<subscene>/<k>`` (``k``: the scanner's view counter) with the true base pose in ``meta``, as
    ``sim_scan``'s. A subscene's episode ends when the scanner holds still (its last view taken, the arm
    back at ``READY_Q``).

    ``rig``: the in-process rig the robot and scanner meet on (default: a fresh private name, so that
    nothing collides with a user's rig); everything published on it is withdrawn at the end.

    ``restore`` (default): afterwards the room is put back in the state it was in before the scan
    (MuJoCo's whole state: the robot at its pose then, the objects and the liquid where they were, the
    clock at its time then), so the scan's time is reported, not spent on the caller's clock. The scan's
    arm never touches an object: one whose origin or box centre moved more than ``max_object_motion_m``
    raises ``DrivenScanError`` (the room is restored all the same). Without ``restore`` the robot stays
    where the scan left it, arm at ``READY_Q`` and base stopped, and the clock keeps the scan's time.

    A navigation goal the base refuses (no path, outside the fence) or a path the follower finds
    blocked stops the robot and fails that station, which the scanner then skips (``lerobot-record``
    would stop there). Cost: the simulator steps through every control period of the scan (about 0.23
    CPU s per simulated second on a loaded 2-core machine, nearly all of it MuJoCo's physics).

    Raises ``DrivenScanError`` (one line naming the subscene) when a subscene has no station the base
    can reach, when the scanner cannot plan a subscene (no free base pose, no reachable view) or when it
    has not finished within ``max_subscene_s`` simulated seconds.

    The report: ``sim_s`` (simulated seconds the scan took), ``cpu_s`` / ``wall_s`` (of this process),
    ``views_planned``, ``views_recorded``, ``stations_skipped``, ``base_distance_m``, the same per
    subscene under ``subscenes`` (with ``sim_s``), ``pose_vs_plan_max`` (how far the recorded camera
    poses are from the planned ones, mm and deg: the base stops within the follower's tolerance of a
    station, 5 cm and 0.05 rad, and the arm's planned joints are not re-solved for where it stopped),
    ``arm_vs_plan_max`` (the recorded pose against the planned joints at the base's actual pose: how
    well the arm settled), ``arm_ready_error_rad`` (the arm at the end, before any restore),
    ``objects_moved_max_mm`` and ``restored``."""
    from tamma_lerobot.cameras.sim_rgbd import TammaSimRGBDCameraConfig
    from tamma_lerobot.robots.mobile_panda.assets import READY_Q
    from tamma_lerobot.robots.mobile_panda.config_mobile_panda import LAYOUTS, TammaMobilePandaConfig
    from tamma_lerobot.robots.mobile_panda.mobile_panda import TammaMobilePanda
    from tamma_lerobot.teleoperators.scanner.config_scanner import TammaScannerConfig
    from tamma_lerobot.teleoperators.scanner.scanner import TammaScanner

    cpu0, wall0, t_start = time.process_time(), time.perf_counter(), float(sim.time_s)
    seed = getattr(sim, "episode_seed", 0) if seed is None else seed
    targets = sim_pois(sim, seed if seed is not None else 0) if targets is None else targets
    targets = [dict(t) for t in targets if subscenes is None or t["name"] in subscenes]
    if not targets:
        raise DrivenScanError(f"driven scan: no subscene to scan (subscenes={subscenes})")
    wrist = (int(sim.width), int(sim.height))
    rig = rig if rig is not None else f"driven_scan-{uuid.uuid4().hex[:12]}"
    hz = 1.0 / sim.control_period_s

    backend = SharedSimBackend(sim, rig, sim_base_map(sim) if grid is None else grid)
    cams = {"wrist": TammaSimRGBDCameraConfig(rig=rig, width=wrist[0], height=wrist[1],
                                              fps=max(1, round(hz)))}
    robot = TammaMobilePanda(TammaMobilePandaConfig(
        backend="sim", base_action="goal", rig=rig, control_hz=hz, cameras=cams,
        layout=sim.layout_name if sim.layout_name in LAYOUTS else "three_tables",  # the backend ignores it
        sim_seed=int(sim.episode_seed or 0)), backend=backend)
    scanner = TammaScanner(TammaScannerConfig(rig=rig, targets=targets, views_per_target=n_views,
                                              stations=n_stations, room_views=room_views,
                                              settle_frames=settle_frames, seed=planner_seed))
    run = _ScanRun(sim, robot, scanner, rig, wrist if size is None else (int(size[0]), int(size[1])),
                   int(math.ceil(max_subscene_s * hz)))
    saved = _RoomState(sim) if restore else None
    before = saved.objects if saved is not None else _object_points(sim)
    report: dict = {}
    try:
        scanner.connect()
        robot.connect()
        for name in [t["name"] for t in targets] + (["room"] if room_views > 0 else []):
            run.episode(name)
            scanner._episode_boundary("saved")  # what lerobot-record's save tells it: the next subscene
        q_end = np.asarray(sim.arm_q(), float)
        now = _object_points(sim)
        motion = {n: float(np.linalg.norm(now[n] - p, axis=1).max()) for n, p in before.items()}
        worst = max(motion, key=motion.get) if motion else None
        moved = motion[worst] if motion else 0.0
        per = run.per
        report = {
            "mode": "driven", "sim_s": round(float(sim.time_s) - t_start, 2),
            "views_planned": sum(e["views_planned"] for e in per.values()),
            "views_recorded": sum(e["views_recorded"] for e in per.values()),
            "stations_skipped": sum(e["stations_skipped"] for e in per.values()),
            "base_distance_m": round(sum(e["base_distance_m"] for e in per.values()), 2),
            "subscenes": per,
            "pose_vs_plan_max": {"mm": round(run.pose_err[0], 1), "deg": round(run.pose_err[1], 2)},
            "arm_vs_plan_max": {"mm": round(run.arm_err[0], 1), "deg": round(run.arm_err[1], 2)},
            "arm_ready_error_rad": round(float(np.max(np.abs(q_end - np.asarray(READY_Q)))), 4),
            "objects_moved_max_mm": round(1000 * moved, 2), "restored": bool(restore)}
        if moved > max_object_motion_m:
            raise DrivenScanError(f"driven scan moved {worst!r} by {1000 * moved:.1f} mm (more than "
                                  f"{1000 * max_object_motion_m:.0f} mm): the scan's arm must not touch "
                                  "objects")
    finally:
        _end_safely(robot, scanner, rig)
        if saved is not None:
            saved.restore()
    report["cpu_s"] = round(time.process_time() - cpu0, 1)
    report["wall_s"] = round(time.perf_counter() - wall0, 1)
    return run.views, report


class _ScanRun:
    """The frames of a driven scan, as ``lerobot-record``'s loop runs them (teleoperator action, then
    ``robot.send_action``, one control period each); the robot's observations are not read every
    frame (the scanner reads the backend's state itself): only the marked frames are rendered."""

    def __init__(self, sim, robot, scanner, rig: str, size: tuple[int, int], max_frames: int):
        from tamma_lerobot.robots.mobile_panda.kinematics import PandaKinematics

        self.sim, self.robot, self.scanner, self.rig = sim, robot, scanner, rig
        self.backend = robot.backend
        self.size, self.max_frames = size, max_frames
        self.kin = PandaKinematics()
        self.views: list[RGBDView] = []
        self.per: dict[str, dict] = {}
        self.pose_err, self.arm_err = [0.0, 0.0], [0.0, 0.0]  # max (mm, deg) against the plan

    def episode(self, name: str) -> None:
        """One subscene's episode, until the scanner holds still where the robot is (done)."""
        from tamma_lerobot.planning.navigation import NavigationError
        from tamma_lerobot.robots.mobile_panda.backends import NavigationGoalFailed
        from tamma_lerobot.robots.mobile_panda.mobile_panda import MobilePandaFault
        from tamma_lerobot.teleoperators.scanner.scanner import ScannerError

        sim, backend = self.sim, self.backend
        t0, driven, failure = float(sim.time_s), 0.0, None
        for _ in range(self.max_frames):
            try:
                action = self.scanner.get_action()
            except ScannerError as err:  # the scanner could not plan the subscene
                raise DrivenScanError(f"driven scan of {name!r}: {_one_line(err)}") from err
            except Exception as err:  # noqa: BLE001 - e.g. no arm path back to READY_Q
                raise DrivenScanError(f"driven scan of {name!r}: {type(err).__name__}: "
                                      f"{_one_line(err)}") from err
            st = backend.read()  # the state this frame's observation shows (nothing stepped since)
            q, goal = _action_parts(action)
            info = rigs.get(self.rig, "scan_pending_view")
            if info is not None:  # the scanner marked this frame: the wrist frame now is the view
                rigs.publish(self.rig, "scan_pending_view", None)
                self._capture(info, st, q, goal)
            if np.array_equal(q, st.q) and np.array_equal(goal, st.base_pose):
                break  # the scanner holds still where the robot is: this subscene is done
            backend.clear_goal_failure()  # the scanner has read it (and skipped the station)
            p0 = np.asarray(st.base_pose[:2], float)
            try:
                self.robot.send_action(action)
            except (NavigationGoalFailed, MobilePandaFault) as err:
                if isinstance(err, MobilePandaFault):
                    if not isinstance(err.__cause__, NavigationError):  # not the base's way: a real fault
                        raise DrivenScanError(f"driven scan of {name!r}: {_one_line(err)}") from err
                    err = err.__cause__  # the follower saw its path blocked
                failure = _one_line(err)  # the robot has stopped; the scanner skips the station next frame
                backend.mark_goal_failed()
                backend.advance()  # the frame's period passes all the same
            driven += float(np.linalg.norm(np.asarray(sim.base_pose()[:2]) - p0))
        else:
            n = sum(v.subscene == name for v in self.views)
            raise DrivenScanError(f"driven scan of {name!r}: not finished after {self.max_frames} frames "
                                  f"({self.max_frames * sim.control_period_s:.0f} simulated s, {n} views)")
        log = self.scanner.log
        entry = log[-1] if log and log[-1]["subscene"] == name else None
        if entry is None:
            raise DrivenScanError(f"driven scan of {name!r}: the scanner did not scan it")
        self.per[name] = {"sim_s": round(float(sim.time_s) - t0, 2),
                          "views_planned": int(entry["planned_views"]),
                          "views_recorded": int(entry["recorded_views"]),
                          "stations_skipped": int(entry["skipped_stations"]),
                          "base_distance_m": round(driven, 2)}
        if entry["recorded_views"] == 0 and entry["skipped_stations"] > 0:
            raise DrivenScanError(f"driven scan of {name!r}: the base reached none of its "
                                  f"{entry['skipped_stations']} stations (last: {failure or 'skipped'})")

    def _capture(self, info: dict, st, q_plan: np.ndarray, station: np.ndarray) -> None:
        """The view at this instant, as ``_render`` makes one: the wrist frame (or the wrist camera's pose
        rendered at ``size``); the marked action holds the view's planned joints and station."""
        sim = self.sim
        f = sim.render_wrist() if self.size == (sim.width, sim.height) else sim.render_view(sim.T_map_cam(),
                                                                                              size=self.size)
        T = np.asarray(f["T_map_cam"], float)
        sub = info["subscene"]
        self.views.append(RGBDView(f["rgb"], f["depth"].astype(np.float32), T,
                                   PinholeIntrinsics.from_dict(f["intrinsics"]), sub,
                                   {"name": f"{sub}/{int(info['view']):02d}",
                                    "base_pose": tuple(float(x) for x in st.base_pose)}))
        for err, T_plan in ((self.pose_err, self.kin.T_map_cam(station, q_plan)),
                            (self.arm_err, self.kin.T_map_cam(st.base_pose, q_plan))):
            d_m, d_rad = pose_error(T, T_plan)
            err[0], err[1] = max(err[0], 1000 * d_m), max(err[1], math.degrees(d_rad))


def _action_parts(action: dict) -> tuple[np.ndarray, np.ndarray]:
    """(arm joint targets, base goal) of a scanner action."""
    from tamma_lerobot.robots.mobile_panda.assets import ARM_JOINTS
    from tamma_lerobot.robots.mobile_panda.config_mobile_panda import BASE_GOAL_KEYS

    return (np.array([action[f"{j}.pos"] for j in ARM_JOINTS], float),
            np.array([action[f"{k}.pos"] for k in BASE_GOAL_KEYS], float))


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


def _end_safely(robot, scanner, rig: str) -> None:
    """Stop the robot (base velocity 0, arm holding), disconnect both, and withdraw the private rig."""
    for dev in (robot, scanner):
        try:
            if getattr(dev, "_connected", False):
                dev.disconnect()
        except Exception:  # noqa: BLE001 - the scan's own error matters more
            import logging

            logging.getLogger(__name__).exception("driven scan: %s did not disconnect cleanly", dev)
    try:
        robot.backend.safe_stop()
    except Exception:  # noqa: BLE001
        pass
    for key in [k for r, k, _ in rigs.items("") if r == rig]:
        rigs.withdraw(rig, key)


def look_around_views(sim, centre, radius_m: float = 0.75, height_m: float = 0.45, n: int = 8,
                      subscene: str | None = None, aim_z: float | None = None) -> list[RGBDView]:
    """``n`` views on a circle of ``radius_m`` around ``centre`` (x, y, z of a table top), ``height_m``
    above it, all aimed at it: a quick scan for tests and benchmarks (no reachability check)."""
    c = np.asarray(centre, float)
    aim = c.copy() if aim_z is None else np.array([c[0], c[1], aim_z])
    out = []
    for k in range(n):
        th = 2 * math.pi * k / n
        cam = c + np.array([radius_m * math.cos(th), radius_m * math.sin(th), height_m])
        out.append(_render(sim, look_at(cam, aim), subscene, f"{subscene}/{k:02d}", (cam[0], cam[1], th)))
    return out
