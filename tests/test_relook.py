"""The closed-loop look (``perception.relook``, ``TaskRunner._look``, ``PerceivedWorld.look``):
finding an object again in one wrist view taken from a look pose, from a belief that is centimetres
off, against the simulator's ground truth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tamma_lerobot.perception.relook import LookError, locate_in_view
from tamma_lerobot.perception.semantics import station_spread_m
from tamma_lerobot.perception.views import RGBDView
from tamma_lerobot.robots.mobile_panda.wrist_camera import cam_to_tcp_target, look_at, look_poses

SPREAD = station_spread_m(0.025, 1.2)  # the policy's default search radius


def test_station_spread_is_the_rayleigh_quantile_of_two_stations_errors():
    # one station: 2.5 cm per axis and 1.2 deg at 1 m; the difference of two: sqrt(2) of it per axis
    s = math.hypot(0.025, math.radians(1.2))
    assert station_spread_m(0.025, 1.2) == pytest.approx(math.sqrt(2) * s * math.sqrt(-2 * math.log(0.05)))
    rng = np.random.default_rng(0)
    d = rng.normal(0.0, s, (200_000, 2)) - rng.normal(0.0, s, (200_000, 2))  # two stations' planar errors
    assert np.mean(np.hypot(d[:, 0], d[:, 1]) <= station_spread_m(0.025, 1.2)) == pytest.approx(0.95, abs=0.003)
    assert station_spread_m(0.0, 0.0) == 0.0
    with pytest.raises(ValueError, match="spreads must be >= 0"):
        station_spread_m(-0.01, 1.0)


def test_look_poses_aim_the_camera_at_the_object_from_the_base_side():
    centre, base = np.array([1.0, 0.5, 0.8]), (0.3, 0.5, 0.0)
    poses = look_poses(centre, base)
    assert len(poses) == 18
    first = poses[0]
    z = first[:3, 2]  # the optical axis points at the centre
    assert np.allclose(first[:3, 3] + z * np.linalg.norm(centre - first[:3, 3]), centre, atol=1e-9)
    assert np.linalg.norm(first[:3, 3] - centre) == pytest.approx(0.42)
    assert first[0, 3] < centre[0]  # on the base's side of the object
    assert math.degrees(math.asin((first[2, 3] - centre[2]) / 0.42)) == pytest.approx(55.0)
    # the TCP target puts the camera there: hand-eye chain inverted exactly
    from tamma_lerobot.robots.mobile_panda import geometry
    from tamma_lerobot.robots.mobile_panda.wrist_camera import T_hand_tcp

    T_arm_tcp = cam_to_tcp_target(first, base)
    T_map_cam = geometry.T_map_arm(base) @ T_arm_tcp @ np.linalg.inv(T_hand_tcp()) @ geometry.T_HAND_CAM
    assert np.allclose(T_map_cam, first, atol=1e-9)


def _view(sim, T_map_cam, noise_rng=None):
    f = sim.render_view(T_map_cam)
    depth = f["depth"]
    if noise_rng is not None:
        from tamma_lerobot.sim.tamma_room.sensor_noise import noisy_depth

        depth = noisy_depth(sim, f, noise_rng)
    from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics

    return RGBDView(f["rgb"], depth.astype(np.float32), f["T_map_cam"], PinholeIntrinsics(**f["intrinsics"]))


def _base_beside(obj, tables) -> tuple[float, float, float]:
    """A base pose 0.75 m from the object, on the far side of it from its table's centre."""
    t = tables[obj["table"]]
    d = np.asarray(obj["centre"][:2]) - np.asarray(t["centre"])
    d = d / max(np.linalg.norm(d), 1e-6)
    p = np.asarray(obj["centre"][:2]) + 0.75 * d
    return float(p[0]), float(p[1]), math.atan2(-d[1], -d[0])


@pytest.mark.parametrize("noise", [True, pytest.param(False, marks=pytest.mark.slow)])  # clean: the easy case
def test_locate_in_view_recovers_the_true_position_from_a_belief_centimetres_off(room_sim, noise):
    sim = room_sim("three_tables", seed=3, width=160, height=120)
    tables = {t["name"]: t for t in sim.ground_truth_tables()}
    rng = np.random.default_rng(7)
    errors, found = [], 0
    objs = [o for o in sim.ground_truth_objects() if o["table"] in tables and o["category"] != "bottle"]
    assert len(objs) >= 8
    for o in objs:
        base = _base_beside(o, tables)
        view = _view(sim, look_poses(o["centre"], base)[0], rng if noise else None)
        off = rng.normal(0.0, 0.03, 2)  # the belief: a few cm off, as after a scan with drift
        believed = np.asarray(o["centre"], float) + [off[0], off[1], 0.0]
        try:
            est, seen = locate_in_view(view, o["category"], o["colour"], believed, o["size"],
                                       float(o["T_map_obj"][2, 3]), SPREAD)
        except LookError:
            continue
        found += 1
        errors.append(float(np.hypot(*(est.T_map_obj[:2, 3] - o["T_map_obj"][:2, 3]))))
        assert seen["pixels"] > 0
    errors = np.array(errors)
    # most objects are found, and found where they are: far nearer than the belief was
    assert found >= 0.8 * len(objs), (found, len(objs))
    assert np.median(errors) < 0.01, errors
    assert np.mean(errors < 0.02) >= 0.8, errors


def test_locate_in_view_says_when_nothing_is_there(room_sim):
    sim = room_sim("three_tables", seed=3, width=160, height=120)
    o = next(o for o in sim.ground_truth_objects() if o["table"])
    t = next(t for t in sim.ground_truth_tables() if t["name"] == o["table"])
    # the camera looks at the bare floor, halfway between two tables
    t2 = next(x for x in sim.ground_truth_tables() if x["name"] != t["name"])
    empty = np.r_[(np.asarray(t["centre"]) + np.asarray(t2["centre"])) / 2, 0.0]
    view = _view(sim, look_at(empty + [0.0, -0.3, 0.4], empty))
    assert (view.depth > 0).mean() > 0.5
    with pytest.raises(LookError, match="nothing stands within"):
        locate_in_view(view, o["category"], o["colour"], empty, o["size"], float(t["height"]), SPREAD)
    blank = RGBDView(view.rgb, np.zeros_like(view.depth), view.T_map_cam, view.intrinsics)
    with pytest.raises(LookError, match="depth is empty"):
        locate_in_view(blank, o["category"], o["colour"], empty, o["size"], float(t["height"]), SPREAD)
