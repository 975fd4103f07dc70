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


# ---- objects the wrist camera returns no depth on: the glass bottle ------------------------------
def _clear(sim, names) -> None:
    """Put objects on the floor far from the tables (out of every look's search radius)."""
    for k, n in enumerate(names):
        T = np.eye(4)
        T[:3, 3] = [0.3 * k, 0.0, 0.0]
        sim.teleport_object(n, T)


def _belief_off(o, rng, dist_m: float = 0.03) -> np.ndarray:
    a = rng.uniform(0.0, 2 * math.pi)
    return np.asarray(o["centre"], float) + [dist_m * math.cos(a), dist_m * math.sin(a), 0.0]


def _bottle_depth_fraction(sim, view) -> float:
    """Of the bottle's pixels (ground-truth segmentation), the fraction the noisy depth kept."""
    from tamma_lerobot.sim.tamma_room.sensor_noise import material_mask

    m = material_mask(sim, view.T_map_cam, ["bottle"])
    assert m.sum() > 300  # it is in view, and large
    return float((view.depth[m] > 0).mean())


def test_locate_in_view_completes_a_glass_bottle_the_wrist_camera_returns_no_depth_on(room_sim):
    sim = room_sim("three_tables", seed=3, width=160, height=120)
    tables = {t["name"]: t for t in sim.ground_truth_tables()}
    _clear(sim, ["toy_car", "duck"])  # the bottle's neighbours: here it stands alone within the radius
    o = next(o for o in sim.ground_truth_objects() if o["name"] == "bottle")
    assert o["category"] == "bottle" and o["colour"] == "green"
    base, z = _base_beside(o, tables), float(o["T_map_obj"][2, 3])
    rng = np.random.default_rng(11)
    for T in [look_poses(o["centre"], base)[i] for i in (0, 4, 13)]:
        view = _view(sim, T, rng)
        assert _bottle_depth_fraction(sim, view) < 0.1  # clear glass: a D435 returns almost nothing
        # the scan's segmenter finds the hole with nothing of depth beside it (it once looked for holes
        # only next to a measured object)
        from tamma_lerobot.perception.segmentation.classical import ClassicalSegmenter

        assert any(m.meta.get("depth_hole") for m in ClassicalSegmenter().segment(view).masks)
        believed = _belief_off(o, rng)
        before = view.depth.copy()
        est, seen = locate_in_view(view, "bottle", "green", believed, o["size"], z, SPREAD)
        err = float(np.hypot(*(est.T_map_obj[:2, 3] - o["T_map_obj"][:2, 3])))
        assert err < 0.015, (err, seen)
        assert seen["completed"] and seen["filled_px"] > 300 and seen["colour_match"], seen
        assert np.array_equal(view.depth, before)  # the caller's view keeps its measured depth
        # the same view without the completion: nothing with depth stands there
        with pytest.raises(LookError, match="nothing stands within"):
            locate_in_view(view, "bottle", "green", believed, o["size"], z, SPREAD, complete_holes=False)


def test_the_bottles_completed_hole_wins_over_a_neighbour_of_another_colour(room_sim):
    sim = room_sim("three_tables", seed=3, width=160, height=120)
    tables = {t["name"]: t for t in sim.ground_truth_tables()}
    gt = {o["name"]: o for o in sim.ground_truth_objects()}
    o, car = gt["bottle"], gt["toy_car"]  # the red toy car stands 14 cm from the bottle
    assert np.hypot(*(np.asarray(o["centre"][:2]) - car["centre"][:2])) < SPREAD + 0.05
    base, z = _base_beside(o, tables), float(o["T_map_obj"][2, 3])
    rng = np.random.default_rng(5)
    view = _view(sim, look_poses(o["centre"], base)[0], rng)
    believed = _belief_off(o, rng)
    est, seen = locate_in_view(view, "bottle", "green", believed, o["size"], z, SPREAD)
    assert seen["completed"] and seen["colour_match"], seen
    assert np.hypot(*(est.T_map_obj[:2, 3] - o["T_map_obj"][:2, 3])) < 0.015
    # without the completion the only thing with depth there is the red car, which is no green bottle:
    # the look finds nothing rather than move the belief onto the car
    with pytest.raises(LookError, match="nothing of the green bottle's colour .* only red") as err:
        locate_in_view(view, "bottle", "green", believed, o["size"], z, SPREAD, complete_holes=False)
    assert "\n" not in str(err.value)


