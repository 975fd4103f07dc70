"""The mobile Panda as a ``skills.MobileManipulator``: what a task runner commands, one control
period at a time, built from nothing but the robot's measured state (joints, gripper opening, base
pose) and the commands it is given.

- ``StateManipulator``: the shared core (latest state, pending commands, forward kinematics,
  "stable" = the arm has stopped); how a period is exchanged is its subclasses' ``step``.
- ``RobotManipulator``: over a connected ``TammaMobilePanda`` of any backend. ``step()`` sends the
  pending command through the robot's ``send_action`` (its safety clipping included), paces to the
  control period on hardware (the simulator steps inside ``send_action``) and reads the new state.
  This is how the real Panda on the Hermes base runs ``skills.TaskRunner`` with no simulator in the
  process.

The state carries no contact sensing (``arm_contacts()`` is empty) and cannot tell whether objects
have settled (``is_stable()`` means the arm has stopped).
"""

from __future__ import annotations

import time

import numpy as np

from tamma_lerobot.robots.mobile_panda import geometry
from tamma_lerobot.robots.mobile_panda.assets import ARM_JOINTS
from tamma_lerobot.robots.mobile_panda.kinematics import PandaKinematics

#: the arm counts as stopped when no joint moved more than this over one period (rad)
STILL_JOINT_STEP_RAD = 2e-4


class StateManipulator:
    """``MobileManipulator`` from the latest state: ``set_state`` feeds it, ``step`` (subclasses)
    exchanges one control period."""

    def __init__(self, control_period_s: float, kin: PandaKinematics | None = None):
        self.control_period_s = float(control_period_s)
        self._kin = kin or PandaKinematics()
        self._q: np.ndarray | None = None
        self._prev_q: np.ndarray | None = None
        self._grip = 0.0
        self._pose = (0.0, 0.0, 0.0)
        self._cmd_q: np.ndarray | None = None
        self._cmd_grip = geometry.GRIPPER_MAX_WIDTH_M
        self._cmd_base = (0.0, 0.0)
        self._steps = 0

    def set_state(self, q, gripper_m: float, base_pose) -> None:
        self._prev_q = self._q
        self._q = np.asarray(q, float).copy()
        self._grip = float(gripper_m)
        self._pose = tuple(float(v) for v in base_pose)
        if self._cmd_q is None:
            self._cmd_q = self._q.copy()

    def _need_state(self) -> None:
        if self._q is None:
            raise RuntimeError("the robot's state was read before the first observation")

    # ---- state ----------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self._steps * self.control_period_s

    def arm_q(self) -> np.ndarray:
        self._need_state()
        return self._q.copy()

    def gripper_width(self) -> float:
        self._need_state()
        return self._grip

    def base_pose(self) -> tuple[float, float, float]:
        self._need_state()
        return self._pose

    def T_map_tcp(self) -> np.ndarray:
        return self._kin.T_map_tcp(self.base_pose(), self.arm_q())

    def arm_contacts(self) -> list:
        return []  # no contact sensing on this robot

    def is_stable(self, *_, **__) -> bool:
        return (self._prev_q is not None and self._q is not None
                and float(np.abs(self._q - self._prev_q).max()) < STILL_JOINT_STEP_RAD)

    # ---- commands ---------------------------------------------------------------------------------
    def set_arm_target(self, q) -> np.ndarray:
        self._cmd_q = np.asarray(q, float).copy()
        return self._cmd_q

    def set_gripper(self, width_m: float) -> float:
        self._cmd_grip = float(np.clip(width_m, 0.0, geometry.GRIPPER_MAX_WIDTH_M))
        return self._cmd_grip

    def set_base_velocity(self, v: float, w: float) -> tuple[float, float]:
        v = float(np.clip(v, -geometry.BASE_MAX_LIN_MPS, geometry.BASE_MAX_LIN_MPS))
        w = float(np.clip(w, -geometry.BASE_MAX_ANG_RPS, geometry.BASE_MAX_ANG_RPS))
        self._cmd_base = (v, w)
        return self._cmd_base

    def action(self) -> np.ndarray:
        """The pending command: 7 joint targets, the gripper opening, base forward and yaw rates."""
        q = self._cmd_q if self._cmd_q is not None else self.arm_q()
        return np.r_[q, self._cmd_grip, self._cmd_base].astype(np.float32)

    def hold_action(self) -> np.ndarray:
        """Stand still where it is: the arm at its measured joints, the base stopped."""
        return np.r_[self.arm_q(), self._cmd_grip, 0.0, 0.0].astype(np.float32)

    def step(self) -> None:
        raise NotImplementedError


