"""A RealSense camera that keeps what point clouds need (``type: tamma_realsense``).

LeRobot 0.6.1's ``intelrealsense`` camera returns depth unaligned to colour, assumes the raw z16
unit is a millimetre and exposes no intrinsics. This subclass of it (same threading, warm-up and
reconnect logic) adds:

- depth aligned to the colour stream (``rs.align``), so one pinhole model serves RGB and depth;
- the depth scale read from the device, with depth returned in true millimetres (uint16) even on
  sensors whose unit is not 1 mm;
- ``camera_info()``: the intrinsics of the stream the depth is expressed in (fx, fy, cx, cy, width,
  height, distortion coefficients), the depth scale and the serial number. The ARX5 follower
  publishes it, and recordings store it in ``meta/cameras.json``, so no numbers are copied by hand.
"""

from __future__ import annotations

import importlib.util
import logging
from dataclasses import dataclass

import numpy as np

from lerobot.cameras.configs import CameraConfig
from lerobot.cameras.realsense import camera_realsense as _lr_rs
from lerobot.cameras.realsense.camera_realsense import RealSenseCamera
from lerobot.cameras.realsense.configuration_realsense import RealSenseCameraConfig

logger = logging.getLogger(__name__)

REALSENSE_EXTRA_HINT = "pip install 'lerobot_policy_tamma[realsense]' (pyrealsense2)"


def _rs():
    return _lr_rs.rs


def _realsense_available() -> bool:
    return _lr_rs.rs is not None or importlib.util.find_spec("pyrealsense2") is not None


@CameraConfig.register_subclass("tamma_realsense")
@dataclass(kw_only=True)
class TammaRealSenseCameraConfig(RealSenseCameraConfig):
    """LeRobot's RealSense fields (``serial_number_or_name``, ``width``, ``height``, ``fps``,
    ``use_rgb``, ``use_depth``...) plus ``align_depth_to_color`` (default on). Depth defaults on."""

    use_depth: bool = True
    align_depth_to_color: bool = True


class TammaRealSenseCamera(RealSenseCamera):
    def __init__(self, config: TammaRealSenseCameraConfig):
        if not _realsense_available():
            raise ImportError(f"the tamma_realsense camera needs pyrealsense2: {REALSENSE_EXTRA_HINT}")
        if _lr_rs.rs is None:  # installed after lerobot's module was imported
            _lr_rs.rs = importlib.import_module("pyrealsense2")
        super().__init__(config)
        self.config = config
        self._align = None
        self.depth_scale_m: float | None = None
        self._intrinsics: dict | None = None
        self._distortion: list[float] | None = None

    # -- hooks into LeRobot's pipeline set-up and read loop -----------------------------------------

    def _configure_capture_settings(self) -> None:
        super()._configure_capture_settings()
        rs = _rs()
        profile = self.rs_profile
        if self.use_depth:
            self.depth_scale_m = float(profile.get_device().first_depth_sensor().get_depth_scale())
        aligned = self.use_depth and self.use_rgb and self.config.align_depth_to_color
        self._align = rs.align(rs.stream.color) if aligned else None
        # depth aligned to colour is expressed in the colour camera's model
        stream = rs.stream.color if (self.use_rgb and (aligned or not self.use_depth)) else rs.stream.depth
        intr = profile.get_stream(stream).as_video_stream_profile().get_intrinsics()
        self._intrinsics = {"fx": float(intr.fx), "fy": float(intr.fy), "cx": float(intr.ppx),
                            "cy": float(intr.ppy), "width": int(intr.width), "height": int(intr.height)}
        self._distortion = [float(c) for c in intr.coeffs]

    def _read_from_hardware(self):
        frames = super()._read_from_hardware()
        return self._align.process(frames) if self._align is not None else frames

    def _postprocess_image(self, image, depth_frame: bool = False):
        if depth_frame and self.depth_scale_m is not None and abs(self.depth_scale_m - 0.001) > 1e-9:
            image = np.clip(np.rint(image.astype(np.float32) * (self.depth_scale_m * 1000.0)), 0, 65535)
            image = image.astype(np.uint16)
        return super()._postprocess_image(image, depth_frame=depth_frame)

    # -- what point clouds need -------------------------------------------------------------------------

    def camera_info(self) -> dict:
        if self._intrinsics is None:
            raise RuntimeError(f"{self}: connect() first; intrinsics are read from the device")
        return {
            "type": "tamma_realsense",
            "serial_number": self.serial_number,
            "intrinsics": dict(self._intrinsics),
            "distortion": list(self._distortion or []),
            "depth_unit": "mm",
            "depth_scale_m": self.depth_scale_m,
            "aligned_to_color": self._align is not None,
            "T_base_cam": None,  # from the robot's camera calibration file when there is one
            "camera_convention": "opencv (x right, y down, z forward)",
        }