def test_a_sponge_seen_from_above_is_its_scourer_and_a_neighbour_of_another_colour_is_not_it(room_sim):
    """A look from above sees a sponge's green scourer: the sponge, whatever its body's colour. A
    region of another object's colour is never taken for the object (the held-out stack room 10107:
    a purple cube's look moved the belief 21 mm onto a green neighbour)."""
    from tamma_lerobot.perception.segmentation.classical import top_colours

    assert top_colours("sponge") == {"green"} and top_colours("toy") == {"white"} and top_colours("cube") == set()
    sim = room_sim("three_tables", seed=3, width=160, height=120)
    tables = {t["name"]: t for t in sim.ground_truth_tables()}
    gt = {o["name"]: o for o in sim.ground_truth_objects()}
    o = gt["sponge"]
    base, z = _base_beside(o, tables), float(o["T_map_obj"][2, 3])
    rng = np.random.default_rng(3)
    top = look_at(np.asarray(o["centre"], float) + [0.0, 0.0, 0.40], np.asarray(o["centre"], float))
    view = _view(sim, top, rng)
    believed = _belief_off(o, rng, 0.02)
    for colour in ("yellow", "pink"):  # its own colour, and one it does not have: the scourer is a sponge's
        est, seen = locate_in_view(view, "sponge", colour, believed, o["size"], z, SPREAD)
        assert seen["colour_seen"] == "green" and seen["colour_match"], seen
        assert np.hypot(*(est.T_map_obj[:2, 3] - o["T_map_obj"][:2, 3])) < 0.015
    with pytest.raises(LookError, match=r"pink cube.s colour .* only .*green"):  # a pink cube there: another object
        locate_in_view(view, "cube", "pink", believed, o["size"], z, SPREAD)


def test_a_flat_neighbour_of_the_object_s_colour_nearer_the_belief_is_not_taken_for_it(room_sim):
    """Dev tidy-up room 508: the belief of a yellow cube lay 90 mm off, nearer a yellow plate's
    centroid than the cube's; the cube template fitted to the plate scored 0.00, the look kept the
    belief and both grasps closed on nothing. A region too low (or too long) to be the object ranks
    after those that can be it. Here the room's white plate is painted the red cube's colour and put
    beside it, the belief 9 cm from the cube toward the plate."""
    from tamma_lerobot.objects.shapes import COLOURS

    sim = room_sim("three_tables", seed=3, width=160, height=120)
    tables = {t["name"]: t for t in sim.ground_truth_tables()}
    gt = {o["name"]: o for o in sim.ground_truth_objects()}
    cube = gt["red_cube"]
    _clear(sim, [n for n, o in gt.items() if o["table"] == cube["table"] and n not in ("red_cube", "plate")])
    base = _base_beside(cube, tables)
    d = np.array([-math.sin(base[2]), math.cos(base[2])])  # across the camera's line of sight
    c = np.asarray(cube["T_map_obj"], float)[:3, 3]
    T_plate = np.asarray(gt["plate"]["T_map_obj"], float).copy()
    T_plate[:2, 3] = c[:2] + 0.16 * d  # rims 2.5 cm apart
    sim.teleport_object("plate", T_plate)
    saved = sim.model.geom_rgba.copy()
    try:
        for g, owner in enumerate(sim._geom_owner):
            if owner == "plate":
                sim.model.geom_rgba[g][:3] = COLOURS["red"]
        believed = np.asarray(cube["centre"], float) + [*(0.09 * d), 0.0]
        view = _view(sim, look_poses(believed, base)[0], np.random.default_rng(5))
        est, seen = locate_in_view(view, "cube", "red", believed, cube["size"], float(cube["T_map_obj"][2, 3]), SPREAD)
    finally:
        sim.model.geom_rgba[:] = saved
    assert seen["n_regions"] >= 2 and seen["colour_seen"] == "red", seen
    assert est.score >= 0.6 and np.hypot(*(est.T_map_obj[:2, 3] - c[:2])) < 0.01, (est.score, est.T_map_obj[:3, 3], c)


