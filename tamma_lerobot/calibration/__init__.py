"""Camera calibration: checkerboard intrinsics, T_base_cam extrinsics, the calibration file
(:mod:`.camera`), and synthetic checkerboard views of a known camera (:mod:`.synthetic`).

Names are loaded on first use (PEP 562) so that ``python -m tamma_lerobot.calibration.camera``
runs the module once, without a double-import warning.
"""

from __future__ import annotations

import importlib

__all__ = [
    "D435_LIKE",
    "D435_LIKE_DIST",
    "DEFAULT_BOARD",
    "BoardNotFoundError",
    "BoardPose",
    "CalibrationError",
    "CameraCalibration",
    "Checkerboard",
    "ExtrinsicsResult",
    "IntrinsicsResult",
    "board_frame_from_points",
    "board_outline",
    "board_pose",
    "calibrate_extrinsics",
    "calibrate_intrinsics",
    "camera_calibration_path",
    "check_rigid",
    "example_calibration",
    "example_setup",
    "extrinsics_from_board",
    "find_board_corners",
    "load_camera_calibration",
    "look_at",
    "main",
    "mean_rotation",
    "parse_matrix",
    "random_board_poses",
    "render_checkerboard",
    "rotation_angle_deg",
    "save_camera_calibration",
    "write_board_pdf",
]
_SYNTHETIC = {
    "D435_LIKE",
    "D435_LIKE_DIST",
    "board_outline",
    "example_calibration",
    "example_setup",
    "look_at",
    "random_board_poses",
    "render_checkerboard",
}


def __getattr__(name: str):
    if name in _SYNTHETIC:
        return getattr(importlib.import_module(f"{__name__}.synthetic"), name)
    if name in __all__:
        return getattr(importlib.import_module(f"{__name__}.camera"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *__all__])
