"""What every robot of ours does with its LeRobot cameras: features, reads, shutdown.

A depth camera ``<name>`` gives ``<name>`` (H, W, 3) RGB and ``<name>_depth`` (H, W, 1) uint16 mm,
LeRobot 0.6.1's own depth convention. A camera that fails while reading is reported through the
robot's ``fault(device, err)``, which makes the robot safe and returns the exception to raise.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

logger = logging.getLogger(__name__)


def camera_features(camera_configs: dict) -> dict[str, tuple]:
    ft: dict[str, tuple] = {}
    for name, cfg in camera_configs.items():
        if getattr(cfg, "use_rgb", True):
            ft[name] = (cfg.height, cfg.width, 3)
        if getattr(cfg, "use_depth", False):
            ft[f"{name}_depth"] = (cfg.height, cfg.width, 1)
    return ft


def read_cameras(cameras: dict, camera_configs: dict, obs: dict,
                 fault: Callable[[str, BaseException], BaseException]) -> dict:
    for name, cam in cameras.items():
        cfg = camera_configs[name]
        try:
            if getattr(cfg, "use_rgb", True):
                obs[name] = cam.read_latest()
            if getattr(cfg, "use_depth", False):
                obs[f"{name}_depth"] = cam.read_latest_depth()
        except Exception as err:
            raise fault(f"camera {name!r} ({type(cam).__name__})", err) from err
    return obs


def disconnect_cameras(cameras: dict, owner: object) -> None:
    for cam in cameras.values():
        if cam.is_connected:
            try:
                cam.disconnect()
            except Exception:  # noqa: BLE001 - the robot must still be stopped
                logger.exception("%s: camera disconnect failed", owner)
