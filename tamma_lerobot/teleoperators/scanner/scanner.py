"""A teleoperator that scans subscenes (``--teleop.type=tamma_scanner``): with ``lerobot-record`` it
records posed RGB-D views of each table, one episode per subscene, plus one episode of room
overview views.

It drives the mobile Panda of the same rig (``--robot.type=tamma_mobile_panda
--robot.base_action=goal``): for each subscene, base stations around it (found on the base's map),
and at each station a few wrist-camera views aimed at it, reached with collision-free arm plans
(``tamma_lerobot.planning.arm``) timed at 0.2 m/s TCP speed. Every recorded frame carries
``T_map_cam``; the frames at which the arm has settled on a planned view are also listed in
``meta/tamma_scan_views.jsonl`` (episode, frame, subscene, view). After its last view the scanner
holds still until the episode ends; the next episode scans the next subscene.

Subscenes come from ``targets`` (a list of ``{name, x, y, z}``: map position and approximate top
height), ``targets_file`` (the same list as JSON), or else the base's points of interest (the
Slamware agent's POIs on hardware; in the simulator, the tables' rough positions as a user would
mark them on the map app).
"""

from __future__ import annotations

import itertools
import json
import logging
import math
from functools import cached_property
from pathlib import Path

import numpy as np

from lerobot.teleoperators.teleoperator import Teleoperator
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from tamma_lerobot import rig as rigs
from tamma_lerobot.robots.mobile_panda.assets import ARM_JOINTS, READY_Q
from tamma_lerobot.robots.mobile_panda.config_mobile_panda import BASE_GOAL_KEYS
from tamma_lerobot.teleoperators.scanner.config_scanner import TammaScannerConfig
from tamma_lerobot.teleoperators.scanner.scan_plan import (
    ScanPlanningError,
    ScanTarget,
    plan_room_views,
    plan_views,
    set_station_scene,
)

logger = logging.getLogger(__name__)


class ScannerError(RuntimeError):
    pass


