"""The two ways to drive an ARX5 arm: the MuJoCo desk (``sim``) and arx5-interface over CAN (``real``).

Both speak in the SDK's units: joint positions in rad, velocities in rad/s, efforts in N m, the
gripper opening in m. The robot class above them owns the safety limits; a backend only moves the
arm, reads it, and can drop it into damping (the safe stop).
"""

from __future__ import annotations

import importlib
import logging
import os
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from tamma_lerobot import rig as rigs

logger = logging.getLogger(__name__)

ARX5_EXTRA_HINT = "pip install 'lerobot_policy_tamma[arx5]' (the arx5-interface SDK)"


class Arx5SetupError(ConnectionError):
    """The arm cannot be reached: missing SDK, CAN interface down, wrong model."""


@dataclass
class ArmState:
    pos: np.ndarray  # (6,) rad
    vel: np.ndarray  # (6,) rad/s
    effort: np.ndarray  # (6,) N m
    gripper_pos: float  # m
    gripper_vel: float
    gripper_effort: float


class Arx5Backend(ABC):
    kind: str

    @abstractmethod
    def connect(self) -> None: ...

    @abstractmethod
    def read(self) -> ArmState: ...

    @abstractmethod
    def command_joints(self, q: np.ndarray, gripper_m: float) -> None: ...

    @abstractmethod
    def command_eef(self, pose6d: np.ndarray, gripper_m: float) -> None:
        """Tcp pose x, y, z (m), roll, pitch, yaw (rad) in the base frame."""

    @abstractmethod
    def eef_pose6d(self) -> np.ndarray: ...

    @abstractmethod
    def damping(self) -> None:
        """Safe stop: joints go limp with a little damping (hardware), or hold still (sim)."""

    @abstractmethod
    def disconnect(self) -> None: ...


# ---- real hardware ---------------------------------------------------------------------------------


def _load_sdk():
    try:
        return importlib.import_module("arx5_interface")
    except ImportError as err:
        raise Arx5SetupError(f"the ARX5 real backend needs the arx5-interface SDK: {ARX5_EXTRA_HINT}") from err


def _check_can_interface(interface: str, sys_net: str = "/sys/class/net") -> None:
    """SocketCAN interfaces (can0, can1...) must exist and be up; other names (EtherCAT-CAN
    adapters) are left to the SDK."""
    if not interface.startswith(("can", "vcan")):
        return
    path = os.path.join(sys_net, interface)
    bring_up = f"sudo ip link set {interface} up type can bitrate 1000000"
    if not os.path.isdir(path):
        raise Arx5SetupError(
            f"CAN interface {interface!r} not found: plug in the USB-CAN adapter, then `{bring_up}` "
            f"(or `lerobot-setup-can`), or pass --robot.interface=<name>"
        )
    try:
        with open(os.path.join(path, "operstate")) as f:
            state = f.read().strip()
    except OSError:
        state = "unknown"
    if state == "down":
        raise Arx5SetupError(f"CAN interface {interface!r} is down: `{bring_up}`")


class RealArx5Backend(Arx5Backend):
    """arx5-interface's joint controller (or Cartesian controller in eef mode) over CAN.

    ``sdk`` may be given a stand-in module with the same names (tests use a fake that raises)."""

    kind = "real"

    def __init__(self, model: str, interface: str, action_mode: str = "joint", sdk=None,
                 home_on_connect: bool = False, sys_net: str = "/sys/class/net"):
        self.model, self.interface, self.action_mode = model, interface, action_mode
        self._sdk = sdk
        self._sys_net = sys_net
        self.home_on_connect = home_on_connect
        self._ctrl = None
        self._dof = 6

    def connect(self) -> None:
        sdk = self._sdk if self._sdk is not None else _load_sdk()
        self._sdk = sdk
        _check_can_interface(self.interface, self._sys_net)
        cls = sdk.Arx5CartesianController if self.action_mode == "eef" else sdk.Arx5JointController
        try:
            self._ctrl = cls(self.model, self.interface)
        except RuntimeError as err:
            raise Arx5SetupError(
                f"ARX5 {self.model} on {self.interface!r} did not answer ({err}): check power, the CAN "
                f"cable and `ip link show {self.interface}`"
            ) from err
        if self.home_on_connect:
            self._ctrl.reset_to_home()

    def _c(self):
        if self._ctrl is None:
            raise Arx5SetupError("ARX5 real backend used before connect()")
        return self._ctrl

    def read(self) -> ArmState:
        js = self._c().get_joint_state()
        return ArmState(
            pos=np.asarray(js.pos(), dtype=np.float64).copy(),
            vel=np.asarray(js.vel(), dtype=np.float64).copy(),
            effort=np.asarray(js.torque(), dtype=np.float64).copy(),
            gripper_pos=float(js.gripper_pos),
            gripper_vel=float(js.gripper_vel),
            gripper_effort=float(js.gripper_torque),
        )

    def command_joints(self, q: np.ndarray, gripper_m: float) -> None:
        if self.action_mode == "eef":
            raise Arx5SetupError("joint command sent to an ARX5 connected in eef mode")
        zeros = np.zeros(self._dof)
        self._c().set_joint_cmd(self._sdk.JointState(np.asarray(q, np.float64), zeros, zeros, float(gripper_m)))

    def command_eef(self, pose6d: np.ndarray, gripper_m: float) -> None:
        if self.action_mode != "eef":
            raise Arx5SetupError("eef command sent to an ARX5 connected in joint mode")
        self._c().set_eef_cmd(self._sdk.EEFState(np.asarray(pose6d, np.float64), float(gripper_m)))

    def eef_pose6d(self) -> np.ndarray:
        return np.asarray(self._c().get_eef_state().pose_6d(), dtype=np.float64).copy()

    def set_gain(self, kp, kd, gripper_kp: float, gripper_kd: float) -> None:
        self._c().set_gain(self._sdk.Gain(np.asarray(kp, np.float64), np.asarray(kd, np.float64),
                                          float(gripper_kp), float(gripper_kd)))

    def command_torque(self, effort: np.ndarray, gripper_m: float | None = None) -> None:
        """Feed-forward joint torques (with zero stiffness this is pure force feedback)."""
        state = self.read()
        zeros = np.zeros(self._dof)
        g = state.gripper_pos if gripper_m is None else float(gripper_m)
        self._c().set_joint_cmd(self._sdk.JointState(state.pos, zeros, np.asarray(effort, np.float64), g))

    def damping(self) -> None:
        if self._ctrl is not None:
            self._ctrl.set_to_damping()

    def disconnect(self) -> None:
        try:
            self.damping()
        finally:
            self._ctrl = None


