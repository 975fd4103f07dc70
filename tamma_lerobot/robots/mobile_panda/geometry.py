"""The mobile manipulator's fixed geometry and limits: one definition for the simulator, the
planners and the robot class.

Frames (all right-handed, z up unless stated):

- ``map``: the world; the base pose is (x, y, yaw) of ``base`` in ``map``.
- ``base``: the Hermes base centre on the floor, x forward.
- ``arm``: the Panda's ``panda_link0``, fixed on the base at ``T_BASE_ARM``.
- ``hand``: the Panda's ``panda_hand`` link; ``tcp`` is ``panda_hand_tcp`` (between the fingertips).
- ``cam``: the wrist RGB-D camera, OpenCV convention (x right, y down, z forward), fixed on the hand
  at ``T_HAND_CAM``.

Numbers: the Hermes footprint is about 0.52 x 0.47 m (we use a 0.30 m radius disc, margin
included); the Panda sits on a riser; the seed paper caps the base at 1 m/s and the arm's
Cartesian speed at 0.2 m/s; the camera is a D435 (640x480 depth aligned to colour).
"""

from __future__ import annotations

import numpy as np

from tamma_lerobot.geometry.transforms import from_rt, se2_to_T, trans

BASE_RADIUS_M = 0.30
BASE_HEIGHT_M = 0.40  # top of the base + riser, where panda_link0 sits
T_BASE_ARM = trans(0.12, 0.0, BASE_HEIGHT_M)

# camera on the hand: looks along the hand's approach axis (+z of panda_hand), offset to the side
# of the fingers so they stay out of most of the image
T_HAND_CAM = from_rt([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], [0.06, 0.0, 0.04])

# D435 colour-aligned depth at 640x480 (typical factory intrinsics)
CAMERA_WIDTH, CAMERA_HEIGHT = 640, 480
CAMERA_FX, CAMERA_FY, CAMERA_CX, CAMERA_CY = 615.0, 615.0, 320.0, 240.0
DEPTH_NEAR_M, DEPTH_FAR_M = 0.1, 6.0

BASE_MAX_LIN_MPS = 1.0
# localisation accuracy of a Hermes-class lidar SLAM base (1 sigma per axis, and in yaw): inside the
# "few cm and 1-2 deg" such bases are taken to give; SLAMTEC publishes no figure. The policy's prior
# (policy.base_sigma_*) and the simulator's pose errors (sim.tamma_room.pose_noise) default to it.
BASE_LOCALISATION_SIGMA_M = 0.025
BASE_LOCALISATION_SIGMA_DEG = 1.2
# how that error changes while the base moves: it decorrelates over this much driving (a turn in place
# of 1 rad counting as BASE_DRIFT_TURN_RADIUS_M of it); taken, not published either. The simulator's
# drift and the policy's belief of how stale a located pose is both use them
BASE_DRIFT_DECORRELATION_M = 2.0
BASE_DRIFT_TURN_RADIUS_M = 0.3
BASE_MAX_ANG_RPS = 1.0
ARM_MAX_CART_MPS = 0.2
GRIPPER_MAX_WIDTH_M = 0.08
GRIPPER_FORCE_N = 5.0


def camera_intrinsics(width: int = CAMERA_WIDTH, height: int = CAMERA_HEIGHT) -> dict:
    """The D435 intrinsics scaled to ``width`` x ``height`` (same field of view)."""
    sx, sy = width / CAMERA_WIDTH, height / CAMERA_HEIGHT
    return {"fx": CAMERA_FX * sx, "fy": CAMERA_FY * sy, "cx": (CAMERA_CX + 0.5) * sx - 0.5,
            "cy": (CAMERA_CY + 0.5) * sy - 0.5, "width": int(width), "height": int(height)}


def base_pose_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    """``T_map_base`` from the planar pose."""
    return se2_to_T(x, y, yaw)


def T_map_arm(base_pose) -> np.ndarray:
    return base_pose_matrix(*base_pose) @ T_BASE_ARM
