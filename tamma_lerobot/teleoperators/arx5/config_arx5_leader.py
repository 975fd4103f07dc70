"""Configuration of the ARX5 leader arm (``--teleop.type=tamma_arx5_leader``)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.teleoperators.config import TeleoperatorConfig


@TeleoperatorConfig.register_subclass("tamma_arx5_leader")
@dataclass(kw_only=True)
class TammaArx5LeaderConfig(TeleoperatorConfig):
    """ARX5 leader for bilateral teleoperation.

    backend: ``"real"`` -- a second ARX5 made back-drivable (zero stiffness, ``kd`` damping) whose
        joints and gripper are read as the action; ``"sim"`` -- a scripted expert for the desk task
        of the sim follower on the same ``rig``, so that ``lerobot-record`` with both sim backends
        records demonstrations unattended.
    bilateral: feed the follower's joint efforts back to the leader as feed-forward torque, scaled
        by ``feedback_gain`` and clipped to ``max_feedback_nm`` (real backend).
    model / interface: the leader's ARX5 model (usually L5 or X5) and its CAN interface.
    """

    backend: str = "sim"
    rig: str = "default"
    # real backend
    model: str = "X5"
    interface: str = "can1"
    kd: tuple[float, ...] = (0.01, 0.01, 0.01, 0.01, 0.01, 0.01)
    gripper_kd: float = 0.01
    bilateral: bool = True
    feedback_gain: float = 0.3
    max_feedback_nm: float = 2.0
    # sim backend: seeded randomness of the scripted expert's waypoints comes from the scene seed

    def __post_init__(self):
        if self.backend not in ("sim", "real"):
            raise ValueError(f"teleop.backend={self.backend!r} is not one of ('sim', 'real')")
        if len(self.kd) != 6:
            raise ValueError(f"teleop.kd needs 6 values (one per joint), got {len(self.kd)}")
