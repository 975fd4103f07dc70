"""Where the mobile Panda's wrist camera looks: a camera pose aimed at a point, the TCP pose that puts
the camera there (through the hand-eye transform ``geometry.T_HAND_CAM``), and the viewpoints from
which the arm can look at an object in reach before it grasps it or puts something on it.

Frames as everywhere (``skills.interfaces``): camera axes are OpenCV's (z forward, x right, y down).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics
from tamma_lerobot.robots.mobile_panda import geometry
from tamma_lerobot.robots.mobile_panda.assets import READY_Q


@dataclass
class WristFrame:
    """One wrist RGB-D frame as the robot reports it: ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32
    metres (0 = no return), ``T_map_cam`` (the camera in the map, through the robot's believed base
    pose and its calibrated ``T_hand_cam``) and the camera's ``intrinsics``. The same fields as a
    scan view (``perception.views.RGBDView``), so perception reads either."""

    rgb: np.ndarray
    depth: np.ndarray
    T_map_cam: np.ndarray
    intrinsics: PinholeIntrinsics
    meta: dict = field(default_factory=dict)


def look_at(cam_pos, aim) -> np.ndarray:
    """Camera pose (OpenCV axes: z forward, x right, y down) at ``cam_pos`` looking at ``aim``."""
    cam_pos, aim = np.asarray(cam_pos, float), np.asarray(aim, float)
    z = aim - cam_pos
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-6:  # looking straight down: any right vector
        x = np.array([0.0, -1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = cam_pos
    return T


@functools.lru_cache(maxsize=1)
def _T_hand_tcp_cached() -> np.ndarray:
    from tamma_lerobot.robots.mobile_panda.kinematics import PandaKinematics

    k = PandaKinematics()
    q = np.asarray(READY_Q)
    return np.linalg.inv(k.T_arm(q, "panda_hand")) @ k.T_arm(q, "panda_hand_tcp")


def T_hand_tcp() -> np.ndarray:
    """The TCP in the hand frame (fixed by the gripper's geometry)."""
    return _T_hand_tcp_cached().copy()


def cam_to_tcp_target(T_map_cam: np.ndarray, base_pose, T_hand_cam: np.ndarray = geometry.T_HAND_CAM,
                      T_hand_tcp: np.ndarray | None = None) -> np.ndarray:
    """The TCP pose in the arm frame that puts the wrist camera at ``T_map_cam``."""
    T_hand_tcp = _T_hand_tcp_cached() if T_hand_tcp is None else T_hand_tcp
    T_arm_cam = np.linalg.inv(geometry.T_map_arm(base_pose)) @ T_map_cam
    return T_arm_cam @ np.linalg.inv(T_hand_cam) @ T_hand_tcp


def held_in_view(T_tcp_obj: np.ndarray, size, bbox_centre_x: float = 0.0,
                 T_hand_cam: np.ndarray = geometry.T_HAND_CAM, T_hand_tcp: np.ndarray | None = None) -> tuple[float, bool]:
    """Where an object held at ``T_tcp_obj`` (its frame at the bottom centre, bounding box ``size``
    (x, y, z) centred at ``bbox_centre_x`` along x) stands in the wrist camera's image: the fraction of
    the image the rectangle of its box's projected corners covers (clipped to the image), and whether
    that rectangle holds the principal point, where a look aims the camera (``look_at``): then the
    held object hides what the look is for. The camera rides on the hand, so both are the same from
    every arm pose; a bottle held by its body stands in front of the lens. A box reaching behind the
    camera's plane covers everything."""
    T_hand_tcp = _T_hand_tcp_cached() if T_hand_tcp is None else T_hand_tcp
    T_cam_obj = np.linalg.inv(T_hand_cam) @ T_hand_tcp @ np.asarray(T_tcp_obj, float)
    hx, hy, h = 0.5 * float(size[0]), 0.5 * float(size[1]), float(size[2])
    corners = np.array([[bbox_centre_x + sx * hx, sy * hy, z, 1.0] for sx in (-1, 1) for sy in (-1, 1) for z in (0.0, h)])
    P = (T_cam_obj @ corners.T).T[:, :3]
    if np.any(P[:, 2] <= 0.01):
        return 1.0, True
    K = geometry.camera_intrinsics()
    u = K["fx"] * P[:, 0] / P[:, 2] + K["cx"]
    v = K["fy"] * P[:, 1] / P[:, 2] + K["cy"]
    W, H = float(K["width"]), float(K["height"])
    du = max(0.0, min(u.max(), W) - max(u.min(), 0.0))
    dv = max(0.0, min(v.max(), H) - max(v.min(), 0.0))
    centre = bool(u.min() <= K["cx"] <= u.max() and v.min() <= K["cy"] <= v.max())
    return float(du * dv / (W * H)), centre


#: distances (m) from the camera to the object's centre to look from, nearest the D435's sweet spot
#: first (its depth noise grows with the square of the distance; under ~0.3 m it returns nothing)
LOOK_DISTANCES_M = (0.42, 0.36, 0.50)
#: elevations (deg) of the line of sight above the horizontal, and azimuths (deg) about the
#: object from the line towards the arm's base
LOOK_ELEVATIONS_DEG = (55.0, 70.0)
LOOK_AZIMUTHS_DEG = (0.0, 30.0, -30.0)


def look_poses(centre, base_pose, distances=LOOK_DISTANCES_M, elevations_deg=LOOK_ELEVATIONS_DEG,
               azimuths_deg=LOOK_AZIMUTHS_DEG) -> list[np.ndarray]:
    """Camera poses (map) aimed at ``centre`` from the side of the arm's base standing at
    ``base_pose``, in the order to try them: each elevation, then distance, then azimuth."""
    c = np.asarray(centre, float)
    p_arm = geometry.T_map_arm(base_pose)[:3, 3]
    th0 = math.atan2(p_arm[1] - c[1], p_arm[0] - c[0])
    out = []
    for el in elevations_deg:
        for d in distances:
            for az in azimuths_deg:
                th, e = th0 + math.radians(az), math.radians(el)
                cam = c + d * np.array([math.cos(e) * math.cos(th), math.cos(e) * math.sin(th), math.sin(e)])
                out.append(look_at(cam, c))
    return out
