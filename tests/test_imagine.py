"""'Imagine before you do it' (perception/imagine.py): the placement rule against analytic poses, the
inpainting imagination on a simulated table (seed 0, table_0, 160x120) with ground-truth world entries,
the render-and-compare baseline from a perturbed start, and the errors for bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tamma_lerobot.perception import imagine as im
from tamma_lerobot.perception.imagine import ImaginationError, placement_rule
from tamma_lerobot.sim.tamma_room import objects as O

CAT = O.catalogue()


@pytest.fixture(autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _T(x, y, z, yaw=0.0):
    return im._T(x, y, z, yaw)


def entry(name, T):
    s = CAT[name]
    return {"name": name, "category": s.category, "size": tuple(s.size), "T_map_obj": np.asarray(T, float)}


# ---- the rule, analytically ------------------------------------------------------------------------
def test_cup_on_a_plate_is_centred_on_the_plate_floor_with_its_yaw_kept():
    plate = entry("plate", _T(0.3, -0.2, 0.75, 0.4))
    cup = entry("red_cup", _T(1.0, 1.0, 0.70, 1.1))
    T = placement_rule("pick_place", cup, plate, CAT["red_cup"], CAT["plate"])
    np.testing.assert_allclose(T, _T(0.3, -0.2, 0.75 + 0.005, 1.1), atol=1e-12)  # the plate's base is 5 mm
    # the template specs are the default; a clearance lifts it; the mode says "inside"
    np.testing.assert_allclose(placement_rule("pick_place", cup, plate, clearance_m=0.01)[:3, 3], [0.3, -0.2, 0.765])
    assert im.placement_mode("pick_place", CAT["plate"]) == "inside"


def test_into_bowl_and_basket_on_their_interior_floor_and_a_cube_on_a_cube_aligned():
    bowl = entry("bowl", _T(-0.5, 0.1, 0.72, -2.0))
    mug = entry("green_mug", _T(0.0, 0.0, 0.72, 0.3))
    np.testing.assert_allclose(placement_rule("pick_place", mug, bowl), _T(-0.5, 0.1, 0.725, 0.3), atol=1e-12)
    basket = entry("basket", _T(1.0, -0.4, 0.70, 0.5))
    duck = entry("duck", _T(1.2, -0.2, 0.70, -0.5))
    np.testing.assert_allclose(placement_rule("pick_place", duck, basket), _T(1.0, -0.4, 0.706, -0.5), atol=1e-12)
    # a cube on a cube: on the top face (5 cm), the 90-degree turn of the lower cube nearest the upper's yaw
    lower = entry("blue_cube", _T(0.2, 1.3, 0.75, 0.3))
    upper = entry("yellow_cube", _T(0.5, 1.4, 0.75, 0.3 + 1.2))
    T = placement_rule("stack", upper, lower)
    np.testing.assert_allclose(T, _T(0.2, 1.3, 0.80, 0.3 + math.pi / 2), atol=1e-12)
    assert im.pose_deviation(T, _T(0.2, 1.3, 0.80, 0.3), "cube")["yaw_rad"] < 1e-9  # the same cube pose
    # on a non-container the object keeps its yaw; pick_place onto a cube is a stack
    cup = entry("red_cup", _T(0.0, 1.0, 0.75, 2.0))
    np.testing.assert_allclose(placement_rule("pick_place", cup, lower), _T(0.2, 1.3, 0.80, 2.0), atol=1e-12)
    # a believed size scales the floor / top with it
    big = {**lower, "size": (0.06, 0.06, 0.06)}
    assert placement_rule("stack", upper, big)[2, 3] == pytest.approx(0.81)


def test_pour_puts_the_bottle_lip_above_the_cup_rim_tilted_towards_it():
    cup = entry("blue_cup", _T(0.0, 0.0, 0.70))
    bottle = entry("bottle", _T(0.4, 0.0, 0.70))
    T = placement_rule("pour", bottle, cup, pour_tilt_rad=math.radians(100))
    lip = T @ np.array([0, 0, CAT["bottle"].size[2], 1.0])
    r_in = CAT["blue_cup"].params["outer_radius"] - CAT["blue_cup"].params["wall"]
    np.testing.assert_allclose(lip[:3], [0.5 * r_in, 0.0, 0.70 + 0.09 + 0.02], atol=1e-9)
    axis = T[:3, 2]  # the bottle's axis points from its bottom towards the cup, 10 deg below horizontal
    assert axis[0] < 0 and abs(axis[1]) < 1e-9
    assert math.degrees(math.acos(axis[2])) == pytest.approx(100.0)
    with pytest.raises(ImaginationError, match="not a placement"):
        placement_rule("tidy_up", bottle, cup)


# ---- on the simulated table ------------------------------------------------------------------------
@pytest.fixture(scope="module")
def scene(room_sims):
    from tamma_lerobot.perception.scene_memory import SceneMemory
    from tamma_lerobot.policies.tamma.world import WorldModel
    from tamma_lerobot.sim.tamma_room.scan import look_around_views

    torch.set_num_threads(1)
    sim = room_sims.get(seed=0, width=160, height=120)  # the session's (tests/conftest.py)
    names = list(sim.label_names)
    table = {t["name"]: t for t in sim.ground_truth_tables()}["table_0"]
    views = look_around_views(sim, (*table["centre"], table["height"]), radius_m=0.6, height_m=0.45, n=8,
                              subscene="table_0")
    labels = []
    for v in views:
        lab = sim.view_segmentation(v)["labels"].astype(np.int64)
        lab[lab == 0] = -1
        labels.append(lab)
    mem = SceneMemory.build(views, labels, instance_names=names)
    mem.refine("table_0", 30, train_scale=0.5)
    gt = {o["name"]: o for o in sim.ground_truth_objects()}
    # the world of clean ground-truth poses (the destination's pose is known)
    world = WorldModel(objects={n: {"name": n, "instance": names.index(n), "category": o["category"],
                                    "size": tuple(o["size"]), "T_map_obj": o["T_map_obj"].copy(), "table": o["table"]}
                                for n, o in gt.items() if o["table"] == "table_0"})
    return {"sim": sim, "mem": mem, "world": world, "names": names, "gt": gt, "table": table}


def test_imagined_placement_recovers_the_rule_pose_and_fills_the_origin(scene):
    mem, world, names = scene["mem"], scene["world"], scene["names"]
    task = {"kind": "pick_place", "object": "white_mug", "target": "plate"}
    mug = names.index("white_mug")
    before = mem.points_of_instance(mug).copy()
    refs = im.reference_views(mem, "table_0", 3)
    was = [mem.render(v.T_map_cam, v.intrinsics)["instance"] == mug for v in refs]
    res = im.imagine_placement(mem, world, task, iters=8, n_views=3, train_scale=0.5, keep_memory=True)
    ideal = placement_rule("pick_place", world.objects["white_mug"], world.objects["plate"])
    np.testing.assert_allclose(res["T_rule"], ideal)
    dev = im.pose_deviation(res["T_rest"], ideal, "mug")
    assert dev["translation_m"] < 0.01, dev
    assert res["T_map_obj"][2, 3] == pytest.approx(res["T_rest"][2, 3] + im.RELEASE_CLEARANCE_M["inside"])
    assert res["its_per_s"] > 0 and res["finetune_iters"] == 8  # origin == destination: one fine-tune
    assert res["origin"] == res["destination"] == "table_0" and res["mode"] == "inside"
    assert res["estimate"]["n_points"] > 100 and set(res["timings"]) >= {"move", "inpaint", "estimate", "total"}
    # the memory passed in is untouched; the edited copy has the mug on the plate ...
    np.testing.assert_array_equal(mem.points_of_instance(mug), before)
    edited = res["memory"]
    moved = edited.points_of_instance(mug)
    assert np.linalg.norm(np.median(moved[:, :2], 0) - ideal[:2, 3]) < 0.02
    # ... and the table, not a hole, where it stood: opaque, at the table's height (the memory's splats read
    # up to ~1-2 cm in front of a plane seen this obliquely, the table around it included), table-coloured
    assert res["fill"]["fill_gaussians"] > 0 and res["fill"]["support_instance"] == names.index("table_0")
    from tamma_lerobot.geometry.pointcloud import depth_to_points

    h = scene["table"]["height"]
    near, opaque, dcol = [], [], []
    for v, m in zip(refs, was, strict=True):
        r = edited.render(v.T_map_cam, v.intrinsics)
        hole = m & (r["instance"] != mug)
        p, ok = depth_to_points(np.where(hole, r["depth_median"], 0).astype(np.float32), v.intrinsics,
                                T_base_cam=v.T_map_cam)
        ok = ok.reshape(hole.shape)[hole]
        near.append(ok & (np.abs(p[:, 2].reshape(hole.shape)[hole] - h) < 0.025))
        opaque.append(r["alpha"][hole] > 0.9)
        ring = im._dilate(hole, 8) & ~im._dilate(hole, 3) & (r["instance"] == names.index("table_0"))
        dcol.append(np.abs(np.median(r["rgb"][hole], 0) - np.median(r["rgb"][ring], 0)).max())
    assert np.mean(np.concatenate(near)) > 0.95 and np.mean(np.concatenate(opaque)) > 0.97
    assert max(dcol) < 0.1, dcol


def test_edit_window_grows_the_mask_box_keeps_a_minimum_and_stays_inside():
    m = np.zeros((120, 160), bool)
    assert im.edit_window(m, 8) is None
    m[50:60, 70:90] = True
    assert im.edit_window(m, 8) == (62, 42, 98, 68)
    assert im.edit_window(m, 0, min_px=24) == (68, 43, 92, 67)  # 20 x 10 px grown to 24 x 24 about its centre
    m[:] = False
    m[0:3, 155:160] = True  # in the corner: the window slides inside the image rather than shrinking
    assert im.edit_window(m, 2, min_px=24) == (136, 0, 160, 24)


def test_a_cropped_view_renders_as_its_window_of_the_full_render(scene):
    mem = scene["mem"]
    v = im.reference_views(mem, "table_0", 3)[0]
    box = (37, 21, 113, 94)
    c = v.crop(box)
    np.testing.assert_array_equal(c.rgb, v.rgb[21:94, 37:113])
    np.testing.assert_array_equal(c.depth, v.depth[21:94, 37:113])
    assert (c.intrinsics.width, c.intrinsics.height) == (76, 73) and c.meta["window"] == box
    full, part = mem.render(v.T_map_cam, v.intrinsics), mem.render(c.T_map_cam, c.intrinsics)
    for k in ("rgb", "depth", "alpha"):  # equal but for splats cut off at different tile borders (< 0.1 %)
        np.testing.assert_allclose(part[k], full[k][21:94, 37:113], atol=2e-3, err_msg=k)
        assert np.abs(part[k] - full[k][21:94, 37:113]).mean() < 1e-5, k
    from tamma_lerobot.perception.views import ScanError

    with pytest.raises(ScanError, match="outside"):
        v.crop((100, 0, 200, 10))


def test_windowed_fine_tune_moves_only_what_its_windows_see_and_finds_the_same_placement(scene):
    mem, world = scene["mem"], scene["world"]
    task = {"kind": "pick_place", "object": "white_mug", "target": "plate"}
    ideal = placement_rule("pick_place", world.objects["white_mug"], world.objects["plate"])
    kw = {"n_views": 3, "train_scale": 0.5, "keep_memory": True, "window": im.WINDOW_MARGIN}
    still = im.imagine_placement(mem, world, task, iters=0, **kw)["memory"]  # edited, not fine-tuned
    res = im.imagine_placement(mem, world, task, iters=8, **kw)
    assert im.pose_deviation(res["T_rest"], ideal, "mug")["translation_m"] < 0.01
    refs = im.reference_views(mem, "table_0", 3)
    boxes = res["finetune_windows"]["table_0"]
    assert res["finetune_iters"] == 8 and len(boxes) == 3
    assert sum((b[2] - b[0]) * (b[3] - b[1]) for b in boxes) < 0.5 * 3 * 160 * 120, boxes
    # the subscene's Gaussians (same order: no densification) whose splats (3 sigma)
    # reach no window keep every parameter; those inside the windows were tuned
    sidx = still.model.subscene_names.index("table_0")
    a, b = still.model.subset(still.model.subscene == sidx), res["memory"].model.subset(
        res["memory"].model.subscene == sidx)
    assert len(a) == len(b)
    P = a.means.detach().numpy()
    rad = a.log_scales.detach().exp().amax(1).numpy()
    seen = np.zeros(len(P), bool)
    for v, (x0, y0, x1, y1) in zip(refs, boxes, strict=True):
        T = np.linalg.inv(v.T_map_cam)
        pc = P @ T[:3, :3].T + T[:3, 3]
        i = v.intrinsics
        with np.errstate(divide="ignore", invalid="ignore"):
            u, w = i.fx * pc[:, 0] / pc[:, 2] + i.cx, i.fy * pc[:, 1] / pc[:, 2] + i.cy
            r = 3.0 * rad * i.fx / np.maximum(pc[:, 2], 1e-3) + 2.0  # the splat's 3-sigma reach, px
        seen |= (pc[:, 2] > 0) & (u > x0 - r) & (u < x1 + r) & (w > y0 - r) & (w < y1 + r)
    moved = ((a.means - b.means).abs().amax(1) + (a.colors - b.colors).abs().amax(1)).detach().numpy()
    assert (~seen).sum() > 500 and (moved[~seen] == 0).all() and (moved[seen] > 0).mean() > 0.5, (
        seen.sum(), len(P), (moved[~seen] > 0).sum(), (moved[seen] > 0).mean())


def _after_images(sim, name, T, refs):
    from tamma_lerobot.perception.views import RGBDView

    T0 = next(o["T_map_obj"] for o in sim.ground_truth_objects() if o["name"] == name).copy()
    sim.teleport_object(name, T)
    out = []
    for v in refs:
        f = sim.render_view(v.T_map_cam)
        out.append(RGBDView(f["rgb"], f["depth"].astype(np.float32), v.T_map_cam, v.intrinsics, v.subscene))
    sim.teleport_object(name, T0)
    return out


def test_render_and_compare_reduces_the_pose_error_from_a_perturbed_start(scene):
    mem, world, sim = scene["mem"], scene["world"], scene["sim"]
    task = {"kind": "pick_place", "object": "white_mug", "target": "plate"}
    ideal = placement_rule("pick_place", world.objects["white_mug"], world.objects["plate"])
    refs = im.reference_views(mem, "table_0", 3)
    targets = _after_images(sim, "white_mug", ideal, refs)
    start = ideal @ _T(0.02, -0.015, 0.0, 0.15)  # 2.5 cm and 8.6 deg off
    rc = im.render_and_compare(mem, world, task, targets, iters=20, init=start, train_scale=0.5, lr_m=3e-3,
                               estimate=False)
    d0, d1 = im.pose_deviation(start, ideal), im.pose_deviation(rc["T_map_obj"], ideal)
    hist = [im.pose_deviation(h, ideal) for h in rc["history"]]
    # measured: xy 2.5 -> ~0.5 cm; z, free, sinks ~1 cm into the plate (RGB alone constrains it weakly)
    assert d1["xy_m"] < 0.4 * d0["xy_m"] and d1["translation_m"] < 0.6 * d0["translation_m"], hist
    assert rc["its_per_s"] > 0 and rc["iters"] == 20 and rc["views_per_step"] == 3
    assert np.all(np.isfinite(rc["losses"])) and rc["losses"][-1] < rc["losses"][0]
    np.testing.assert_allclose(rc["T_opt"], rc["T_map_obj"])


def test_bad_input_raises_imagination_errors(scene):
    from tamma_lerobot.perception.scene_memory import SceneMemory

    mem, world = scene["mem"], scene["world"]
    task = {"kind": "pick_place", "object": "white_mug", "target": "plate"}
    with pytest.raises(ImaginationError, match="not in the world model"):
        im.imagine_placement(mem, world, {**task, "object": "no_such_cup"})
    ghost = {**world.objects["white_mug"], "instance": 999}
    w2 = type(world)(objects={**world.objects, "white_mug": ghost})
    with pytest.raises(ImaginationError, match="not in the scene memory"):
        im.imagine_placement(mem, w2, task)
    with pytest.raises(ImaginationError, match="has no views"):
        im.imagine_placement(SceneMemory(mem.model, []), world, task)
    with pytest.raises(ImaginationError, match="radius outlier"):
        im.imagine_placement(mem, world, task, radius_m=1e-6)
    with pytest.raises(ImaginationError, match="upright placements"):
        im.imagine_placement(mem, world, {**task, "kind": "pour"})
    with pytest.raises(ImaginationError, match="unknown method"):
        im.imagine_placement(mem, world, task, method="sdxl")
    with pytest.raises(ImaginationError, match="needs target_views"):
        im.imagine_placement(mem, world, task, method="render_and_compare")
    with pytest.raises(ImaginationError, match="same instance"):
        im.imagine_placement(mem, world, {**task, "target": "white_mug"})
    assert issubclass(ImaginationError, ValueError)
