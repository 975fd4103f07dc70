"""The ARX5 leader as a LeRobot ``Teleoperator``.

Actions use the follower's joint-mode names (``joint1.pos`` ... ``joint6.pos``, ``gripper.pos``), so
``lerobot-record --robot.type=tamma_arx5_follower --teleop.type=tamma_arx5_leader`` records them as
they are. The real backend reads a back-drivable arm; the sim backend runs the desk task's scripted
expert on the sim follower's scene (same ``rig``).
"""

from __future__ import annotations

import logging

import numpy as np

from lerobot.teleoperators.teleoperator import Teleoperator
from lerobot.utils.errors import DeviceAlreadyConnectedError, DeviceNotConnectedError

from tamma_lerobot import rig as rigs
from tamma_lerobot.robots.arx5.backends import RealArx5Backend
from tamma_lerobot.robots.arx5.config_arx5_follower import JOINT_NAMES
from tamma_lerobot.teleoperators.arx5.config_arx5_leader import TammaArx5LeaderConfig

logger = logging.getLogger(__name__)

MOTORS = (*JOINT_NAMES, "gripper")


class LeaderDisconnectedError(ConnectionError):
    pass


class TammaArx5Leader(Teleoperator):
    config_class = TammaArx5LeaderConfig
    name = "tamma_arx5_leader"

    def __init__(self, config: TammaArx5LeaderConfig, backend: RealArx5Backend | None = None):
        super().__init__(config)
        self.config = config
        self._backend = backend
        self._connected = False
        self._expert = None
        self._expert_sim = None
        self._expert_episode = None
        self.last_feedback: dict | None = None

    @property
    def action_features(self) -> dict:
        return {f"{m}.pos": float for m in MOTORS}

    @property
    def feedback_features(self) -> dict:
        return {f"{m}.effort": float for m in JOINT_NAMES} if self.config.bilateral else {}

    @property
    def is_connected(self) -> bool:
        return self._connected

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        if self.config.backend == "real":
            # back-drivable: no stiffness, a little damping so the arm does not swing freely
            self._backend.set_gain(np.zeros(6), np.asarray(self.config.kd), 0.0, self.config.gripper_kd)

    def connect(self, calibrate: bool = True) -> None:
        if self._connected:
            raise DeviceAlreadyConnectedError(f"{self} already connected")
        if self.config.backend == "real":
            if self._backend is None:
                self._backend = RealArx5Backend(self.config.model, self.config.interface, "joint")
            self._backend.connect()
            try:
                self.configure()
            except Exception:
                self._backend.damping()
                raise
        self._connected = True

    # ---- actions ------------------------------------------------------------------------------------

    def _sim_action(self) -> dict:
        sim = rigs.require(self.config.rig, "sim", "MuJoCo desk simulator",
                           "the sim leader drives the sim follower: use --robot.backend=sim with the same rig")
        episode = rigs.get(self.config.rig, "sim_episode")
        if self._expert is None or episode != self._expert_episode or self._expert_sim is not sim:
            self._expert = sim.expert()
            self._expert.reset(sim)
            self._expert_sim = sim
            self._expert_episode = dict(episode) if episode else None
        q, g = self._expert.act(sim)
        return {**{f"{j}.pos": float(v) for j, v in zip(JOINT_NAMES, q, strict=True)}, "gripper.pos": float(g)}

    def get_action(self) -> dict:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        if self.config.backend == "sim":
            return self._sim_action()
        try:
            state = self._backend.read()
        except Exception as err:
            self._stop_follower()
            raise LeaderDisconnectedError(
                f"ARX5 leader on {self.config.interface!r} stopped answering ({type(err).__name__}: {err}); "
                f"the follower was put in damping mode. Check the leader's power and CAN cable"
            ) from err
        if self.config.bilateral:
            effort = rigs.get(self.config.rig, "follower_effort")
            if effort:
                self.send_feedback(effort)
        return {**{f"{j}.pos": float(v) for j, v in zip(JOINT_NAMES, state.pos, strict=True)},
                "gripper.pos": float(state.gripper_pos)}

    def _stop_follower(self) -> None:
        follower = rigs.get(self.config.rig, "follower")
        if follower is not None:
            try:
                follower.backend.damping()
            except Exception:  # noqa: BLE001
                logger.exception("could not put the follower in damping mode")

    def send_feedback(self, feedback: dict) -> None:
        """Follower efforts (``joint<i>.effort``, N m) as feed-forward torque on the leader."""
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        effort = np.array([float(feedback.get(f"{j}.effort", 0.0)) for j in JOINT_NAMES])
        torque = np.clip(-self.config.feedback_gain * effort, -self.config.max_feedback_nm, self.config.max_feedback_nm)
        self.last_feedback = {f"{j}.effort": float(t) for j, t in zip(JOINT_NAMES, torque, strict=True)}
        if self.config.backend == "real":
            self._backend.command_torque(torque)

    def disconnect(self) -> None:
        if not self._connected:
            raise DeviceNotConnectedError(f"{self} is not connected")
        try:
            if self._backend is not None and self.config.backend == "real":
                self._backend.disconnect()
        finally:
            self._connected = False
            self._expert = self._expert_sim = None
