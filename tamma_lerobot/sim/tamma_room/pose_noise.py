"""What the poses a real mobile Panda reports get wrong: a SLAM base's localisation error and a
hand-eye calibration error. The simulator keeps the truth. The env hands the policy the poses with
these errors, so everything the policy derives (the scan's camera poses, the wrist camera's pose,
the base pose it drives by) carries them, as on the robot.

**Base localisation** (a lidar SLAM base such as SLAMTEC's Hermes, localised against its own map):
the reported pose is the true one plus an error ``(ex, ey, eyaw)`` in the map frame. The error
drifts while the base moves and is pulled back by the map matching. Its model is an
Ornstein-Uhlenbeck process in the distance driven: over a step of ``ds`` metres (a turn counts
``TURN_RADIUS_M`` per radian) it keeps ``exp(-ds / decorrelation_m)`` of itself and gains fresh
noise, so its spread stays at ``sigma`` (stationary) however long the base drives. A base standing
still keeps its error. The default spreads, 2.5 cm per axis and 1.2 deg, lie inside the range the
project takes for a Hermes-class base (a few cm and 1-2 deg). They are not a measurement of a
Hermes: SLAMTEC's public material gives none. Errors decorrelate over ``decorrelation_m = 2 m``,
about one table-to-table drive.

**Hand-eye calibration**: ``T_hand_cam`` as calibrated differs from the truth by a fixed small
transform, drawn once per episode: 2 mm per axis and 0.3 deg per axis (1 sigma), "a few mm and
tenths of a degree".

Both are seeded per episode, so a room replays with the same errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tamma_lerobot.geometry.transforms import from_rotvec, invert, se2_to_T, wrap_angle
from tamma_lerobot.robots.mobile_panda.geometry import (
    BASE_DRIFT_DECORRELATION_M,
    BASE_DRIFT_TURN_RADIUS_M,
    BASE_LOCALISATION_SIGMA_DEG,
    BASE_LOCALISATION_SIGMA_M,
)

#: a turn in place of 1 rad drifts the estimate as much as driving this far
TURN_RADIUS_M = BASE_DRIFT_TURN_RADIUS_M


@dataclass(frozen=True)
class PoseErrorConfig:
    """Spreads (1 sigma) of the errors; all zero reproduces the truth."""

    base_sigma_m: float = BASE_LOCALISATION_SIGMA_M
    base_sigma_yaw_deg: float = BASE_LOCALISATION_SIGMA_DEG
    decorrelation_m: float = BASE_DRIFT_DECORRELATION_M
    hand_eye_sigma_m: float = 0.002
    hand_eye_sigma_deg: float = 0.3

    def __post_init__(self):
        for k in ("base_sigma_m", "base_sigma_yaw_deg", "hand_eye_sigma_m", "hand_eye_sigma_deg"):
            if not getattr(self, k) >= 0.0:
                raise ValueError(f"PoseErrorConfig.{k}={getattr(self, k)}: a spread must be >= 0")
        if not self.decorrelation_m > 0.0:
            raise ValueError(f"PoseErrorConfig.decorrelation_m={self.decorrelation_m}: must be > 0 (m)")


class PoseErrors:
    """One episode's errors. ``base_pose(true_pose)`` returns the reported base pose and moves the
    drift along the distance from the previous call. ``T_map_cam(T_true, true_base_pose)`` returns a
    camera pose as the robot believes it: the camera moved with the base's error (about the true
    base position), then seen through the calibrated hand-eye transform."""

    def __init__(self, rng: np.random.Generator, config: PoseErrorConfig | None = None):
        self.cfg = config or PoseErrorConfig()
        self._rng = rng
        self._sigma = np.array([self.cfg.base_sigma_m, self.cfg.base_sigma_m,
                                math.radians(self.cfg.base_sigma_yaw_deg)])
        self.error = self._sigma * rng.standard_normal(3)  # (ex, ey, eyaw): drawn from the stationary law
        self._last: np.ndarray | None = None
        rv = math.radians(self.cfg.hand_eye_sigma_deg) * rng.standard_normal(3)
        tv = self.cfg.hand_eye_sigma_m * rng.standard_normal(3)
        self.T_cam_true_cam_believed = from_rotvec(rv, tv)  # T_hand_cam(believed) = T_hand_cam(true) @ this
        self.driven_m = 0.0

    def _advance(self, true_pose) -> None:
        p = np.asarray(true_pose, float)
        if self._last is not None:
            ds = float(np.hypot(*(p[:2] - self._last[:2]))) + TURN_RADIUS_M * abs(wrap_angle(p[2] - self._last[2]))
            if ds > 0.0:
                keep = math.exp(-ds / self.cfg.decorrelation_m)
                self.error = keep * self.error + math.sqrt(1.0 - keep * keep) * self._sigma * self._rng.standard_normal(3)
                self.driven_m += ds
        self._last = p

    def _reported(self, true_pose) -> np.ndarray:
        """(x, y, yaw) as reported at the current error, without advancing it."""
        p = np.asarray(true_pose, float) + self.error
        return np.array([p[0], p[1], wrap_angle(p[2])])

    def base_pose(self, true_pose) -> np.ndarray:
        """The reported (x, y, yaw) for the true one; advances the drift."""
        self._advance(true_pose)
        return self._reported(true_pose)

    def map_correction(self, true_pose) -> np.ndarray:
        """``T_map_base(reported) @ inv(T_map_base(true))`` at the current error: what the base's error
        does to anything the robot locates through its base pose."""
        return se2_to_T(*self._reported(true_pose)) @ invert(se2_to_T(*np.asarray(true_pose, float)))

    def T_map_cam(self, T_map_cam_true, true_base_pose, advance: bool = True) -> np.ndarray:
        """The camera pose the robot believes in, for the true one taken at ``true_base_pose``."""
        if advance:
            self._advance(true_base_pose)
        return self.map_correction(true_base_pose) @ np.asarray(T_map_cam_true, float) @ self.T_cam_true_cam_believed


__all__ = ["TURN_RADIUS_M", "PoseErrorConfig", "PoseErrors"]