def test_a_hole_the_bottle_cannot_explain_or_an_empty_table_is_no_bottle(room_sim):
    import cv2

    sim = room_sim("three_tables", seed=3, width=160, height=120)
    tables = {t["name"]: t for t in sim.ground_truth_tables()}
    o = next(o for o in sim.ground_truth_objects() if o["name"] == "bottle")
    _clear(sim, ["toy_car", "duck", "bottle"])  # the table where the bottle stood is bare
    base, z = _base_beside(o, tables), float(o["T_map_obj"][2, 3])
    rng = np.random.default_rng(7)
    view = _view(sim, look_poses(o["centre"], base)[0], rng)
    believed = _belief_off(o, rng)
    with pytest.raises(LookError, match="nothing stands within .* no depth hole stands there") as err:
        locate_in_view(view, "bottle", "green", believed, o["size"], z, SPREAD)
    assert "\n" not in str(err.value)
    # a hole of a low wide box (18 x 4 x 4 cm, glass) standing where the bottle was: not a bottle's shape
    Tinv, K = np.linalg.inv(view.T_map_cam), view.intrinsics
    c = np.asarray(o["centre"], float)
    corners = np.array([[c[0] + sx * 0.09, c[1] + sy * 0.02, z + h] for sx in (-1, 1) for sy in (-1, 1)
                        for h in (0.0, 0.04)])
    pc = corners @ Tinv[:3, :3].T + Tinv[:3, 3]
    uv = np.stack([K.fx * pc[:, 0] / pc[:, 2] + K.cx, K.fy * pc[:, 1] / pc[:, 2] + K.cy], 1)
    hole = np.zeros(view.depth.shape, np.uint8)
    cv2.fillConvexPoly(hole, cv2.convexHull(np.round(uv).astype(np.int32)), 1)
    depth = view.depth.copy()
    depth[hole.astype(bool)] = 0.0
    boxed = RGBDView(view.rgb, depth, view.T_map_cam, view.intrinsics)
    with pytest.raises(LookError, match=r"explains no depth hole there: silhouette IoU 0\.\d+ < 0\.6") as err:
        locate_in_view(boxed, "bottle", "green", believed, o["size"], z, SPREAD)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("name, purpose, hides", [("bottle", "pour", True), ("sponge", "place", False),
                                                  ("red_cube", "place", False)])
def test_a_held_object_in_front_of_the_wrist_camera_is_known_from_its_grasp(room_sim, name, purpose, hides):
    """``held_in_view`` from the grasp alone: a bottle held level by its body stands in front of the lens
    (a look while pouring could see nothing: the runner skips it), a sponge or a cube held for a place
    does not. Checked against the simulator: with the object put in the hand at that grasp, the wrist
    render's centre pixel (where a look aims) is the object exactly when ``held_in_view`` says so."""
    from tamma_lerobot.robots.mobile_panda.wrist_camera import held_in_view
    from tamma_lerobot.skills.grasping import grasp_candidates

    sim = room_sim("three_tables", seed=3, width=160, height=120)
    o = next(o for o in sim.ground_truth_objects() if o["name"] == name)
    spec = sim.object_specs[name]
    grasps = grasp_candidates(o, spec, purpose)
    assert grasps
    T0 = o["T_map_obj"].copy()
    try:
        for g in grasps[:4]:
            T_tcp_obj = np.linalg.inv(g.T_obj_tcp)
            frac, centre = held_in_view(T_tcp_obj, o["size"], spec.params.get("bbox_centre_x", 0.0))
            assert centre is hides, (g.name, frac)
            sim.teleport_object(name, sim.T_map_tcp() @ T_tcp_obj)
            seg = sim.segmentation()
            lab = seg["labels"][60, 80]  # the principal point of the 160x120 wrist camera, to the pixel
            assert (seg["label_names"][lab] == name) is hides, (g.name, seg["label_names"][lab], frac)
    finally:
        sim.teleport_object(name, T0)


