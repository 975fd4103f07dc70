"""Category templates, depth-only pose + size (plane, DBSCAN, multi-start ICP with scale), table-top
segmentation, on analytic partial views and on simulator renders with D435-like noise.

Ground truth places the camera and scores; the estimator never sees it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tamma_lerobot.geometry.pointcloud import PinholeIntrinsics
from tamma_lerobot.perception.pose import (
    PoseError,
    estimate_pose,
    fit_support_plane,
    plane_frame,
    segment_tabletop,
)
from tamma_lerobot.perception.templates import CATEGORIES, SYMMETRY, Symmetry, TemplateError, get_template


def _rz(t):
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# ---- templates ------------------------------------------------------------------------------
def test_templates_cover_the_categories_with_outward_normals():
    assert set(CATEGORIES) == {
        "cup",
        "mug",
        "bottle",
        "plate",
        "bowl",
        "basket",
        "pot",
        "cube",
        "sponge",
        "toy",
    }
    for cat in CATEGORIES:
        t = get_template(cat)
        assert len(t.points) >= 1000 and t.points.shape == t.normals.shape
        np.testing.assert_allclose(np.linalg.norm(t.normals, axis=1), 1.0, atol=1e-6)
        assert min(t.size) > 0.01 and abs(t.points[:, 2].min()) < 1e-6  # origin at the bottom
        # outward normals: a step out leaves the solid, a step in enters it
        assert t.contains(t.points + 0.0015 * t.normals, 0).mean() < 0.03, cat
        assert t.contains(t.points - 0.0015 * t.normals, 0).mean() > 0.9, cat
    mug = get_template("mug")
    assert mug.points[:, 0].max() > 0.06 > -mug.points[:, 0].min()  # the handle is on +x
    assert mug.bbox_centre[0] > 0.01
    with pytest.raises(TemplateError, match="unknown category"):
        get_template("teapot")


def test_symmetry_declarations_and_yaw_error():
    for c in ("cup", "bottle", "plate", "bowl"):
        assert SYMMETRY[c].kind == "continuous"
    assert SYMMETRY["cube"] == Symmetry("discrete", 4) and SYMMETRY["mug"].kind == "none"
    for c in ("pot", "basket", "sponge"):
        assert SYMMETRY[c] == Symmetry("discrete", 2)
    cube, mug, cup = SYMMETRY["cube"], SYMMETRY["mug"], SYMMETRY["cup"]
    assert cube.yaw_error(0.1, 0.1 + math.pi / 2) == pytest.approx(0.0, abs=1e-9)
    assert cube.yaw_error(0.0, math.radians(50)) == pytest.approx(math.radians(40))
    assert mug.yaw_error(0.0, math.pi) == pytest.approx(math.pi)
    assert SYMMETRY["pot"].yaw_error(0.2, 0.2 + math.pi) == pytest.approx(0.0, abs=1e-9)
    assert cup.yaw_error(0.0, 2.0) == 0.0
    assert -math.pi / 4 <= cube.canonical_yaw(2.0) < math.pi / 4
    with pytest.raises(TemplateError):
        Symmetry("discrete", 1)


# ---- analytic partial views -----------------------------------------------------------------
def _partial_view(cat, yaw, scale, cam_az, rng, noise_m=0.001, table_z=0.75):
    """A template (dense sampling, unlike the estimator's) at a known pose and scale on a table, the
    points visible from a camera 0.45 m away and 0.35 m up (Open3D hidden_point_removal), 1 mm noise,
    plus table points around it."""
    import open3d as o3d

    tpl = get_template(cat, 0.0015, 30000)
    S = np.array([scale[0], scale[0], scale[1]])
    T = np.eye(4)
    T[:3, :3] = _rz(yaw)
    T[:3, 3] = [0.3, 1.2, table_z]
    P = (tpl.points * S) @ T[:3, :3].T + T[:3, 3]
    cam = T[:3, 3] + np.array([0.45 * math.cos(cam_az), 0.45 * math.sin(cam_az), 0.35])
    _, idx = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P)).hidden_point_removal(cam, 100.0)
    V = P[np.asarray(idx)] + rng.normal(0, noise_m, (len(idx), 3))
    g = rng.uniform(-0.25, 0.25, (30000, 2))
    g = g[np.linalg.norm(g, axis=1) > tpl.radius_xy * scale[0] + 0.005]
    tab = np.c_[g + T[:2, 3], np.full(len(g), table_z) + rng.normal(0, noise_m, len(g))]
    centre = T[:3, :3] @ (np.asarray(tpl.bbox_centre) * S) + T[:3, 3]
    return np.r_[V, tab], cam, T, centre, np.asarray(tpl.size) * S


@pytest.mark.parametrize(
    "cat, yaw, scale, az_rel",
    [
        ("cube", 0.4, (1.06, 1.04), 2.0),
        ("cup", 0.0, (0.95, 1.05), 1.0),
        ("mug", -2.2, (1.02, 0.98), math.pi / 2),  # camera looks at the handle side on
        ("sponge", 1.1, (0.95, 1.1), 0.5),
    ],
)
def test_icp_recovers_a_known_pose_and_scale(cat, yaw, scale, az_rel):
    rng = np.random.default_rng(7)
    pts, cam, T, centre, size = _partial_view(cat, yaw, scale, yaw + az_rel, rng)
    est = estimate_pose(pts, cat, viewpoint=cam)
    assert np.linalg.norm(est.centre - centre) < 0.004
    assert math.degrees(math.acos(min(1.0, est.up @ T[:3, 2]))) < 0.5
    sym = est.symmetry
    Tg = plane_frame(est.plane, est.T_map_obj[:3, 3])
    xg = Tg[:3, :3].T @ T[:3, 0]
    if sym.kind != "continuous":
        assert math.degrees(sym.yaw_error(est.yaw, math.atan2(xg[1], xg[0]))) < 4.0
    assert np.abs(np.asarray(est.size) - size).max() < 0.008  # estimated, not the template's
    assert est.score > 0.9 and est.rmse < 0.004
    assert abs(est.T_map_obj[2, 3] - T[2, 3]) < 0.002  # the bottom stands on the plane


def test_a_toy_takes_its_seen_height_not_the_stand_in_template_s():
    """The toy template is a stand-in (a box of the kinds' mean extents, 10 cm tall): a low toy car
    fitted to it came out 8.9 cm tall for 5.5 cm (dev tidy-up room 504), and the car's template,
    scaled by all three extents, too wide for the hand. Its height is the seen top above the support."""
    rng = np.random.default_rng(11)
    pts, cam, T, _, size = _partial_view("toy", 0.3, (1.1, 0.58), 1.2, rng)  # 9.6 x 6.0 x 5.3 cm
    assert size[2] == pytest.approx(0.053, abs=0.003)
    est = estimate_pose(pts, "toy", viewpoint=cam)
    assert abs(est.size[2] - size[2]) < 0.004, (est.size, size)
    assert est.scale[2] == pytest.approx(est.size[2] / get_template("toy").size[2])
    assert np.abs(np.asarray(est.size[:2]) - size[:2]).max() < 0.01
    # a category whose template is its own shape keeps the fitted height
    cube = estimate_pose(_partial_view("cube", 0.4, (1.0, 1.0), 2.4, rng)[0], "cube", viewpoint=cam)
    assert cube.size[2] == pytest.approx(cube.scale[2] * get_template("cube").size[2])


def test_table_normal_and_plane_options():
    rng = np.random.default_rng(3)
    pts, cam, _, centre, _ = _partial_view("cube", 0.3, (1.0, 1.0), 1.5, rng)
    a = estimate_pose(pts, "cube", viewpoint=cam, plane=(0.0, 0.0, 2.0, -1.5))  # normalised, up
    assert np.linalg.norm(a.centre - centre) < 0.004
    obj_only = pts[pts[:, 2] > 0.752]
    b = estimate_pose(obj_only, "cube", viewpoint=cam, table_normal=(0, 0, -1))
    assert np.linalg.norm(b.centre[:2] - centre[:2]) < 0.005


def test_pose_input_errors():
    rng = np.random.default_rng(0)
    with pytest.raises(PoseError, match="category missing"):
        estimate_pose(np.zeros((100, 3)))
    with pytest.raises(ValueError, match="unknown category"):
        estimate_pose(np.zeros((100, 3)), "teapot")
    with pytest.raises(PoseError, match="empty crop"):
        estimate_pose(np.zeros((0, 3)), "cup")
    with pytest.raises(PoseError, match="empty crop"):
        estimate_pose(np.full((50, 3), np.nan), "cup")
    with pytest.raises(PoseError, match=r"\(N, 3\)"):
        estimate_pose(np.zeros((10, 2)), "cup")
    with pytest.raises(PoseError, match="too few points"):
        estimate_pose(rng.random((10, 3)), "cup")
    wall = np.c_[rng.uniform(0, 1, 3000), np.zeros(3000), rng.uniform(0, 1, 3000)]  # vertical only
    with pytest.raises(PoseError, match="no support plane"):
        estimate_pose(wall, "cup")
    flat = np.c_[rng.uniform(0, 1, 3000), rng.uniform(0, 1, 3000), np.zeros(3000)]
    with pytest.raises(PoseError, match="too few points above the support plane"):
        estimate_pose(flat, "cup")
    with pytest.raises(PoseError, match="plane"):
        estimate_pose(flat, "cup", plane=(0, 0, 0, 1))
    with pytest.raises(PoseError, match="no support plane"):
        fit_support_plane(wall)
    intr = PinholeIntrinsics(100, 100, 40, 30, 80, 60)
    d = np.full((60, 80), 0.8, np.float32)
    with pytest.raises(PoseError, match="nothing to estimate"):
        estimate_pose(category="cup")
    with pytest.raises(PoseError, match="all zero"):
        estimate_pose(category="cup", depth=np.zeros_like(d), intrinsics=intr, T_map_cam=np.eye(4))
    with pytest.raises(PoseError, match="intrinsics missing"):
        estimate_pose(category="cup", depth=d, T_map_cam=np.eye(4))
    with pytest.raises(PoseError, match="shape"):
        estimate_pose(category="cup", depth=d[:10], intrinsics=intr, T_map_cam=np.eye(4))
    with pytest.raises(PoseError, match="T_map_cam"):
        estimate_pose(category="cup", depth=d, intrinsics=intr)
    with pytest.raises(PoseError, match="mask has shape"):
        estimate_pose(
            category="cup", depth=d, intrinsics=intr, T_map_cam=np.eye(4), mask=np.ones((5, 5), bool)
        )
    m = np.zeros(d.shape, bool)
    m[10:20, 10:20] = True
    dd = d.copy()
    dd[m] = 0
    with pytest.raises(PoseError, match="empty crop"):
        estimate_pose(category="cup", depth=dd, intrinsics=intr, T_map_cam=np.eye(4), mask=m)


# ---- simulator renders ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def room():
    from tamma_lerobot.sim.tamma_room import TammaRoomSim

    sim = TammaRoomSim("three_tables", seed=0, width=640, height=480)
    yield (
        sim,
        {o["name"]: o for o in sim.ground_truth_objects()},
        {t["name"]: t for t in sim.ground_truth_tables()},
    )
    sim.close()


def _noisy_view(room, name, az=0.0, transparent=()):
    from tamma_lerobot.sim.tamma_room.sensor_noise import noisy_depth, wrist_like_view

    sim, gt, _ = room
    f = wrist_like_view(sim, name, azimuth_offset_rad=az, ground_truth=gt)
    d = noisy_depth(sim, f, np.random.default_rng(5), transparent=transparent)
    return f, d, PinholeIntrinsics.from_dict(f["intrinsics"])


def _errors(est, o):
    T = o["T_map_obj"]
    Tg = plane_frame(est.plane, est.T_map_obj[:3, 3])
    xg = Tg[:3, :3].T @ T[:3, 0]
    return (
        float(np.linalg.norm(est.centre - o["centre"])),
        math.degrees(math.acos(min(1.0, float(est.up @ T[:3, 2])))),
        math.degrees(est.symmetry.yaw_error(est.yaw, math.atan2(xg[1], xg[0]))),
    )


def _az_side_on(room, name):
    """Azimuth offset (for wrist_like_view) that puts the camera 90 deg from the mug's handle."""
    _, gt, tabs = room
    o = gt[name]
    c, tc = np.asarray(o["centre"]), np.asarray(tabs[o["table"]]["centre"])
    base = math.atan2(*(c[:2] - tc)[::-1])
    handle = math.atan2(o["T_map_obj"][1, 0], o["T_map_obj"][0, 0])
    return math.remainder(handle + math.pi / 2 - base, 2 * math.pi)


def test_segment_tabletop_finds_the_table_and_its_objects(room):
    _, gt, tabs = room
    f, d, intr = _noisy_view(room, "red_cup")
    scene = segment_tabletop(d, intr, f["T_map_cam"])
    table = tabs[gt["red_cup"]["table"]]
    assert scene.plane[2] > 0.999 and abs(-scene.plane[3] - table["height"]) < 0.004
    for name in ("red_cup", "bowl"):  # both stand in this view
        cl = scene.nearest(gt[name]["centre"])
        assert np.linalg.norm(cl.centroid[:2] - gt[name]["centre"][:2]) < 0.04, name
        assert cl.mask.shape == d.shape and cl.n_pixels > 500
    assert scene.table_mask.sum() > 50000
    # standalone: no mask, the cluster nearest the image centre (the camera aims at the cup)
    est = estimate_pose(depth=d, intrinsics=intr, T_map_cam=f["T_map_cam"], category="cup")
    assert np.linalg.norm(est.centre - gt["red_cup"]["centre"]) < 0.015


@pytest.mark.parametrize("name, centre_tol", [("red_cube", 0.01), ("red_cup", 0.015), ("white_mug", 0.015)])
def test_pose_on_simulator_renders(room, name, centre_tol):
    _, gt, _ = room
    o = gt[name]
    az = _az_side_on(room, name) if o["category"] == "mug" else 0.0
    f, d, intr = _noisy_view(room, name, az)
    scene = segment_tabletop(d, intr, f["T_map_cam"])
    cl = scene.nearest(o["centre"])  # association only
    est = estimate_pose(
        depth=d,
        intrinsics=intr,
        T_map_cam=f["T_map_cam"],
        mask=cl.mask,
        plane=scene.plane,
        category=o["category"],
    )
    centre, up, yaw = _errors(est, o)
    assert centre < centre_tol, centre
    assert up < 3.0
    if o["category"] == "mug":
        assert yaw < 15.0, yaw  # handle in view: no ambiguity
    if o["category"] == "cube":
        assert yaw < 5.0, yaw
        assert np.abs(np.asarray(est.size) - o["size"]).max() < 0.006  # 5 cm cube vs the 4.75 cm template
    assert np.abs(np.asarray(est.size) - o["size"]).max() < 0.012


def test_glass_bottle_pose_needs_completion(room):
    from tamma_lerobot.perception.depth_completion import ShapePriorCompleter, flood_fill_mask

    _, gt, _ = room
    o = gt["bottle"]
    f, d, intr = _noisy_view(room, "bottle", transparent=("bottle",))
    T = f["T_map_cam"]
    scene = segment_tabletop(d, intr, T)
    near = [c for c in scene.clusters if np.linalg.norm(c.centroid[:2] - o["centre"][:2]) < 0.05]
    assert not near or max(c.n_pixels for c in near) < 2000  # glass: (almost) nothing to cluster
    pc = (np.asarray(o["centre"]) - T[:3, 3]) @ T[:3, :3]
    mask = flood_fill_mask(f["rgb"], (pc[0] / pc[2] * intr.fx + intr.cx, pc[1] / pc[2] * intr.fy + intr.cy))
    completed = ShapePriorCompleter().complete(
        d, rgb=f["rgb"], mask=mask, intrinsics=intr, T_map_cam=T, category="bottle"
    )
    est = estimate_pose(depth=completed, intrinsics=intr, T_map_cam=T, mask=mask, category="bottle")
    centre, up, _ = _errors(est, o)
    assert centre < 0.015 and up < 3.0
    assert abs(est.size[2] - o["size"][2]) < 0.02