class RobotManipulator(StateManipulator):
    """``MobileManipulator`` over a connected ``TammaMobilePanda`` (``base_action="velocity"``).
    ``realtime``: pace ``step()`` to the control period (default: on every backend but ``sim``,
    which advances inside ``send_action``)."""

    def __init__(self, robot, realtime: bool | None = None):
        if robot.config.base_action != "velocity":
            raise ValueError("RobotManipulator drives the base by velocity: connect the robot with "
                             "robot.base_action=velocity")
        super().__init__(robot.period_s, robot._kin)
        self.robot = robot
        self.realtime = robot.backend.kind != "sim" if realtime is None else bool(realtime)
        self._t_next = None
        self._read()

    def _read(self) -> None:
        st = self.robot.backend.read()  # the state only: no camera frames every period
        self.set_state(st.q, st.gripper, st.base_pose)

    def step(self) -> None:
        a = self.action()
        cmd = {f"{j}.pos": float(v) for j, v in zip(ARM_JOINTS, a[:7], strict=True)}
        cmd.update({"gripper.pos": float(a[7]), "base_x.vel": float(a[8]), "base_yaw.vel": float(a[9])})
        self.robot.send_action(cmd)
        if self.realtime:
            now = time.monotonic()
            self._t_next = (now if self._t_next is None else self._t_next) + self.control_period_s
            time.sleep(max(0.0, self._t_next - time.monotonic()))
        self._read()
        self._steps += 1

    @property
    def has_wrist_depth(self) -> bool:
        """Whether the wrist camera records depth (its config's ``use_depth``): asked without a read."""
        cfg = self.robot.config.cameras.get(self.robot.config.wrist_camera)
        return bool(getattr(cfg, "use_depth", False))

    def wrist_view(self):
        """One frame of the wrist RGB-D camera as a ``wrist_camera.WristFrame`` (the camera's own
        intrinsics, depth in metres, ``T_map_cam`` from the base pose, the joints and ``T_hand_cam``),
        or None when the wrist camera records no depth (``use_depth=false``)."""
        from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics
        from tamma_lerobot.robots.mobile_panda.kinematics import pose7_to_matrix
        from tamma_lerobot.robots.mobile_panda.wrist_camera import WristFrame

        name = self.robot.config.wrist_camera
        obs = self.robot.get_observation()  # the cameras' latest frames and the camera pose
        depth, rgb = obs.get(f"{name}_depth"), obs.get(name)
        cam = self.robot.cameras[name]
        if depth is None or rgb is None or not hasattr(cam, "camera_info"):
            return None
        info = cam.camera_info()
        T = pose7_to_matrix(np.array([obs[k] for k in self.robot._cam_pose_names], float))
        d = np.asarray(depth, np.float32).reshape(np.asarray(depth).shape[:2]) * float(info.get("depth_scale_m", 0.001))
        return WristFrame(np.asarray(rgb, np.uint8), d, T, PinholeIntrinsics(**info["intrinsics"]),
                          meta={"name": f"{name}@{self.time_s:.1f}s"})

    def stop(self) -> None:
        """Base stopped, arm holding where it is (the robot's safe stop)."""
        self.robot.backend.safe_stop()