@pytest.mark.parametrize("seed", [0, 5, 6])
def test_an_opaque_bottle_seen_as_neck_and_body_is_found_whole(seed):
    """Dev rooms of the train family (three tables): a plastic bottle's neck and body are two image
    regions where its shoulder's depth breaks, and the neck's centroid often lies nearer the belief.
    The neck alone (60-70 px) put the look 30 mm off (half the looks at these bottles, and dev pour
    rooms 400 and 401 slipped after it); the regions that keep the object's size are one object."""
    from tamma_lerobot.sim.tamma_room import TammaRoomSim

    sim = TammaRoomSim("tables_3", seed=seed, width=160, height=120, objects="families", split="train")
    try:
        tables = {t["name"]: t for t in sim.ground_truth_tables()}
        o = next(o for o in sim.ground_truth_objects() if o["category"] == "bottle" and o["table"] in tables
                 and sim.object_specs[o["name"]].params.get("material") == "plastic")
        base = _base_beside(o, tables)
        rng = np.random.default_rng(seed)
        errors = []
        for T in look_poses(o["centre"], base)[:3]:
            view = _view(sim, T, rng)
            est, seen = locate_in_view(view, "bottle", o["colour"], _belief_off(o, rng, 0.02), o["size"],
                                       float(o["T_map_obj"][2, 3]), SPREAD)
            errors.append(float(np.hypot(*(est.T_map_obj[:2, 3] - o["T_map_obj"][:2, 3]))))
            assert not seen["completed"] and seen["pixels"] > 500, seen
    finally:
        sim.close()
    assert max(errors) < 0.005, errors


@pytest.mark.mujoco
@pytest.mark.timeout(900)
def test_a_pour_under_base_drift_puts_the_bottle_down_to_see_the_cup(tmp_path):
    """Dev pour room 403 (train family, three tables) with the benchmark's pose errors: the held
    bottle hides the wrist camera, so the cup was poured into where the drifted scan put it (beside
    it: all 300 ml stayed in the bottle). Now the bottle is put down on the cup's table, the cup is
    looked at with the hand free (its belief moves by the drift, tens of mm) and the bottle is picked
    again."""
    from helpers import run_policy_episode

    from tamma_lerobot.envs.tamma_room import TammaRoomEnv
    from tamma_lerobot.policies.tamma.configuration_tamma import TammaConfig

    env = TammaRoomEnv(task="pour", layout="tables_3", width=160, height=120, scan_width=320, scan_height=240,
                       scan_views=12, room_views=0, objects="families", object_split="train", rig="setdown_403",
                       noise=True, pose_error=True, episode_length=3000)
    try:
        obs, info = env.reset(seed=403)
        cfg = TammaConfig(rig="setdown_403", templates="family", refine_iters=5, imagine=False,
                          cache_dir=str(tmp_path / "cache"))
        link, reports = run_policy_episode(env, obs, cfg, info["instruction"])
    finally:
        env.close()
    assert link.error is None, link.error
    looks = reports[-1]["looks"]
    cup = reports[-1]["task"]["target"]
    seen = [x for x in looks if x["object"] == cup and "put down" in x["why"]]
    assert seen and seen[0]["found"] and seen[0]["moved_mm"] > 10.0, looks
    # the bottle was picked again after the look: a second grasp look at it
    assert sum(x["why"] == "grasp" and x["object"] == reports[-1]["task"]["object"] for x in looks) == 2, looks