# ---- simulator ---------------------------------------------------------------------------------------


def euler_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad; R = Rz(yaw) Ry(pitch) Rx(roll), as the ARX5 SDK's pose_6d) to 3x3."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def matrix_to_euler(R: np.ndarray) -> np.ndarray:
    pitch = np.arcsin(np.clip(-R[2, 0], -1.0, 1.0))
    roll = np.arctan2(R[2, 1], R[2, 2])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def pose6d_to_matrix(pose6d: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = euler_to_matrix(np.asarray(pose6d[3:6], dtype=np.float64))
    T[:3, 3] = pose6d[:3]
    return T


def matrix_to_pose6d(T: np.ndarray) -> np.ndarray:
    return np.concatenate([T[:3, 3], matrix_to_euler(T[:3, :3])])


class SimArx5Backend(Arx5Backend):
    """The MuJoCo desk: one ``send_action`` advances the simulator by one control period.

    The simulator lives on the rig (``tamma_lerobot.rig``) so the sim camera and the sim leader of
    the same run see the same scene. After every saved episode the scene moves to the next seed."""

    kind = "sim"

    def __init__(self, task: str, rig: str, control_hz: float, seed: int, noise: bool,
                 width: int, height: int):
        self.task, self.rig, self.control_hz = task, rig, control_hz
        self.seed, self.noise, self.width, self.height = seed, noise, width, height
        self.sim = None
        self.damped = False
        self._ik = None

    def connect(self) -> None:
        from tamma_lerobot.sim.arx5_desk import Arx5DeskSim

        resume = rigs.get(self.rig, "sim_resume_seed")
        if resume is not None and resume > self.seed:  # lerobot-record --resume: no scene twice
            logger.info("resuming a recording: first scene seed %d (after the dataset's last)", resume)
            self.seed = resume
        self.sim = Arx5DeskSim(self.task, control_hz=self.control_hz, width=self.width, height=self.height,
                               noise=self.noise, seed=self.seed)
        self.sim.reset(self.seed)
        self.damped = False
        rigs.publish(self.rig, "sim", self.sim)
        rigs.publish(self.rig, "sim_episode", {"seed": self.seed, "task": self.task})
        rigs.on_episode_boundary(self.rig, "arx5_sim", self._episode_boundary)

    def _episode_boundary(self, event: str) -> None:
        if self.sim is None:
            return
        if event == "saved":
            log = rigs.get(self.rig, "sim_episode_log") or []
            log.append({"seed": self.seed, "task": self.task, "success": bool(self.sim.is_success()),
                        "time_s": float(self.sim.time_s)})
            rigs.publish(self.rig, "sim_episode_log", log)
            self.seed += 1
        self.sim.reset(self.seed)  # "discarded": the same scene again
        self.damped = False
        rigs.publish(self.rig, "sim_episode", {"seed": self.seed, "task": self.task})

    def _s(self):
        if self.sim is None:
            raise Arx5SetupError("ARX5 sim backend used before connect()")
        return self.sim

    def read(self) -> ArmState:
        js = self._s().joint_state()
        return ArmState(np.asarray(js["pos"], float), np.asarray(js["vel"], float),
                        np.asarray(js["effort"], float), float(js["gripper_pos"]),
                        float(js["gripper_vel"]), float(js["gripper_effort"]))

    def command_joints(self, q: np.ndarray, gripper_m: float) -> None:
        sim = self._s()
        if self.damped:  # a safe-stopped sim arm holds where it is until the next episode
            state = self.read()
            q, gripper_m = state.pos, state.gripper_pos
        sim.step(np.asarray(q, dtype=np.float64), float(gripper_m))

    def command_eef(self, pose6d: np.ndarray, gripper_m: float) -> None:
        """pinocchio IK on the simulator's own kinematics (the SDK's Cartesian controller plays this
        part on hardware), seeded with the measured joints so consecutive targets stay continuous."""
        if self._ik is None:
            from tamma_lerobot.planning.ik import arx5_ik

            self._ik = arx5_ik()
        q = self._ik.solve(pose6d_to_matrix(np.asarray(pose6d, dtype=np.float64)), self.read().pos).q
        self.command_joints(q, gripper_m)

    def eef_pose6d(self) -> np.ndarray:
        return matrix_to_pose6d(self._s().tcp_pose())

    def damping(self) -> None:
        self.damped = True

    def disconnect(self) -> None:
        rigs.on_episode_boundary(self.rig, "arx5_sim", None)
        if self.sim is not None:
            rigs.withdraw(self.rig, "sim", self.sim)
            self.sim.close()
        self.sim = None
