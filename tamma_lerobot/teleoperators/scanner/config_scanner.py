"""Configuration of the subscene scanner (``--teleop.type=tamma_scanner``)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.teleoperators.config import TeleoperatorConfig


@TeleoperatorConfig.register_subclass("tamma_scanner")
@dataclass(kw_only=True)
class TammaScannerConfig(TeleoperatorConfig):
    """Scans subscenes with the mobile Panda of the same ``rig`` (``tamma_lerobot.teleoperators.scanner``).

    targets: subscenes as ``[{name: table_a, x: 1.0, y: 0.5, z: 0.74}, ...]`` (map frame, m; ``z`` the
        approximate top height). ``targets_file``: the same as a JSON file. Neither: the base's POIs.
    views_per_target / stations: about this many views per subscene, from this many base stations.
    room_views: views of the whole room in a last episode (0: none).
    settle_frames: frames held at a view before it is marked (the arm settles).
    gripper_m: gripper opening held during the scan.
    """

    rig: str = "default"
    targets: list[dict] | None = None
    targets_file: str | None = None
    views_per_target: int = 20
    stations: int = 5
    room_views: int = 3
    settle_frames: int = 2
    gripper_m: float = 0.04
    plan_timeout_s: float = 5.0
    seed: int = 0

    def __post_init__(self):
        if self.views_per_target < 1 or self.stations < 1:
            raise ValueError("teleop.views_per_target and teleop.stations must be >= 1")
