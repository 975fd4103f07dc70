"""Scan planning on a known map (analytic truth), then the scanner through lerobot-record on the
simulated room."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tamma_lerobot.planning.navigation import OccupancyGrid, footprint_hit
from tamma_lerobot.robots.mobile_panda import geometry
from tamma_lerobot.robots.mobile_panda.kinematics import PandaKinematics
from tamma_lerobot.teleoperators.scanner.scan_plan import (
    ScanPlanningError,
    ScanTarget,
    find_stations,
    look_at,
    plan_room_views,
    plan_views,
    table_box,
)

BIN = Path(sys.executable).parent


def room_with_table(table_xy=(0.0, 0.0), size=(1.0, 0.6)):
    occ = np.zeros((120, 120), bool)  # 6 x 6 m at 5 cm, origin (-3, -3)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    grid = OccupancyGrid(occ, (-3.0, -3.0), 0.05)
    x0, y0 = table_xy[0] - size[0] / 2, table_xy[1] - size[1] / 2
    c0 = grid.world_to_cell((x0 + 0.01, y0 + 0.01))
    c1 = grid.world_to_cell((x0 + size[0] - 0.01, y0 + size[1] - 0.01))
    occ[c0[0]:c1[0] + 1, c0[1]:c1[1] + 1] = True
    return grid


@pytest.fixture(scope="module")
def planner():
    from tamma_lerobot.planning.arm import PandaPlanner

    return PandaPlanner(seed=0)


def test_look_at_points_the_optical_axis():
    T = look_at([1.0, 2.0, 1.5], [2.0, 2.0, 0.5])
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))
    z = T[:3, 2]
    assert np.allclose(z, np.array([1.0, 0.0, -1.0]) / math.sqrt(2))
    assert T[2, 1] < 0  # image y points down in the world
    assert abs(T[2, 0]) < 1e-12  # image x stays horizontal


def test_stations_are_free_around_the_table_and_face_it():
    grid = room_with_table()
    target = ScanTarget("t", 0.0, 0.0, 0.74)
    stations = find_stations(grid, target, n_stations=5)
    assert len(stations) == 5
    for x, y, yaw in stations:
        assert footprint_hit(grid, [[x, y]], geometry.BASE_RADIUS_M) is None
        to_target = math.atan2(-y, -x)
        assert abs((yaw - to_target + math.pi) % (2 * math.pi) - math.pi) < 1e-9
        assert math.hypot(x, y) < 1.3  # close to the table, not across the room
    angles = sorted(math.atan2(y, x) for x, y, _ in stations)
    gaps = np.diff(angles + [angles[0] + 2 * math.pi])
    assert gaps.min() > math.radians(30)  # spread around it
    box = table_box(grid, target)
    assert np.allclose(box[1][:2], [1.0, 0.6], atol=0.051) and box[1][2] == pytest.approx(0.74)


def test_walled_in_target_is_a_clear_error():
    occ = np.ones((40, 40), bool)
    with pytest.raises(ScanPlanningError, match="no free base pose"):
        find_stations(OccupancyGrid(occ, (-1.0, -1.0), 0.05), ScanTarget("t", 0.0, 0.0))


def test_views_put_the_camera_where_planned_and_aim_at_the_target(planner):
    grid = room_with_table()
    target = ScanTarget("t", 0.0, 0.0, 0.74)
    views = plan_views(planner, grid, target, n_views=20, n_stations=5)
    assert len(views) >= 16
    kin = PandaKinematics()
    K = np.array([[615.0, 0, 320], [0, 615.0, 240], [0, 0, 1]])
    for v in views:
        T = kin.T_map_cam(v.base_pose, v.q)
        assert np.linalg.norm(T[:3, 3] - v.T_map_cam[:3, 3]) < 1e-3
        cosang = (np.trace(T[:3, :3].T @ v.T_map_cam[:3, :3]) - 1) / 2
        assert math.degrees(math.acos(min(1.0, cosang))) < 0.5
        # the target projects to the image centre, in front of the camera
        p = np.linalg.inv(T) @ np.array([0.0, 0.0, 0.74, 1.0])
        assert p[2] > 0.2
        u, w, _ = K @ (p[:3] / p[2])
        assert abs(u - 320) < 2 and abs(w - 240) < 2
    # never inside the table: the planner's scene for the last station holds it
    assert not any(planner.in_collision(v.q) for v in views if v.station == views[-1].station)


def test_room_views(planner):
    grid = room_with_table((1.5, 1.5))
    views = plan_room_views(planner, grid, (-1.0, -1.0, math.pi / 4), n_views=3)
    assert len(views) == 3
    kin = PandaKinematics()
    for v in views:
        T = kin.T_map_cam(v.base_pose, v.q)
        assert T[2, 3] > 1.0 and T[2, 2] < 0  # high, looking down
