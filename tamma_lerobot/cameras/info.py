"""Publishing a robot's camera parameters for recordings (``meta/cameras.json``).

Every camera reports what it knows (``camera_info()``: intrinsics, depth unit and scale, alignment);
a calibration file from ``tamma-calibrate-camera`` for this robot and camera overrides the
intrinsics and supplies ``T_base_cam``. ``extra`` adds per-robot facts (e.g. a wrist camera's
``T_hand_cam``).
"""

from __future__ import annotations

from tamma_lerobot import rig as rigs


def publish_camera_info(rig: str, robot_name: str, robot_id: str | None, cameras: dict,
                        extra: dict[str, dict] | None = None) -> None:
    from tamma_lerobot.calibration import camera_calibration_path, load_camera_calibration

    for name, cam in cameras.items():
        info = cam.camera_info() if hasattr(cam, "camera_info") else {"type": type(cam).__name__}
        path = camera_calibration_path(robot_name, robot_id or "default", name)
        if path.is_file():
            calib = load_camera_calibration(path)
            info.update(intrinsics=calib.intrinsics.to_dict(), distortion=list(calib.distortion),
                        T_base_cam=calib.T_base_cam.tolist() if calib.T_base_cam is not None else None,
                        calibration_file=str(path))
        info["robot_type"] = robot_name
        info.update((extra or {}).get(name, {}))
        rigs.publish(rig, f"camera/{name}", info)
