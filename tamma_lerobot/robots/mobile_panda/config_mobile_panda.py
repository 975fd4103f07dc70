"""Configuration of the Franka Panda on a SLAMTEC Hermes base (``--robot.type=tamma_mobile_panda``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.cameras.configs import CameraConfig
from lerobot.robots.config import RobotConfig

from tamma_lerobot.robots.mobile_panda.assets import ARM_JOINTS

BACKENDS = ("sim", "real")
BASE_ACTIONS = ("velocity", "goal")
LAYOUTS = ("three_tables", "four_subscenes")
CAM_POSE_KEYS = ("cam_x", "cam_y", "cam_z", "cam_qw", "cam_qx", "cam_qy", "cam_qz")
BASE_POSE_KEYS = ("base_x", "base_y", "base_yaw")
BASE_VEL_KEYS = ("base_x", "base_yaw")  # body-frame forward velocity (m/s), yaw rate (rad/s)
BASE_GOAL_KEYS = ("base_goal_x", "base_goal_y", "base_goal_yaw")


@RobotConfig.register_subclass("tamma_mobile_panda")
@dataclass(kw_only=True)
class TammaMobilePandaConfig(RobotConfig):
    """Franka Panda + SLAMTEC Hermes base with a wrist RGB-D camera; the same features on the real
    robot and in the MuJoCo room simulator.

    Fields users usually change:
        backend: ``"sim"`` (MuJoCo room with table subscenes, no hardware) or ``"real"``
            (panda-python for the arm: install the ``franka`` extra; the Slamware REST agent for the
            base).
        base_action: ``"velocity"`` (the action carries ``base_x.vel`` m/s and ``base_yaw.vel``
            rad/s in the base frame) or ``"goal"`` (``base_goal_x.pos``, ``base_goal_y.pos``,
            ``base_goal_yaw.pos`` in the map frame: the base navigates there by itself; a new goal
            replaces the old one).
        max_relative_target: largest change of an arm joint target per action (rad); the joint
            velocity limits of the URDF times the control period also apply, and
            ``max_tcp_speed_mps`` (0.2 m/s, the seed paper's Cartesian speed) caps the TCP's motion.
        fence: base workspace ``[x_min, y_min, x_max, y_max]`` in the map frame (m); commands that
            would leave it are refused (velocity set to zero, goals rejected). ``None``: the sim room's
            walls, no fence on hardware (set one).
        cameras: LeRobot camera configs; ``wrist_camera`` names the one on the hand, whose pose
            ``T_map_cam`` is observed with every frame. With the sim backend and no cameras given, a
            640x480 ``tamma_sim_rgbd`` wrist camera is added.

    Real hardware:
        fci_host: the Panda's FCI address (Desk: enable FCI, unlock the brakes).
        base_host, base_port, base_timeout_s: the Hermes Slamware REST agent.
        hand_eye_file: JSON with ``T_hand_cam`` (4x4) from hand-eye calibration; default: the
            nominal mount in ``geometry.T_HAND_CAM``.

    Sim:
        layout: ``three_tables`` or ``four_subscenes``; sim_seed: the room's random layout.

    control_hz: the rate ``send_action`` is called at (``--dataset.fps``): the joint velocity limits
    are enforced per period of it, and in sim one action advances the simulator by one period.
    """

    backend: str = "sim"
    base_action: str = "velocity"
    max_relative_target: float | None = 0.2
    max_tcp_speed_mps: float | None = 0.2
    max_gripper_step_m: float | None = 0.04
    observe_velocity: bool = False
    fence: list[float] | None = None
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    wrist_camera: str = "wrist"
    rig: str = "default"
    control_hz: float = 10.0

    # real backend
    fci_host: str = "172.16.0.2"
    base_host: str = "192.168.11.1"
    base_port: int = 1448
    base_timeout_s: float = 2.0
    hand_eye_file: str | None = None
    # sim backend
    layout: str = "three_tables"
    sim_seed: int = 0

    def __post_init__(self):
        if self.backend not in BACKENDS:
            raise ValueError(f"robot.backend={self.backend!r} is not one of {BACKENDS}")
        if self.base_action not in BASE_ACTIONS:
            raise ValueError(f"robot.base_action={self.base_action!r} is not one of {BASE_ACTIONS}")
        if self.layout not in LAYOUTS:
            raise ValueError(f"robot.layout={self.layout!r} is not one of {LAYOUTS}")
        if self.fence is not None:
            if len(self.fence) != 4 or not (self.fence[0] < self.fence[2] and self.fence[1] < self.fence[3]):
                raise ValueError(f"robot.fence={self.fence}: give [x_min, y_min, x_max, y_max] with min < max")
        if self.max_relative_target is not None and self.max_relative_target <= 0:
            raise ValueError("robot.max_relative_target must be > 0 rad, or null to disable")
        if self.backend == "sim" and not self.cameras:
            from tamma_lerobot.cameras.sim_rgbd import TammaSimRGBDCameraConfig

            self.cameras = {self.wrist_camera: TammaSimRGBDCameraConfig(rig=self.rig, fps=int(self.control_hz))}
        super().__post_init__()

    @property
    def arm_names(self) -> tuple[str, ...]:
        return (*ARM_JOINTS, "gripper")
