"""The ``sim`` backend of ``tamma_mobile_panda``: the MuJoCo room behind the robot's backend interface.

The robot layer (``tamma_lerobot.robots.mobile_panda``) never imports the simulator:
``tamma_lerobot.sim`` registers :func:`make_sim_backend` under ``robot.backend=sim`` when it is
imported.
"""

from __future__ import annotations

import math

import numpy as np

from tamma_lerobot import rig as rigs
from tamma_lerobot.geometry.transforms import wrap_angle
from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics
from tamma_lerobot.planning.navigation import NavigationError, WaypointFollower, plan_base_path
from tamma_lerobot.robots.mobile_panda.backends import (
    MobileBackend,
    MobilePandaSetupError,
    MobileState,
    NavigationGoalFailed,
)
from tamma_lerobot.robots.mobile_panda.config_mobile_panda import TammaMobilePandaConfig
from tamma_lerobot.robots.mobile_panda.kinematics import PandaKinematics
from tamma_lerobot.sim.tamma_room.base_map import sim_base_map, sim_pois
from tamma_lerobot.sim.tamma_room.sim import TammaRoomSim


class RoomWristView:
    """What ``tamma_sim_rgbd`` renders: the room simulator seen from the wrist camera."""

    camera_frame = "map (T_map_cam changes every frame: see the wrist_cam_* observation)"
    T_base_cam = None

    def __init__(self, sim):
        self.sim = sim
        self.camera_intrinsics = PinholeIntrinsics.from_dict(sim.intrinsics())

    @property
    def time_s(self) -> float:
        return float(self.sim.time_s)

    def render_rgbd(self) -> tuple[np.ndarray, np.ndarray]:
        view = self.sim.render_wrist()
        return view["rgb"], view["depth"]


class SimMobileBackend(MobileBackend):
    """The MuJoCo room. ``advance`` steps one control period. Navigation goals are followed with our
    A* planner on the base's map (in the simulator: the scene's geometry in the base's height band,
    what a complete mapping run gives), the way the Slamware agent follows MoveTo on hardware."""

    kind = "sim"

    def __init__(self, layout: str, seed: int, control_hz: float, width: int, height: int, rig: str):
        self.layout, self.seed, self.control_hz = layout, seed, control_hz
        self.width, self.height, self.rig = width, height, rig
        self.sim = None
        self._goal = None
        self._follower = None
        self._goal_status = "idle"
        self._grid = None
        self._kin = PandaKinematics()

    def connect(self) -> None:
        self.sim = TammaRoomSim(layout=self.layout, seed=self.seed, width=self.width, height=self.height,
                                control_hz=self.control_hz)
        self.sim.reset(self.seed)
        rigs.publish(self.rig, "sim", RoomWristView(self.sim))
        rigs.publish(self.rig, "room_sim", self.sim)

    def disconnect(self) -> None:
        if self.sim is not None:
            self.safe_stop()
        rigs.withdraw(self.rig, "room_sim", self.sim)
        self.sim = None

    def _s(self):
        if self.sim is None:
            raise MobilePandaSetupError("mobile Panda sim backend used before connect()")
        return self.sim

    def read(self) -> MobileState:
        s = self._s()
        return MobileState(np.asarray(s.arm_q(), float), np.asarray(s.arm_qd(), float),
                           np.asarray(s.arm_effort(), float), float(s.gripper_width()),
                           np.asarray(s.base_pose(), float), np.asarray(self._base_vel(), float),
                           self._goal_status)

    def _base_vel(self):
        v = getattr(self._s(), "base_velocity", None)
        return v() if callable(v) else (0.0, 0.0)

    def command_arm(self, q: np.ndarray, gripper: float) -> None:
        s = self._s()
        s.set_arm_target(np.asarray(q, float))
        s.set_gripper(float(gripper))

    def command_base_velocity(self, v: float, w: float) -> None:
        self._goal, self._follower, self._goal_status = None, None, "idle"
        self._s().set_base_velocity(float(v), float(w))

    def room_bounds(self, margin: float = 0.0) -> tuple[float, float, float, float]:
        h = self._s().room_half - margin
        return (-h, -h, h, h)

    def base_map(self):
        """The occupancy grid the simulated base navigates on (built once per scene)."""
        if self._grid is None:
            self._grid = sim_base_map(self._s())
        return self._grid

    def pois(self) -> list[dict]:
        """The subscenes as a user marks them on the base's map app (``sim_pois``)."""
        return sim_pois(self._s(), self.seed)

    def command_base_goal(self, x: float, y: float, yaw: float) -> None:
        goal = (float(x), float(y), float(yaw))
        if self._goal is not None and np.allclose(goal[:2], self._goal[:2], atol=0.01) and \
                abs(wrap_angle(goal[2] - self._goal[2])) < math.radians(1):
            return  # the same goal: keep following
        pose = self._s().base_pose()
        try:
            path = plan_base_path(self.base_map(), pose[:2], goal[:2])
        except NavigationError as err:
            self._goal_status = "failed"
            raise NavigationGoalFailed(f"navigation goal ({x:.2f}, {y:.2f}) refused: {err}") from err
        self._goal = goal
        grid = self.base_map()
        self._follower = WaypointFollower(path, grid, goal_yaw=goal[2])
        self._goal_status = "moving"

    def advance(self) -> None:
        s = self._s()
        if self._follower is not None and self._goal_status == "moving":
            cmd = self._follower.step(s.base_pose())  # raises PathBlocked before driving into something
            if cmd.done:
                s.set_base_velocity(0.0, 0.0)
                self._goal_status = "reached"
            else:
                s.set_base_velocity(cmd.v_mps, cmd.w_rps)
        s.step()

    def T_map_cam(self, state: MobileState) -> np.ndarray:
        return np.asarray(self._s().T_map_cam(), float)

    def safe_stop(self) -> None:
        s = self.sim
        if s is None:
            return
        self._goal, self._follower = None, None
        s.set_base_velocity(0.0, 0.0)
        s.set_arm_target(np.asarray(s.arm_q(), float))  # hold where it is


def make_sim_backend(config: TammaMobilePandaConfig) -> SimMobileBackend:
    """``robot.backend=sim``: the room renders the wrist view at the wrist camera's size (640 x 480
    when the camera config leaves it open)."""
    cam = config.cameras[config.wrist_camera]
    return SimMobileBackend(config.layout, config.sim_seed, config.control_hz, cam.width or 640,
                            cam.height or 480, config.rig)
