"""Posed RGB-D views: the input of TaMMa's scene memory, from a recorded scan or from the simulator.

A ``RGBDView`` is one wrist-camera frame: ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 metres
(0 = no return), ``T_map_cam`` (4x4, OpenCV camera axes: x right, y down, z forward; ``p_map =
T_map_cam @ p_cam``), ``intrinsics`` (``PinholeIntrinsics``) and the ``subscene`` it looks at (a
table's name, or ``"room"`` for the overview views).

Sources:

- ``views_from_dataset(root)``: a scan recorded with ``lerobot-record --teleop.type=tamma_scanner``
  (one episode per subscene, the settled view frames listed in ``meta/tamma_scan_views.jsonl``, the
  camera pose in the ``<cam>_cam_{x,y,z,qw,qx,qy,qz}.pos`` state entries, intrinsics in
  ``meta/tamma_cameras.json``).
- ``tamma_lerobot.sim.tamma_room.scan.sim_scan(sim)``: the same scan plan (``scan_plan.plan_views``:
  base stations around each subscene, IK-reachable wrist views aimed at it, plus room overviews)
  rendered with the simulator's wrist sensor placed at each planned camera pose, without driving
  there. The images are what the robot would record at those poses; the time it takes to drive is
  not spent. It lives with the simulator, which builds these views; this module imports no simulator.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics


class ScanError(ValueError):
    """A view or a scan that cannot be used (missing pose, wrong shape, no depth)."""


@dataclass
class RGBDView:
    rgb: np.ndarray
    depth: np.ndarray
    T_map_cam: np.ndarray
    intrinsics: PinholeIntrinsics
    subscene: str | None = None
    meta: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return str(self.meta.get("name", f"{self.subscene}/view"))

    def crop(self, box) -> RGBDView:
        """The window ``box = (x0, y0, x1, y1)`` (pixels, end exclusive) of this view as a view of its
        own: the same camera pose, the principal point shifted by ``(x0, y0)``. A pixel of the crop
        sees exactly what the same pixel of the full view sees."""
        W, H = int(self.intrinsics.width), int(self.intrinsics.height)
        x0, y0, x1, y1 = (int(b) for b in box)
        if not (0 <= x0 < x1 <= W and 0 <= y0 < y1 <= H):
            raise ScanError(f"view {self.name}: crop {(x0, y0, x1, y1)} is empty or outside the {W}x{H} "
                            "image")
        i = self.intrinsics
        intr = PinholeIntrinsics(fx=i.fx, fy=i.fy, cx=i.cx - x0, cy=i.cy - y0, width=x1 - x0, height=y1 - y0)
        meta = {**self.meta, "name": f"{self.name}[{x0}:{x1},{y0}:{y1}]", "window": (x0, y0, x1, y1)}
        rgb = np.ascontiguousarray(self.rgb[y0:y1, x0:x1])
        depth = np.ascontiguousarray(self.depth[y0:y1, x0:x1])
        return RGBDView(rgb, depth, self.T_map_cam, intr, self.subscene, meta)

    def validate(self) -> RGBDView:
        """Raise ``ScanError`` naming the view and the fix when anything is unusable."""
        n = self.name
        intr = self.intrinsics
        if not isinstance(intr, PinholeIntrinsics):
            raise ScanError(f"view {n}: intrinsics missing; pass PinholeIntrinsics (fx, fy, cx, cy, width, height)")
        H, W = int(intr.height), int(intr.width)
        rgb, depth = np.asarray(self.rgb), np.asarray(self.depth)
        if rgb.shape != (H, W, 3):
            raise ScanError(f"view {n}: rgb has shape {rgb.shape}, expected ({H}, {W}, 3) from the intrinsics")
        if depth.shape != (H, W):
            raise ScanError(f"view {n}: depth has shape {depth.shape}, expected ({H}, {W}) from the intrinsics")
        T = None if self.T_map_cam is None else np.asarray(self.T_map_cam, float)
        if T is None or T.shape != (4, 4) or not np.isfinite(T).all():
            raise ScanError(f"view {n}: camera pose missing or not a finite 4x4 T_map_cam; record the scan with "
                            "the robot's pose features (tamma_mobile_panda publishes <cam>_cam_*.pos)")
        R = T[:3, :3]
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-4 or np.linalg.det(R) < 0:
            raise ScanError(f"view {n}: T_map_cam's rotation is not orthonormal; pass a rigid camera pose")
        d = np.nan_to_num(depth.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        if not (d > 0).any():
            raise ScanError(f"view {n}: depth is all zero/invalid; check the depth stream (unit, alignment) "
                            "or drop this view")
        self.rgb = rgb.astype(np.uint8, copy=False)
        self.depth = d
        self.T_map_cam = T
        return self


def validate_views(views: list[RGBDView]) -> list[RGBDView]:
    if not views:
        raise ScanError("no views: scan the subscenes first (lerobot-record --teleop.type=tamma_scanner, or sim_scan)")
    return [v.validate() for v in views]


def pose7_to_T(p) -> np.ndarray:
    from tamma_lerobot.robots.mobile_panda.kinematics import pose7_to_matrix

    return pose7_to_matrix(np.asarray(p, float))


# ---- recorded scan -------------------------------------------------------------------------------


def views_from_dataset(root: str | Path, repo_id: str | None = None, camera: str = "wrist") -> list[RGBDView]:
    """The settled scan views of a scan dataset recorded with the ``tamma_scanner`` teleoperator."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from tamma_lerobot.geometry.pointcloud import depth_to_mm_u16

    root = Path(root)
    side = root / "meta" / "tamma_scan_views.jsonl"
    if not side.exists():
        raise ScanError(f"{side} not found: this is not a scan recorded with --teleop.type=tamma_scanner "
                        "(the scanner marks each settled view there)")
    rows = [json.loads(line) for line in side.read_text().splitlines() if line.strip()]
    cams_file = root / "meta" / "cameras.json"
    info = json.loads(cams_file.read_text()).get(camera) if cams_file.exists() else None
    if not info or "intrinsics" not in info or "pose_features" not in info:
        raise ScanError(f"{cams_file} lacks the {camera!r} camera's intrinsics or pose features: record the scan with "
                        "--robot.type=tamma_mobile_panda and a depth camera named {camera!r}")
    intr = PinholeIntrinsics.from_dict(info["intrinsics"])
    ds = LeRobotDataset(repo_id or f"local/{root.name}", root=root)
    names = ds.meta.features["observation.state"]["names"]
    missing = [k for k in info["pose_features"] if k not in names]
    if missing:
        raise ScanError(f"{root}: observation.state lacks the camera pose entries {missing}: the scan has no "
                        "camera poses; re-record it with --robot.type=tamma_mobile_panda")
    idx = [names.index(k) for k in info["pose_features"]]
    base_idx = [names.index(k) for k in ("base_x.pos", "base_y.pos", "base_yaw.pos")] if all(
        k in names for k in ("base_x.pos", "base_y.pos", "base_yaw.pos")) else None
    ep_from = {int(e): int(f) for e, f in zip(ds.meta.episodes["episode_index"],
                                              ds.meta.episodes["dataset_from_index"], strict=True)}
    out = []
    for r in rows:
        ep = int(r["episode_index"])
        if ep not in ep_from:
            continue  # a view of an episode that was not saved (interrupted recording)
        item = ds[ep_from[ep] + int(r["frame_index"])]
        rgb = (item[f"observation.images.{camera}"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        depth = item[f"observation.images.{camera}_depth"].numpy()[0]  # the video decoder gives float mm
        depth_m = depth_to_mm_u16(depth, "mm").astype(np.float32) / 1000.0
        state = item["observation.state"].numpy()
        T = pose7_to_T(state[idx])
        meta = {"name": f"{r.get('subscene')}/{r.get('view')}", "episode": ep, "frame": int(r["frame_index"])}
        if base_idx is not None:  # the base station it was taken from (registration groups by it)
            meta["base_pose"] = tuple(float(state[i]) for i in base_idx)
        out.append(RGBDView(rgb, depth_m, T, intr, str(r.get("subscene")), meta))
    return validate_views(out)
