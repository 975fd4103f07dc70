"""Configuration of the ARX5 follower arm (``--robot.type=tamma_arx5_follower``).

The type name carries our prefix so it never collides with the third-party ``arx5`` LeRobot plugin.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.cameras.configs import CameraConfig
from lerobot.robots.config import RobotConfig

# Joint limits (rad) and gripper range (m) of the X5/L5, as the SDK's RobotConfig reports them.
JOINT_NAMES = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
JOINT_LOW = (-3.14, -0.05, -0.1, -1.6, -1.57, -2.0)
JOINT_HIGH = (2.618, 3.5, 3.2, 1.55, 1.57, 2.0)
GRIPPER_MAX_M = 0.088
EEF_KEYS = ("eef_x", "eef_y", "eef_z", "eef_roll", "eef_pitch", "eef_yaw")

BACKENDS = ("sim", "real")
ACTION_MODES = ("joint", "eef")


@RobotConfig.register_subclass("tamma_arx5_follower")
@dataclass(kw_only=True)
class TammaArx5FollowerConfig(RobotConfig):
    """ARX5 follower: the same features on the real arm and in the MuJoCo desk simulator.

    Fields users usually change:
        backend: ``"sim"`` (MuJoCo desk, no hardware) or ``"real"`` (arx5-interface over CAN; install
            the ``arx5`` extra and bring up the CAN interface first).
        task: desk task loaded by the sim backend: bowl, drawer, lemon_bowl, lemon_drawer.
        action_mode: ``"joint"`` (6 joint targets in rad + gripper opening in m, the default and what
            the demonstrations record) or ``"eef"`` (tcp pose x, y, z in m and roll, pitch, yaw in rad
            in the base frame + gripper; the SDK's Cartesian controller on hardware, IK in sim).
        max_relative_target: largest change of a joint target per action, in rad (``None`` disables;
            keep it on for hardware). ``max_gripper_step_m`` and ``max_eef_step_m`` do the same for
            the gripper and for the tcp position in eef mode.
        cameras: LeRobot camera configs. With the sim backend and no cameras given, one
            ``tamma_sim_rgbd`` camera named ``d435`` (RGB + depth) is added.
        rig: name shared with the leader and sim cameras of this run (see ``tamma_lerobot.rig``).

    Real hardware:
        model: ``"X5"`` or ``"L5"``. They differ in base motors; choosing the wrong one is dangerous.
        interface: SocketCAN interface (``can0``) or the EtherCAT-CAN adapter name.

    Sim:
        sim_control_hz: every ``send_action`` advances the simulator by one period of this rate; set
            it to the recording's ``--dataset.fps`` (10 Hz matches the paper's demonstrations).
        sim_seed: seed of the first scene; each saved episode moves to the next seed.
        sim_noise: D435-like depth noise (holes at edges, dropouts on transparent objects).
    """

    backend: str = "sim"
    task: str = "bowl"
    action_mode: str = "joint"
    max_relative_target: float | None = 0.25
    max_gripper_step_m: float | None = 0.03
    max_eef_step_m: float = 0.03
    observe_velocity: bool = False  # adds `<joint>.vel`; lerobot-rollout routes `.pos` and `.vel`
    observe_effort: bool = False  # adds `<joint>.effort` (recorded in the state; not routed by rollout)
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    rig: str = "default"

    # real backend
    model: str = "X5"
    interface: str = "can0"
    home_on_connect: bool = False  # move to the SDK's home pose after connecting
    # sim backend
    sim_control_hz: float = 10.0
    sim_seed: int = 0
    sim_noise: bool = False

    def __post_init__(self):
        if self.backend not in BACKENDS:
            raise ValueError(f"robot.backend={self.backend!r} is not one of {BACKENDS}")
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"robot.action_mode={self.action_mode!r} is not one of {ACTION_MODES}")
        if self.model not in ("X5", "L5"):
            raise ValueError(f"robot.model={self.model!r}: use X5 or L5 (they differ in base motors)")
        if self.max_relative_target is not None and self.max_relative_target <= 0:
            raise ValueError("robot.max_relative_target must be > 0 rad, or null to disable")
        if self.backend == "sim" and not self.cameras:
            from tamma_lerobot.cameras.sim_rgbd import TammaSimRGBDCameraConfig

            self.cameras = {"d435": TammaSimRGBDCameraConfig(rig=self.rig)}
        super().__post_init__()

    @property
    def motor_names(self) -> tuple[str, ...]:
        return (*JOINT_NAMES, "gripper")

    @property
    def action_names(self) -> tuple[str, ...]:
        if self.action_mode == "eef":
            return (*EEF_KEYS, "gripper")
        return self.motor_names
