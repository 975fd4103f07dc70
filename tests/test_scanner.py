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
    aim_above_m,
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


@pytest.fixture
def planner(panda_planner):
    return panda_planner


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
    T_box, size = table_box(grid, target)
    assert np.allclose(sorted(size[:2]), [0.6, 1.0], atol=0.051) and size[2] == pytest.approx(0.74)
    assert np.allclose(T_box[:2, 3], [0.0, 0.0], atol=0.03)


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
        # the point aim_above_m() over the target's top projects to the image centre, in front of the camera
        p = np.linalg.inv(T) @ np.array([0.0, 0.0, 0.74 + aim_above_m(), 1.0])
        assert p[2] > 0.2
        u, w, _ = K @ (p[:3] / p[2])
        assert abs(u - 320) < 2 and abs(w - 240) < 2
    # never inside the table: the planner's scene for the last station holds it
    assert not any(planner.in_collision(v.q) for v in views if v.station == views[-1].station)


def test_views_frame_tall_objects_on_the_far_side_of_the_table(planner):
    """The top of a bottle of the template's height (0.21 m) on the half of the table away from the
    camera: aimed at the table top itself, every view of this 1.0 x 0.6 m table cut it off (dev rooms:
    7 of 15 bottles were never seen whole in the scan, and were named cups); aimed aim_above_m()
    higher, the views from 0.45 m off or more see it, and at most half the tops are cut (the
    stations 0.25 m off look down too steeply for any aim)."""
    grid = room_with_table()
    target = ScanTarget("t", 0.0, 0.0, 0.74)
    K = np.array([[615.0, 0, 320], [0, 615.0, 240], [0, 0, 1]])

    def cut_tops(aim_above):
        cut = []
        for v in plan_views(planner, grid, target, n_views=12, n_stations=5, aim_above_top_m=aim_above):
            off = np.linalg.norm(v.T_map_cam[:2, 3])
            away = -v.T_map_cam[:2, 3] / off  # from the camera across the table
            for d in (0.15, 0.25):  # inside the top's far half
                p = np.linalg.inv(v.T_map_cam) @ np.array([*(d * away), 0.74 + 0.21, 1.0])
                u, w, _ = K @ (p[:3] / p[2])
                cut.append((off, not (0 <= u < 640 and 0 <= w < 480)))
        return cut

    assert all(c for _, c in cut_tops(0.0))
    now = cut_tops(None)
    assert not any(c for off, c in now if off >= 0.45), now
    assert sum(c for _, c in now) <= len(now) // 2, now


def test_every_station_gets_its_share_of_the_views(planner):
    """12 views from 5 stations: 3, 3, 2, 2, 2. Cutting one list of 3 per station at 12 left the
    fifth station (a side of the table) without a view."""
    grid = room_with_table()
    target = ScanTarget("t", 0.0, 0.0, 0.74)
    views = plan_views(planner, grid, target, n_views=12, n_stations=5)
    per = np.bincount([v.station for v in views], minlength=5)
    assert len(views) == 12 and len(per) == 5 and per.min() >= 2, per


def test_room_views(planner):
    grid = room_with_table((1.5, 1.5))
    views = plan_room_views(planner, grid, (-1.0, -1.0, math.pi / 4), n_views=3)
    assert len(views) == 3
    kin = PandaKinematics()
    for v in views:
        T = kin.T_map_cam(v.base_pose, v.q)
        assert T[2, 3] > 1.0 and T[2, 2] < 0  # high, looking down


def run(args, cwd, check=True):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    if check:
        assert proc.returncode == 0, f"{args[0]} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.mark.timeout(1200)  # its lerobot-record may take 900 s on a loaded 2-core machine
def test_scan_through_lerobot_record_gives_posed_views_and_survives_a_camera_fault(tmp_path, room_sim):
    """lerobot-record + the scanner on the simulated room: episode 0 scans table_0; its view frames
    unproject (recorded depth, recorded intrinsics, recorded T_map_cam) onto the simulator's table top.
    The camera then times out in episode 1: the run stops with the camera named and episode 0 loads."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics, depth_to_mm_u16, depth_to_points
    from tamma_lerobot.robots.mobile_panda.kinematics import pose7_to_matrix

    root = tmp_path / "scan"
    # 2 reads (rgb, depth) per frame; lerobot-record's episode time is wall-clock, so on a loaded machine
    # episode 0 records fewer than its 600 frames (under a full suite 45 s gave 3 of the 4 views): the
    # fault comes 50 frames into episode 1 at full speed, and still in episode 1 for any episode 0 of
    # more than 50 frames
    cam = "--robot.cameras={wrist: {type: tamma_sim_rgbd, width: 160, height: 120, fps: 10, fault_after_reads: 1300}}"
    proc = run([BIN / "lerobot-record", "--robot.type=tamma_mobile_panda", "--robot.base_action=goal", cam,
                "--teleop.type=tamma_scanner", "--teleop.views_per_target=4", "--teleop.stations=2",
                "--dataset.repo_id=local/scan", f"--dataset.root={root}", "--dataset.num_episodes=3",
                "--dataset.episode_time_s=60", "--dataset.reset_time_s=0", "--dataset.fps=10",
                "--dataset.push_to_hub=false", "--dataset.single_task=scan", "--display_data=false",
                "--play_sounds=false"], tmp_path, check=False)
    log = proc.stdout + proc.stderr
    assert proc.returncode != 0 and "camera 'wrist'" in log and "base was stopped" in log, log[-3000:]
    ds = LeRobotDataset("local/scan", root=root)
    assert ds.meta.total_episodes == 1
    views = [json.loads(x) for x in (root / "meta" / "tamma_scan_views.jsonl").read_text().splitlines()]
    assert len(views) == 4 and {v["subscene"] for v in views} == {"table_0"}
    info = json.loads((root / "meta" / "cameras.json").read_text())["wrist"]
    intr = PinholeIntrinsics.from_dict(info["intrinsics"])
    names = ds.meta.features["observation.state"]["names"]
    pose_idx = [names.index(n) for n in info["pose_features"]]
    table = next(t for t in room_sim(seed=0, width=160, height=120).ground_truth_tables() if t["name"] == "table_0")
    c, s = math.cos(table["yaw"]), math.sin(table["yaw"])
    for v in views:
        item = ds[v["frame_index"]]
        T_map_cam = pose7_to_matrix(item["observation.state"].numpy()[pose_idx])
        depth_mm = depth_to_mm_u16(item["observation.images.wrist_depth"].numpy()[0], "mm")  # decoder: float mm
        pts, valid = depth_to_points(depth_mm, intr, depth_unit="mm", T_base_cam=T_map_cam)
        pts = pts[valid]
        rel = pts[:, :2] - np.asarray(table["centre"])
        local = np.stack([rel @ [c, s], rel @ [-s, c]], 1)
        on_top = (np.abs(local) < np.asarray(table["size"]) / 2 - 0.03).all(1)
        assert on_top.sum() > 500  # the view looks at the table
        z = pts[on_top, 2]
        assert np.mean(np.abs(z - table["height"]) < 0.006) > 0.4, np.percentile(z, [10, 50, 90])
