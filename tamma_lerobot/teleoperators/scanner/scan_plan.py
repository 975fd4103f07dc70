"""Where to look from when scanning a subscene: base stations around a table and wrist-camera views
aimed at it, solved to collision-free arm configurations.

A subscene is known only roughly, as a point of interest (``ScanTarget``: a point on the map and the
approximate height of its top surface, what a user marks on the base's map app). Stations are
found on the base's occupancy grid: along rays from the target, the first pose whose footprint is
free, plus a margin, facing the target. From each station the camera looks at the target from a
few heights and lateral offsets; each view is a camera pose solved by IK with the table modelled
as a box from the floor to its top (its extent read off the grid), so the arm never reaches into it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from tamma_lerobot.robots.mobile_panda import geometry
from tamma_lerobot.robots.mobile_panda.assets import READY_Q
from tamma_lerobot.robots.mobile_panda.wrist_camera import T_hand_tcp as _T_hand_tcp
from tamma_lerobot.robots.mobile_panda.wrist_camera import cam_to_tcp_target, look_at  # noqa: F401 - re-exported


class ScanPlanningError(RuntimeError):
    pass


@dataclass(frozen=True)
class ScanTarget:
    name: str
    x: float
    y: float
    z: float = 0.75  # approximate height of the top surface (m)
    kind: str = "table"

    @classmethod
    def from_dict(cls, d: dict) -> ScanTarget:
        missing = [k for k in ("name", "x", "y") if k not in d]
        if missing:
            raise ValueError(f"scan target {d} lacks {missing}: give name, x, y (m, map frame) and optionally z "
                             "(top height, m)")
        return cls(str(d["name"]), float(d["x"]), float(d["y"]), float(d.get("z", 0.75)), str(d.get("kind", "table")))


@dataclass
class ScanView:
    target: str
    station: int
    base_pose: tuple[float, float, float]
    q: np.ndarray
    T_map_cam: np.ndarray


def find_stations(grid, target: ScanTarget, n_stations: int = 5, n_rays: int = 48, margin_m: float = 0.12,
                  max_radius_m: float = 2.0, max_gap_m: float = 0.25) -> list[tuple[float, float, float]]:
    """Up to ``n_stations`` base poses around ``target``, spread in angle, each the first free
    footprint along its ray (plus ``margin_m``), facing the target. A side where the first free
    footprint lies more than ``max_gap_m`` beyond a base radius from the subscene's edge (another
    obstacle next to it) gives no station."""
    from tamma_lerobot.planning.navigation import footprint_hit

    candidates = []
    for k in range(n_rays):
        th = 2 * math.pi * k / n_rays
        d = np.array([math.cos(th), math.sin(th)])
        r_exit = None  # where the ray leaves the subscene's footprint
        for r in np.arange(0.0, max_radius_m, 0.05):
            p = np.array([target.x, target.y]) + r * d
            cell = grid.world_to_cell(p)
            if not grid.in_bounds(cell):
                break
            if r_exit is None:
                if not grid.is_occupied(cell):
                    r_exit = r
                continue
            if footprint_hit(grid, p[None], geometry.BASE_RADIUS_M) is None:
                if r - r_exit > geometry.BASE_RADIUS_M + max_gap_m:
                    break  # something else is in the way on this side: the arm would not reach
                q = np.array([target.x, target.y]) + (r + margin_m) * d
                if footprint_hit(grid, q[None], geometry.BASE_RADIUS_M) is None:
                    candidates.append((float(q[0]), float(q[1]), float(math.atan2(-d[1], -d[0])), r + margin_m, th))
                break
    if not candidates:
        raise ScanPlanningError(f"no free base pose around {target.name!r} at ({target.x:.2f}, {target.y:.2f}) within "
                                f"{max_radius_m} m: is the target on the map and not walled in?")
    # spread: greedily pick the candidate farthest in angle from those chosen, the closest one first
    candidates.sort(key=lambda c: c[3])
    chosen = [candidates[0]]
    while len(chosen) < min(n_stations, len(candidates)):
        def gap(c):
            return min(abs((c[4] - o[4] + math.pi) % (2 * math.pi) - math.pi) for o in chosen)
        best = max(candidates, key=gap)
        if gap(best) < math.radians(20):
            break
        chosen.append(best)
    chosen.sort(key=lambda c: c[4])
    return [(c[0], c[1], c[2]) for c in chosen]


def table_box(grid, target: ScanTarget, max_extent_m: float = 1.5):
    """The occupied cells connected to the target on the grid, as an oriented map-frame box (its
    pose ``T_map_box`` and size) from the floor to the target's top height (the minimum-area
    rectangle of the cells); None when nothing is occupied there."""
    from scipy import ndimage

    occ = grid.occupied
    labels, _ = ndimage.label(occ)
    c = grid.world_to_cell((target.x, target.y))
    iy, ix = int(c[0]), int(c[1])
    if not (0 <= iy < occ.shape[0] and 0 <= ix < occ.shape[1]):
        return None
    lab = labels[iy, ix]
    if lab == 0:
        # the target point itself may fall between legs: take the nearest component within 0.5 m
        ys, xs = np.nonzero(labels)
        if len(ys) == 0:
            return None
        d = np.hypot(ys - iy, xs - ix) * grid.resolution
        if d.min() > 0.5:
            return None
        lab = labels[ys[d.argmin()], xs[d.argmin()]]
    import cv2

    ys, xs = np.nonzero(labels == lab)
    xy = grid.cell_to_world(np.stack([ys, xs], 1)).astype(np.float32)
    (cx, cy), (w, h), ang = cv2.minAreaRect(xy)
    size = np.minimum(np.array([w, h]) + grid.resolution, max_extent_m)
    T = np.eye(4)
    a = math.radians(ang)
    T[:3, :3] = [[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]]
    T[:3, 3] = [cx, cy, target.z / 2]
    return T, np.array([size[0], size[1], target.z])


def set_station_scene(planner, grid, target: ScanTarget | None, base_pose) -> None:
    """The planner's scene at a station: the target's table as a box (arm frame), nothing else known."""
    planner.clear()
    box = table_box(grid, target) if target is not None else None
    if box is not None:
        planner.add_box("table", box[1], np.linalg.inv(geometry.T_map_arm(base_pose)) @ box[0])


@functools.lru_cache(maxsize=1)
def aim_above_m() -> float:
    """How far above a subscene's top the scan views aim: the middle of the tallest thing a table
    holds, half the tallest category's typical height (``objects.family_templates``: the bottle's
    0.21 m, so 0.105 m). Aimed at the top itself, a view from 0.30 m above the table put the image's
    upper edge about 10 deg below the horizon, so a tall object on the far half of the table lost its
    top: on dev rooms (pour 400-405, pick & place 200-205, long 500-502; 12 scan views per table at
    320x240) 7 of 15 bottles were never seen whole in any scan view (named cups, or fused from their
    lower half), and 25 of 231 objects; aimed 0.105 m higher, 0 bottles and 8 objects (6 of them on
    the long task's shelf), with the table top as covered as before (0.7 % more 3 cm cells seen).
    Swept on pour 400-405: 0.08 m left one bottle never whole, 0.12 and 0.16 m none, 0.16 m fewer
    whole views of the rest."""
    from tamma_lerobot.objects.family_templates import TRAIN_MEANS, fit_template

    return max(fit_template(c).size[2] for c in TRAIN_MEANS) / 2.0


def plan_views(planner, grid, target: ScanTarget, n_views: int = 20, n_stations: int = 5,
               heights_m=(0.30, 0.50), lateral_m=(-0.12, 0.12), forward_m: float = 0.38,
               aim_above_top_m: float | None = None) -> list[ScanView]:
    """About ``n_views`` views of ``target``: ``n_stations`` stations x (heights x lateral offsets),
    each aimed ``aim_above_top_m`` (default :func:`aim_above_m`) over the target's top and solved by
    collision-free IK; views the arm cannot reach are dropped."""
    stations = find_stations(grid, target, n_stations)
    # every station gets its share: n_views // stations each, one more for the first n_views % stations
    # (cutting the list at n_views dropped the last stations' views, so a side of the table went unseen)
    share, extra = divmod(max(1, n_views), len(stations))
    offsets_all = [(h, lat) for h in heights_m for lat in lateral_m]
    T_hand_tcp = _T_hand_tcp()
    aim = np.array([target.x, target.y, target.z + (aim_above_m() if aim_above_top_m is None else aim_above_top_m)])
    views: list[ScanView] = []
    for si, base in enumerate(stations):
        set_station_scene(planner, grid, target, base)
        T_map_arm = geometry.T_map_arm(base)
        c, s = math.cos(base[2]), math.sin(base[2])
        for h, lat in offsets_all[: max(1, share + (si < extra))]:
            mount = T_map_arm[:3, 3]
            cam = mount + forward_m * np.array([c, s, 0.0]) + lat * np.array([-s, c, 0.0])
            cam[2] = target.z + h
            T_map_cam = look_at(cam, aim)
            try:
                q = planner.ik(cam_to_tcp_target(T_map_cam, base, T_hand_tcp=T_hand_tcp), q_seed=np.asarray(READY_Q))
            except Exception:  # noqa: BLE001 - unreachable or only in collision: skip this view
                continue
            views.append(ScanView(target.name, si, base, q, T_map_cam))
    if not views:
        raise ScanPlanningError(f"no reachable view of {target.name!r}: the arm cannot look at "
                                f"({target.x:.2f}, {target.y:.2f}, {target.z:.2f}) from any station; check the target's z")
    return views[:n_views] if len(views) > n_views else views


def plan_room_views(planner, grid, base_pose, n_views: int = 3, height_m: float = 1.25,
                    pitch_deg: float = 25.0) -> list[ScanView]:
    """Overview views from ``base_pose``: the camera high, pitched down, turned left, ahead, right."""
    planner.clear()
    mount = geometry.T_map_arm(base_pose)[:3, 3]
    yaws = np.linspace(-0.6, 0.6, n_views) if n_views > 1 else [0.0]
    T_hand_tcp = _T_hand_tcp()
    views = []
    for i, dy in enumerate(yaws):
        yaw = base_pose[2] + dy
        cam = mount + np.array([0.25 * math.cos(yaw), 0.25 * math.sin(yaw), 0.0])
        cam[2] = height_m
        aim = cam + np.array([math.cos(yaw), math.sin(yaw), -math.tan(math.radians(pitch_deg))])
        T_map_cam = look_at(cam, aim)
        try:
            q = planner.ik(cam_to_tcp_target(T_map_cam, base_pose, T_hand_tcp=T_hand_tcp), q_seed=np.asarray(READY_Q))
        except Exception:  # noqa: BLE001
            continue
        views.append(ScanView("room", i, tuple(base_pose), q, T_map_cam))
    if not views:
        raise ScanPlanningError("no reachable room overview view: lower height_m")
    return views