@pytest.mark.mujoco
def test_a_look_at_a_toy_is_taken_whatever_its_stand_in_fits():
    """A toy's pose template is a stand-in (a box of the kinds' mean extents: ``templates.GENERIC``),
    so its fit scores low on a toy that is found. Dev room 3's red toy car scores below the look's
    0.6, yet the fit places it within 12 mm where the belief was 30 mm off: the look now moves the
    belief (under base drift a kept belief closed the gripper on nothing: dev tidy-up 504)."""
    from tamma_lerobot.objects import categories
    from tamma_lerobot.policies.tamma.world import LOCATED_SPREAD_M, PerceivedWorld, WorldModel
    from tamma_lerobot.sim.tamma_room import TammaRoomSim

    categories.use_templates("family")
    sim = TammaRoomSim("tables_3", seed=3, width=320, height=240, objects="families", split="train")
    try:
        tables = {t["name"]: t for t in sim.ground_truth_tables()}
        o = next(o for o in sim.ground_truth_objects() if o["name"] == "red_car")
        view = _view(sim, look_poses(o["centre"], _base_beside(o, tables))[0], np.random.default_rng(3))
        T = np.array(o["T_map_obj"], float)
        T[0, 3] += 0.03
        belief = {"name": "red_car#1", "category": "toy", "colour": "red", "size": tuple(o["size"]),
                  "T_map_obj": T, "centre": np.asarray(o["centre"], float) + [0.03, 0.0, 0.0], "table": o["table"]}
        world = PerceivedWorld(WorldModel(objects={"red_car#1": belief}), robot=None, look_radius_m=SPREAD)
        assert world.position_spread_m("red_car#1") == SPREAD  # from the scan alone
        out = world.look("red_car#1", view)
        assert out["score"] < 0.6 and out["found"], out
        assert world.position_spread_m("red_car#1") == LOCATED_SPREAD_M  # found where it is
        moved = world.model.objects["red_car#1"]["centre"]
        assert np.hypot(*(np.asarray(moved[:2]) - np.asarray(o["centre"][:2]))) < 0.012, (moved, o["centre"])
    finally:
        sim.close()
        categories.use_templates("catalogue")


@pytest.mark.mujoco
def test_a_look_s_shift_moves_the_scan_placed_neighbours_on_its_table():
    """The scan's beliefs of one table are off together (the localisation error between the scan and
    now: dev tidy-up room 509, (-11, 37), (-11, 37) and (-14, 43) mm). A look at the blue cube moves
    it and, by the same shift, the objects of its table within ``NEIGHBOUR_SHIFT_M``, where they are;
    not one farther, one a look has found, nor one on another table."""
    from tamma_lerobot.objects import categories
    from tamma_lerobot.policies.tamma.world import NEIGHBOUR_SHIFT_M, PerceivedWorld, WorldModel
    from tamma_lerobot.sim.tamma_room import TammaRoomSim

    categories.use_templates("family")
    sim = TammaRoomSim("tables_3", seed=3, width=320, height=240, objects="families", split="train")
    try:
        tables = {t["name"]: t for t in sim.ground_truth_tables()}
        gt = {o["name"]: o for o in sim.ground_truth_objects()}
        off = np.array([0.03, -0.02])
        beliefs = {}
        for k, (n, o) in enumerate(gt.items()):
            T = np.array(o["T_map_obj"], float)
            T[:2, 3] += off
            beliefs[f"{n}#{k}"] = {"name": f"{n}#{k}", "category": o["category"], "colour": o["colour"],
                                   "size": tuple(o["size"]), "T_map_obj": T, "table": o["table"],
                                   "centre": np.asarray(o["centre"], float) + [*off, 0.0]}
        world = PerceivedWorld(WorldModel(objects=beliefs), robot=None, look_radius_m=SPREAD)
        key = {b.split("#")[0]: b for b in beliefs}
        world._located_odo_m[key["red_car"]] = 0.0  # found by an earlier look: stays
        cube = gt["blue_cube"]
        view = _view(sim, look_poses(cube["centre"], _base_beside(cube, tables))[0], np.random.default_rng(3))
        out = world.look(key["blue_cube"], view)
        assert out["found"], out
        dist = {n: float(np.hypot(*(np.asarray(o["centre"][:2]) - np.asarray(cube["centre"][:2])))) for n, o in gt.items()}
        near = {n for n, o in gt.items() if o["table"] == cube["table"] and 0 < dist[n] <= NEIGHBOUR_SHIFT_M - 0.05}
        assert near - {"red_car"} and any(o["table"] != cube["table"] for o in gt.values())
        assert set(out["neighbours_moved"]) >= {key[n] for n in near - {"red_car"}}, out
        for n, o in gt.items():
            err = float(np.hypot(*(world.model.objects[key[n]]["T_map_obj"][:2, 3] - o["T_map_obj"][:2, 3])))
            if n == "blue_cube" or key[n] in out["neighbours_moved"]:
                assert err < 0.01, (n, err)  # where they are
                assert o["table"] == cube["table"] and dist[n] <= NEIGHBOUR_SHIFT_M
            else:
                assert err == pytest.approx(float(np.hypot(*off))), n  # as the scan put it
        assert world.position_spread_m(key["yellow_plate"]) == SPREAD  # moved along, still the scan's spread
    finally:
        sim.close()
        categories.use_templates("catalogue")


