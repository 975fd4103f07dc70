"""Cameras: the simulated desk D435 (``tamma_sim_rgbd``) and a RealSense that keeps its intrinsics,
depth scale and colour alignment (``tamma_realsense``)."""

from tamma_lerobot.cameras.realsense_d435 import TammaRealSenseCamera, TammaRealSenseCameraConfig
from tamma_lerobot.cameras.sim_rgbd import TammaSimRGBDCamera, TammaSimRGBDCameraConfig

__all__ = ["TammaRealSenseCamera", "TammaRealSenseCameraConfig", "TammaSimRGBDCamera", "TammaSimRGBDCameraConfig"]