class TammaScanner(Teleoperator):
    config_class = TammaScannerConfig
    name = "tamma_scanner"

    def __init__(self, config: TammaScannerConfig):
        super().__init__(config)
        self.config = config
        self._robot = None
        self._connected = False
        self._planner = None
        self._program = None
        self._episode = 0
        self.targets: list[ScanTarget] = []
        self.log: list[dict] = []  # what was planned and skipped, per subscene

    def __str__(self) -> str:
        return f"tamma_scanner(rig={self.config.rig})"

    @cached_property
    def action_features(self) -> dict:
        return {**{f"{j}.pos": float for j in ARM_JOINTS}, "gripper.pos": float,
                **{f"{k}.pos": float for k in BASE_GOAL_KEYS}}

    @cached_property
    def feedback_features(self) -> dict:
        return {}

    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    def connect(self, calibrate: bool = True) -> None:
        # lerobot-record connects the teleoperator before the robot: the robot is found on first use
        if self._connected:
            raise DeviceAlreadyConnectedError(f"{self} already connected")
        from tamma_lerobot.planning.arm import PandaPlanner

        self._planner = PandaPlanner(seed=self.config.seed)
        self._connected = True
        self._episode = 0
        self._program = None
        rigs.on_episode_boundary(self.config.rig, "tamma_scanner", self._episode_boundary)

    def _attach(self) -> None:
        robot = rigs.require(self.config.rig, "follower", "mobile Panda",
                             "connect --robot.type=tamma_mobile_panda with the same rig")
        if getattr(robot, "name", "") != "tamma_mobile_panda" or robot.config.base_action != "goal":
            raise ScannerError("the scanner drives a tamma_mobile_panda in goal mode: pass "
                               "--robot.type=tamma_mobile_panda --robot.base_action=goal")
        self._robot = robot
        self.targets = self._load_targets()
        if not self.targets:
            raise ScannerError("no subscene to scan: give --teleop.targets, --teleop.targets_file, or mark POIs "
                               "on the base's map")
        n = len(self.targets) + (1 if self.config.room_views > 0 else 0)
        logger.info("%s: %d subscenes %s%s -> record %d episodes", self, len(self.targets),
                    [t.name for t in self.targets], " + room" if self.config.room_views else "", n)

    def _load_targets(self) -> list[ScanTarget]:
        if self.config.targets:
            return [ScanTarget.from_dict(d) for d in self.config.targets]
        if self.config.targets_file:
            path = Path(self.config.targets_file)
            if not path.is_file():
                raise ScannerError(f"teleop.targets_file {path} not found: give a JSON list of {{name, x, y, z}}")
            return [ScanTarget.from_dict(d) for d in json.loads(path.read_text())]
        pois = self._robot.backend.pois()
        return [ScanTarget.from_dict(d) for d in pois]

    def _episode_boundary(self, event: str) -> None:
        if event == "saved":
            self._episode += 1
        self._program = None  # a discarded episode scans the same subscene again

    # ---- the scan program -------------------------------------------------------------------------

    def _state(self):
        return self._robot.backend.read()

    def _action(self, q, goal) -> dict:
        act = {f"{j}.pos": float(v) for j, v in zip(ARM_JOINTS, q, strict=True)}
        act["gripper.pos"] = self.config.gripper_m
        act.update({f"{k}.pos": float(v) for k, v in zip(BASE_GOAL_KEYS, goal, strict=True)})
        return act

    def _move_arm(self, q_goal, goal):
        st = self._state()
        q_goal = np.asarray(q_goal, float)
        if np.max(np.abs(st.q - q_goal)) < 1e-3:
            return
        path = self._planner.plan(st.q, q_goal, timeout_s=self.config.plan_timeout_s)
        traj = self._planner.time_parameterize(path)
        dt = self._robot.period_s
        for t in itertools.chain(np.arange(dt, traj.duration, dt), [traj.duration]):
            yield self._action(traj.sample(float(t))[0], goal)

    def _drive(self, goal, q_hold):
        yield self._action(q_hold, goal)  # the robot takes the goal with this action
        while True:
            st = self._state()
            if st.goal_status == "reached":
                return True
            if st.goal_status == "failed":
                return False
            yield self._action(q_hold, goal)

    def _settle_and_mark(self, q, goal, info):
        for _ in range(self.config.settle_frames):
            yield self._action(q, goal)
        rigs.publish(self.config.rig, "scan_pending_view", info)  # this frame's observation is the view
        yield self._action(q, goal)

    def _room_pose(self, grid):
        """The most open spot of the map, facing the centroid of the subscenes."""
        clear = grid.inflated(0.0).clearance_m()
        iy, ix = np.unravel_index(np.argmax(clear), clear.shape)
        x, y = grid.cell_to_world((iy, ix))
        cx, cy = np.mean([[t.x, t.y] for t in self.targets], axis=0)
        return float(x), float(y), float(math.atan2(cy - y, cx - x))

    def _run(self, index: int):
        grid = self._robot.backend.base_map()
        st = self._state()
        home = tuple(float(v) for v in st.base_pose)
        ready = np.asarray(READY_Q, float)
        if index < len(self.targets):
            target = self.targets[index]
            views = plan_views(self._planner, grid, target, n_views=self.config.views_per_target,
                               n_stations=self.config.stations)
        elif index == len(self.targets) and self.config.room_views > 0:
            target = None
            pose = self._room_pose(grid)
            views = plan_room_views(self._planner, grid, pose, n_views=self.config.room_views)
        else:
            logger.warning("%s: every subscene is scanned; holding still (record fewer episodes)", self)
            while True:
                yield self._action(st.q, home)
        name = target.name if target is not None else "room"
        entry = {"subscene": name, "planned_views": len(views), "recorded_views": 0, "skipped_stations": 0}
        self.log.append(entry)
        n = 0
        for station, group in itertools.groupby(views, key=lambda v: v.station):
            group = list(group)
            base = group[0].base_pose
            set_station_scene(self._planner, grid, target, self._state().base_pose)
            yield from self._move_arm(ready, self._state().base_pose)
            if not (yield from self._drive(base, ready)):
                logger.warning("%s: station %d of %s not reachable; skipped", self, station, name)
                entry["skipped_stations"] += 1
                continue
            set_station_scene(self._planner, grid, target, base)
            for view in group:
                try:
                    yield from self._move_arm(view.q, base)
                except Exception as err:  # noqa: BLE001 - no collision-free path: skip the view
                    logger.warning("%s: view %d of %s skipped (%s)", self, n, name, err)
                    continue
                yield from self._settle_and_mark(view.q, base, {"subscene": name, "view": n, "station": station})
                entry["recorded_views"] += 1
                n += 1
        set_station_scene(self._planner, grid, target, self._state().base_pose)
        yield from self._move_arm(ready, self._state().base_pose)
        logger.info("%s: %s scanned, %d views", self, name, n)
        while True:
            st = self._state()
            yield self._action(st.q, tuple(st.base_pose))

    def get_action(self) -> dict:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        if self._robot is None:
            self._attach()
        if self._program is None:
            rigs.publish(self.config.rig, "scan_pending_view", None)
            self._program = self._run(self._episode)
        try:
            return next(self._program)
        except ScanPlanningError as err:
            raise ScannerError(f"tamma_scanner: {err}") from err

    def send_feedback(self, feedback: dict) -> None:
        pass

    def disconnect(self) -> None:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        self._connected = False
        rigs.on_episode_boundary(self.config.rig, "tamma_scanner", None)
        rigs.withdraw(self.config.rig, "scan_pending_view")
        self._robot = None
        self._program = None