def test_a_located_position_goes_stale_as_the_base_drives():
    """A look leaves an object within ``LOCATED_SPREAD_M`` of its belief while the base stands; the
    base's error then changes as it drives (dev tidy-up room 505: a cube found by a look was 94 mm
    off after a 3 m drive with a turn), so the spread grows back toward the scan's, by the distance
    driven (a round trip counts both ways), never past it."""
    from tamma_lerobot.policies.tamma.world import LOCATED_SPREAD_M, PerceivedWorld, WorldModel
    from tamma_lerobot.robots.mobile_panda.geometry import BASE_DRIFT_DECORRELATION_M

    class Base:
        pose = (0.0, 0.0, 0.0)

        def base_pose(self):
            return self.pose

    robot = Base()
    T = np.eye(4)
    world = PerceivedWorld(WorldModel(objects={"cube#0": {"name": "cube#0", "category": "cube", "size": (0.05,) * 3,
                                                          "T_map_obj": T, "centre": np.array([0.0, 0.0, 0.025]),
                                                          "table": "t"}}), robot, look_radius_m=SPREAD)
    assert world.position_spread_m("cube#0") == SPREAD  # from the scan
    world._located_odo_m["cube#0"] = world.odometer_m()  # as a look does
    assert world.position_spread_m("cube#0") == pytest.approx(LOCATED_SPREAD_M)
    for x in (0.5, 1.0, 1.5):  # drive 1.5 m out ...
        robot.pose = (x, 0.0, 0.0)
        world.objects()
    robot.pose = (1.5, 0.0, math.pi)  # ... turn round ...
    world.objects()
    for x in (1.0, 0.0):  # ... and back to where the look was taken
        robot.pose = (x, 0.0, math.pi)
        world.objects()
    ds = 3.0 + 0.3 * math.pi
    assert world.odometer_m() == pytest.approx(ds)
    want = math.hypot(LOCATED_SPREAD_M, SPREAD * math.sqrt(1 - math.exp(-ds / BASE_DRIFT_DECORRELATION_M)))
    assert world.position_spread_m("cube#0") == pytest.approx(want) and LOCATED_SPREAD_M < want < SPREAD
    for x in range(2, 40):  # far enough and it is the scan's again
        robot.pose = (float(x), 0.0, math.pi)
        world.objects()
    assert world.position_spread_m("cube#0") == pytest.approx(SPREAD, rel=1e-3)
