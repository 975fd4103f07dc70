"""The scan recorded by driving (``sim.tamma_room.scan.driven_scan``, ``--env.scan_drive=true``): the
``tamma_scanner`` program drives a ``tamma_mobile_panda`` on the given simulator; its views are where
the camera was, the report gives the simulated time, and the room is put back as it was."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tamma_lerobot import rig as rigs
from tamma_lerobot.robots.mobile_panda.assets import READY_Q
from tamma_lerobot.robots.mobile_panda.kinematics import PandaKinematics
from tamma_lerobot.sim.tamma_room.base_map import sim_base_map, sim_pois
from tamma_lerobot.sim.tamma_room.scan import DrivenScanError, driven_scan
from tamma_lerobot.teleoperators.scanner.scan_plan import ScanTarget, plan_views

W, H = 96, 72
RIG = "test-driven-scan"
N_VIEWS, N_STATIONS = 3, 2


def _angle_deg(R):
    return math.degrees(math.acos(float(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))


def _state(sim):
    return {"base": sim.base_pose(), "q": sim.arm_q(), "t": sim.time_s, "target": sim.arm_target(),
            "objects": {o["name"]: np.asarray(o["T_map_obj"], float) for o in sim.ground_truth_objects()},
            "liquid": sim.liquid_positions()}


@pytest.fixture(scope="module")
def scanned(room_sims):
    """One driven scan of table_0 of the three-table room (seed 0, 96 x 72): 3 views from 2 stations."""
    sim = room_sims.get("three_tables", 0, W, H)
    before = _state(sim)
    views, report = driven_scan(sim, n_views=N_VIEWS, room_views=0, subscenes=["table_0"],
                                n_stations=N_STATIONS, rig=RIG)
    yield sim, before, views, report
    room_sims.get("three_tables", 0, W, H)


def test_driven_views_are_where_the_plan_puts_the_camera(scanned, panda_planner):
    sim, _, views, report = scanned
    target = ScanTarget.from_dict(next(t for t in sim_pois(sim, 0) if t["name"] == "table_0"))
    planned = plan_views(panda_planner, sim_base_map(sim), target, n_views=N_VIEWS, n_stations=N_STATIONS)
    assert len(views) == len(planned) == N_VIEWS
    assert [v.name for v in views] == [f"table_0/{i:02d}" for i in range(N_VIEWS)]
    assert all(v.subscene == "table_0" and set(v.meta) == {"name", "base_pose"} for v in views)
    kin = PandaKinematics()
    worst = [0.0, 0.0]
    for i, v in enumerate(views):
        # in driving order: the nearest planned view is the same one
        d = [np.linalg.norm(v.T_map_cam[:3, 3] - p.T_map_cam[:3, 3]) for p in planned]
        assert int(np.argmin(d)) == i
        p = planned[i]
        # the arm settled on the planned joints: relative to where the base stopped, the camera is
        # where the plan puts it to a few mm / tenths of a degree
        T_arm = kin.T_map_cam(v.meta["base_pose"], p.q)
        assert np.linalg.norm(v.T_map_cam[:3, 3] - T_arm[:3, 3]) < 0.003
        assert _angle_deg(v.T_map_cam[:3, :3].T @ T_arm[:3, :3]) < 0.3
        # the base stops within the follower's tolerance of the station (5 cm, 0.05 rad) and the joints
        # are not re-solved for that: the camera is within that of the planned pose, not closer
        base_err = np.hypot(*(np.asarray(v.meta["base_pose"][:2]) - p.base_pose[:2]))
        assert base_err < 0.06
        worst = [max(worst[0], 1000 * float(np.linalg.norm(v.T_map_cam[:3, 3] - p.T_map_cam[:3, 3]))),
                 max(worst[1], _angle_deg(v.T_map_cam[:3, :3].T @ p.T_map_cam[:3, :3]))]
        assert worst[0] < 90 and worst[1] < 4.0
    assert report["pose_vs_plan_max"]["mm"] == pytest.approx(worst[0], abs=0.2)
    assert report["arm_vs_plan_max"]["mm"] < 3 and report["arm_vs_plan_max"]["deg"] < 0.3


def test_driven_views_depth_matches_a_render_at_their_pose(scanned):
    sim, _, views, _ = scanned
    for v in views:
        assert v.rgb.shape == (H, W, 3) and v.depth.shape == (H, W) and v.depth.dtype == np.float32
        assert (v.intrinsics.width, v.intrinsics.height) == (W, H)
        f = sim.render_view(v.T_map_cam, size=(W, H))
        # the robot is back at its start, which a view aimed over the table may show far behind it
        # (seed 0's first view: 181 pixels 3.7 m away); where it was while the view was recorded, the
        # view shows what is behind it
        seg = sim.segmentation(v.T_map_cam, size=(W, H))
        robot = seg["labels"] == seg["label_names"].index("robot")
        both = (v.depth > 0) & (f["depth"] > 0) & ~robot
        assert both.mean() > 0.8
        close = np.abs(v.depth - f["depth"])[both] < 0.002
        assert close.mean() > 0.99, close.mean()
        # the view looks at the table: its centre pixel is on something about a table top away
        assert 0.2 < float(v.depth[H // 2, W // 2]) < 1.2


def test_report_time_is_the_simulated_scan(scanned):
    sim, _, views, report = scanned
    period = sim.control_period_s
    sub = report["subscenes"]["table_0"]
    assert list(report["subscenes"]) == ["table_0"]
    assert report["views_recorded"] == sub["views_recorded"] == len(views) == N_VIEWS
    assert report["views_planned"] == N_VIEWS and report["stations_skipped"] == 0
    assert report["sim_s"] == pytest.approx(sub["sim_s"], abs=0.01) and report["sim_s"] > 0
    # every view is held for its settle frames and the marked one, the base drives at most 1 m/s
    assert report["sim_s"] >= N_VIEWS * 3 * period + report["base_distance_m"] / 1.0
    assert report["base_distance_m"] > 0.5
    assert report["sim_s"] < 200  # one table, 3 views
    assert report["cpu_s"] > 0 and report["wall_s"] > 0
    json.dumps(report)  # the episode log writes it


def test_robot_ends_at_its_start_and_nothing_moved(scanned):
    sim, before, _, report = scanned
    after = _state(sim)
    assert report["restored"] is True
    assert report["arm_ready_error_rad"] < 0.01  # the scanner brought the arm back before the restore
    assert report["objects_moved_max_mm"] <= 2.0
    assert after["base"] == before["base"] and after["t"] == before["t"] == 0.0
    assert np.array_equal(after["q"], before["q"]) and np.allclose(after["q"], READY_Q, atol=0.01)
    assert np.array_equal(after["target"], before["target"])
    assert sim.base_velocity() == (0.0, 0.0)
    for name, T in before["objects"].items():
        assert np.array_equal(after["objects"][name], T), name
    assert np.array_equal(after["liquid"], before["liquid"])
    assert not [k for r, k, _ in rigs.items("") if r == RIG]  # nothing left on the scan's rig


def test_unreachable_subscene_and_unplannable_target_are_one_line_errors(room_sims):
    sim = room_sims.get("three_tables", 0, W, H)
    start = sim.base_pose()
    poi = next(t for t in sim_pois(sim, 0) if t["name"] == "table_1")
    # a wall all around table_1 on the base's map (a closed door): its stations are free, no path leads there
    grid = sim_base_map(sim)
    ys, xs = np.mgrid[0:grid.occupied.shape[0], 0:grid.occupied.shape[1]]
    xy = grid.cell_to_world(np.stack([ys.ravel(), xs.ravel()], 1)).reshape(*ys.shape, 2)
    r = np.hypot(xy[..., 0] - poi["x"], xy[..., 1] - poi["y"])
    grid.occupied[(r > 1.3) & (r < 1.45)] = True
    with pytest.raises(DrivenScanError) as err:
        driven_scan(sim, n_views=2, room_views=0, subscenes=["table_1"], n_stations=2, grid=grid)
    msg = str(err.value)
    assert "'table_1'" in msg and "reached none" in msg and "no collision-free path" in msg
    assert "\n" not in msg
    assert sim.base_pose() == start and sim.time_s == 0.0  # the room is put back after a failed scan too
    with pytest.raises(DrivenScanError) as err:
        driven_scan(sim, n_views=2, room_views=0, targets=[{"name": "outside", "x": 9.0, "y": 9.0, "z": 0.7}])
    msg = str(err.value)
    assert "'outside'" in msg and "no free base pose" in msg and "\n" not in msg


def test_without_restore_the_robot_stays_stopped_and_moved_objects_raise(room_sims):
    """``restore=False`` leaves the robot where the scan ended (arm at READY_Q, base stopped, the clock at
    the scan's time); an object motion over the limit (here: any, limit < 0) is a one-line error."""
    sim = room_sims.get("three_tables", 0, W, H)
    with pytest.raises(DrivenScanError, match=r"moved '.+' by 0\.0 mm .*must not touch objects") as err:
        driven_scan(sim, n_views=1, room_views=0, subscenes=["table_1"], n_stations=1, restore=False,
                    max_object_motion_m=-1.0)
    assert "\n" not in str(err.value)
    assert sim.time_s > 1.0 and sim.base_pose() != tuple(sim.room.robot_start)
    assert np.allclose(sim.arm_q(), READY_Q, atol=0.005) and sim.base_velocity() == (0.0, 0.0)
    pose = sim.base_pose()
    for _ in range(5):  # what it was left commanded: hold still there
        sim.step()
    assert sim.base_pose() == pose and np.allclose(sim.arm_q(), READY_Q, atol=0.005)
    assert np.abs(sim.arm_qd()).max() < 0.01
    room_sims.get("three_tables", 0, W, H)


def test_env_scan_drive_resets_and_publishes_views(tmp_path):
    """Through the vector env lerobot-eval builds; the scan recorded at twice the wrist resolution."""
    import gymnasium as gym

    from tamma_lerobot.envs.tamma_room import TammaRoomEnv, TammaRoomEnvConfig

    assert TammaRoomEnvConfig(scan_drive=True).gym_kwargs["scan_drive"] is True
    assert TammaRoomEnvConfig().gym_kwargs["scan_drive"] is False
    log = tmp_path / "episodes.jsonl"
    vec = gym.vector.SyncVectorEnv([lambda: TammaRoomEnv(
        task="pick_place", width=W, height=H, scan_views=1, room_views=0, check_feasible=False,
        scan_drive=True, rig="test-driven-env", episode_log=str(log), episode_length=1, scan_width=2 * W, scan_height=2 * H)],
        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    env = vec.envs[0]
    try:
        obs, info = vec.reset(seed=[0])
        scan = rigs.get("test-driven-env", "scan")
        rep = env._scan_report
        assert rep["mode"] == "driven" and set(rep["subscenes"]) == {"table_0", "table_1", "table_2"}
        assert info["scan"]["views_recorded"][0] == rep["views_recorded"] == len(scan["views"]) == 3
        assert info["scan"]["sim_s"][0] == rep["sim_s"] > 0
        assert {v.subscene for v in scan["views"]} == {"table_0", "table_1", "table_2"}
        assert scan["key"].endswith("/driven")  # not the rendered scan's views of the same room
        assert all(v.depth.shape == (2 * H, 2 * W) and v.intrinsics.width == 2 * W for v in scan["views"])
        # the episode starts where the policy expects it: the robot at the start pose, the clock at 0
        assert env.sim.time_s == 0.0 and env.sim.base_pose() == tuple(env.sim.room.robot_start)
        assert np.allclose(obs["agent_pos"][0, :7], READY_Q, atol=0.01)
        assert np.allclose(obs["agent_pos"][0, 8:], env.sim.room.robot_start, atol=1e-5)
        assert not [k for r, k, _ in rigs.items("") if r.startswith("test-driven-env/")]
        env.step(np.r_[READY_Q, 0.08, 0.0, 0.0].astype(np.float32))
        rec = json.loads(log.read_text().splitlines()[-1])
        assert rec["scan"]["views_recorded"] == 3 and rec["scan"]["sim_s"] == rep["sim_s"]
    finally:
        vec.close()
        rigs.withdraw("test-driven-env", "scan")


@pytest.mark.slow
def test_three_table_room_with_12_views_per_table_is_scanned_whole(room_sims):
    """The measured case: every view of every table and the room overviews recorded, nothing moved."""
    sim = room_sims.get("three_tables", 0, 320, 240)
    views, rep = driven_scan(sim, n_views=12, room_views=3)
    print(json.dumps(rep))
    assert list(rep["subscenes"]) == ["table_0", "table_1", "table_2", "room"]
    assert len(views) == rep["views_recorded"] == rep["views_planned"] == 39 and rep["stations_skipped"] == 0
    assert rep["objects_moved_max_mm"] <= 2.0 and rep["arm_vs_plan_max"]["mm"] < 3
    assert rep["sim_s"] == pytest.approx(sum(e["sim_s"] for e in rep["subscenes"].values()), abs=0.05)
    assert sim.time_s == 0.0 and sim.base_pose() == tuple(sim.room.robot_start)
