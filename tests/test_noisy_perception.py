"""Perception under the simulated D435's noise: glass objects found as depth holes and completed
before fusion, fragments of one object merged, round bodies scored on their fitted circle, and fine
poses from the completed scan views. Checked against the simulator's ground truth (segmentation
buffer and object poses); the simulator's labels are never given to the code under test."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tamma_lerobot.perception.segmentation.classical import ClassicalSegmenter, category_scores, shape_features
from tamma_lerobot.perception.semantics import _inside_small, _Track, build_semantics


@pytest.fixture(scope="module")
def pour_room():
    """Seed 101's pour room with D435 noise, 12 views per table at 160x120 (as bench_tamma)."""
    from tamma_lerobot import rig as rigs
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv

    env = TammaRoomEnv(task="pour", width=160, height=120, scan_views=12, room_views=0, noise=True,
                       rig="test_noisy_perception")
    env.reset(seed=101)
    views = rigs.get("test_noisy_perception", "scan")["views"]
    yield env, views
    env.close()


def _gt_labels(sim, view):
    sg = sim.view_segmentation(view)
    return sg["labels"], sg["label_names"]


def test_the_glass_bottle_is_found_as_a_depth_hole_and_nothing_else_is(pour_room):
    env, views = pour_room
    seg = ClassicalSegmenter()
    hits, false, cats = 0, [], []
    for v in views:
        lab, names = _gt_labels(env.sim, v)
        bottle = lab == names.index("bottle")
        assert (v.depth[bottle] > 0).mean() < 0.1 if bottle.sum() > 30 else True  # the noise hides the glass
        for m in seg.segment(v).masks:
            if not m.meta.get("depth_hole"):
                continue
            on_bottle = (m.mask & bottle).sum() / m.n_pixels
            if on_bottle >= 0.5:
                hits += 1
                cats.append(m.category)
            else:
                ids, cnt = np.unique(lab[m.mask], return_counts=True)
                objects = {names[i]: int(c) for i, c in zip(ids, cnt, strict=True) if names[i] in env.sim.object_specs}
                if sum(objects.values()) > 0.5 * m.n_pixels:
                    false.append((v.name, objects))
    assert hits >= 2, "the bottle was not found as a depth hole in two views"
    assert cats.count("bottle") > len(cats) / 2, cats  # most views call it a bottle (fusion weighs them)
    assert not false, f"depth holes on measured objects: {false}"
    # off: no depth-hole masks at all
    assert not any(m.meta.get("depth_hole") for v in views for m in ClassicalSegmenter(depth_holes=False).segment(v).masks)


def test_a_scan_at_twice_the_wrist_resolution_finds_the_glass_bottle_from_its_support():
    """``--env.scan_width/scan_height``: the scan views are 320x240 while the wrist stream stays
    160x120 (same lens), the noise's glass dropouts follow the scan's own pixels, and the depth-hole
    test looks for the table beside the bottle at the same distance as at 160x120 (1-3 px there,
    2-6 px here). Seed 103's bottle stands where the scan sees it only from far, at the top of the
    image: with the support looked for 1-3 px beside it at 320x240 (inside the edge dropout) it was
    turned down in every view."""
    from tamma_lerobot import rig as rigs
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv

    env = TammaRoomEnv(task="pour", width=160, height=120, scan_width=320, scan_height=240, scan_views=12,
                       room_views=0, noise=True, rig="test_hires_scan")
    try:
        obs, _ = env.reset(seed=103)
        views = rigs.get("test_hires_scan", "scan")["views"]
        assert obs["wrist_depth"].shape == (120, 160)
        assert all(v.depth.shape == (240, 320) and v.intrinsics.width == 320 for v in views)
        gt = next(o for o in env.sim.ground_truth_objects() if o["name"] == "bottle")
        seg, hits = ClassicalSegmenter(), 0
        for v in views:
            if v.subscene != gt["table"]:
                continue
            lab = env.sim.view_segmentation(v)
            bottle = lab["labels"] == lab["label_names"].index("bottle")
            if bottle.sum() > 100:
                assert (v.depth[bottle] > 0).mean() < 0.1  # the dropouts were placed on the scan's pixels
            hits += any(m.meta.get("depth_hole") and (m.mask & bottle).sum() >= 0.5 * m.n_pixels
                        for m in seg.segment(v).masks)
        assert hits >= 2, f"the glass bottle was found as a depth hole in {hits} of its table's 320x240 views"
    finally:
        env.close()
    with pytest.raises(ValueError, match="give both"):
        TammaRoomEnv(task="pour", width=160, height=120, scan_width=320)
    with pytest.raises(ValueError, match="aspect ratio"):
        TammaRoomEnv(task="pour", width=160, height=120, scan_width=320, scan_height=320)


def test_completion_before_fusion_makes_the_bottle_an_instance_and_without_it_there_is_none(pour_room):
    from tamma_lerobot.perception.depth_completion import make_completer

    env, views = pour_room
    gt = next(o for o in env.sim.ground_truth_objects() if o["name"] == "bottle")
    raw = [v.depth.copy() for v in views]
    try:
        sem = build_semantics(views, "classical", completer=make_completer("shape_prior"), keep_segmentations=False)
        filled = [k for k, v in enumerate(views) if not np.array_equal(v.depth, raw[k])]
        near = [i for i in sem.instances if np.linalg.norm(i.centre[:2] - gt["centre"][:2]) < 0.03]
        assert len(near) == 1 and near[0].category == "bottle", [i.label() for i in near]
        assert filled and {vi for vi, _, _ in sem.depth_fills} == set(filled)
        # fills only where depth was missing, and they are near the bottle's surface
        for vi, idx, vals in sem.depth_fills:
            assert (raw[vi].ravel()[idx] <= 0).all() and np.isfinite(vals).all() and (vals > 0.1).all()
    finally:
        for v, d in zip(views, raw, strict=True):
            v.depth = d
    sem0 = build_semantics(views, "classical", completer=None, keep_segmentations=False)
    # without completion no bottle: the few returns the noise leaves on the glass (< 10 % of its pixels)
    # fuse at most into fragments of another shape, each from a few of the table's 12 views (seed 101:
    # a 'green mug' blob twice the bottle's width from 3 views, a 'green cup' of its lower half from 2)
    near0 = [i for i in sem0.instances if np.linalg.norm(i.centre[:2] - gt["centre"][:2]) < 0.05]
    assert not [i for i in near0 if i.category == "bottle"], [i.label() for i in near0]
    assert all(i.n_views <= 3 and i.n_views < near[0].n_views for i in near0), \
        [(i.label(), i.n_views, np.round(i.extent, 3)) for i in near0]
    assert not sem0.depth_fills


def _track(points, rgb=(200, 30, 30)):
    t = _Track(0.004)
    t.add(0, 0, np.asarray(points, float), np.tile(np.asarray(rgb, float), (len(points), 1)))
    return t


def _arc(cx, cy, r, a0, a1, z0=0.75, h=0.09, n=400, seed=0):
    rng = np.random.default_rng(seed)
    a = rng.uniform(a0, a1, n)
    return np.c_[cx + r * np.cos(a), cy + r * np.sin(a), z0 + rng.uniform(0, h, n)]


def _box(cx, cy, sx, sy, sz, z0=0.75, n=600, seed=0):
    rng = np.random.default_rng(seed)
    return np.c_[cx + rng.uniform(-sx / 2, sx / 2, n), cy + rng.uniform(-sy / 2, sy / 2, n), z0 + rng.uniform(0, sz, n)]


def test_fragments_of_one_object_merge_and_neighbours_do_not():
    # a cup's two halves, split where noise broke its rim (~1 cm gaps): one object
    near, far = _track(_arc(0, 0, 0.036, -2.9, -0.15)), _track(_arc(0, 0, 0.036, 0.15, 2.9, seed=1))
    assert _inside_small(near, far) and _inside_small(far, near)
    # ... unless they have different colours: then they are two objects
    assert not _inside_small(_track(_arc(0, 0, 0.036, -2.9, -0.15), rgb=(30, 30, 200)), far)
    # two cubes 2 cm apart (the simulator's smallest gap): two objects
    a, b = _track(_box(0, 0, 0.045, 0.045, 0.045)), _track(_box(0.065, 0, 0.045, 0.045, 0.045, seed=1))
    assert not _inside_small(a, b) and not _inside_small(b, a)
    # a basket's wall seen apart from the rest of it, rotated 40 deg: inside the basket's hull
    c, s = math.cos(0.7), math.sin(0.7)
    R = np.array([[c, -s], [s, c]])
    body = _box(0, 0, 0.30, 0.22, 0.12)
    wall = _box(0.12, 0, 0.02, 0.2, 0.12, seed=2)
    body[:, :2], wall[:, :2] = body[:, :2] @ R.T, wall[:, :2] @ R.T
    assert _inside_small(_track(wall), _track(body))
    # a cube standing 5 cm beside that basket: not a piece of it
    cube = _box(0.0, 0.0, 0.045, 0.045, 0.045, seed=3)
    cube[:, :2] += (np.array([0.15 + 0.05 + 0.0225, 0.0]) @ R.T)
    assert not _inside_small(_track(cube), _track(body))
    # a basket seen as two L-shaped pieces (two walls each, the noise broke the corners between
    # them): the smaller piece's centre lies outside the bigger one's hull, but together they
    # span only the basket's rectangle (tidy_up seed 102 of bench_tamma_perception)
    big = np.concatenate([_box(0, -0.105, 0.30, 0.01, 0.12, seed=4), _box(-0.145, 0, 0.01, 0.22, 0.12, seed=5)])
    small = np.concatenate([_box(0.04, 0.105, 0.22, 0.01, 0.12, seed=6), _box(0.145, 0.02, 0.01, 0.18, 0.12, seed=7)])
    big[:, :2], small[:, :2] = big[:, :2] @ R.T, small[:, :2] @ R.T
    assert _inside_small(_track(small), _track(big))
    # ... but an L of another colour, or one that sticks out of the basket's rectangle, is not part of it
    assert not _inside_small(_track(small, rgb=(30, 30, 200)), _track(big))
    out = small.copy()
    out[:, :2] += np.array([0.08, 0.0]) @ R.T
    assert not _inside_small(_track(out), _track(big))
    # a basket as two L-shaped pieces that meet at the middle of its right wall: the union is wider
    # than either piece's rectangle and neither centre lies in the other's hull, but both are thin
    # walls that touch
    front = np.concatenate([_box(0, -0.105, 0.30, 0.01, 0.12, seed=8), _box(0.145, -0.05, 0.01, 0.10, 0.12, seed=9)])
    back = np.concatenate([_box(0, 0.105, 0.30, 0.01, 0.12, seed=10), _box(0.145, 0.055, 0.01, 0.10, 0.12, seed=11)])
    front[:, :2], back[:, :2] = front[:, :2] @ R.T, back[:, :2] @ R.T
    assert _inside_small(_track(front), _track(back))
    # a solid object of the basket's colour touching its wall is not a wall of it
    block = _box(0, -0.105 - 0.005 - 0.03 - 0.004, 0.09, 0.06, 0.03, seed=12)
    block[:, :2] = block[:, :2] @ R.T
    assert not _inside_small(_track(block), _track(front))


def test_a_containers_walls_seen_apart_in_every_view_join_and_two_touching_cups_do_not():
    """Every view that saw both saw a basket's near wall (with the floor's edge behind it: a filled
    strip, not a thin wall) and its far wall with the sides apart, the inside between them unseen
    (dev tidy-up room 501): the rims are level and nothing stands in the middle of the two, so they
    are one basket. Two cups of one colour and height that touch show their walls where they meet."""
    near = _box(0, -0.075, 0.30, 0.07, 0.12, seed=20)
    far = np.concatenate([_box(0, 0.10, 0.30, 0.01, 0.12, seed=21), _box(-0.145, 0.0325, 0.01, 0.145, 0.12, seed=22),
                          _box(0.145, 0.0325, 0.01, 0.145, 0.12, seed=23)])
    assert _inside_small(_track(near), _track(far)) and _inside_small(_track(far), _track(near))
    assert not _inside_small(_track(near, rgb=(30, 30, 200)), _track(far))  # another colour: two objects
    low = far.copy()
    low[:, 2] = 0.75 + (low[:, 2] - 0.75) * 0.5  # a 6 cm tray behind a 12 cm wall: rims not level
    assert not _inside_small(_track(near), _track(low))
    cup_a = _arc(-0.036, 0, 0.035, 0, 2 * math.pi, n=800, seed=24)
    cup_b = _arc(0.036, 0, 0.035, 0, 2 * math.pi, n=800, seed=25)
    assert not _inside_small(_track(cup_a), _track(cup_b)) and not _inside_small(_track(cup_b), _track(cup_a))


def _inst(points, colour="white", support=0.75, subscene="table_1"):
    from tamma_lerobot.perception.semantics import ObjectInstance

    p = np.asarray(points, float)
    lo, hi = p.min(0), p.max(0)
    return ObjectInstance(-1, "basket", colour, (lo + hi) / 2, p, hi - lo, subscene, 3, {}, support_height=support)


def test_a_floating_piece_joins_the_level_instance_in_front_of_it():
    """A basket seen from beyond it in the views that saw its far wall: only that wall's top 3 cm
    over the near wall (dev tidy-up room 503). It floats 8 cm above the table, so it is the top of
    the instance of its colour whose rim is level with it."""
    from tamma_lerobot.perception.semantics import FLOAT_M, _floating_pair

    wall = _box(0, -0.10, 0.30, 0.01, 0.11, seed=30)
    rim = _box(0, 0.11, 0.30, 0.01, 0.03, z0=0.83, seed=31)
    cube = _box(0.3, 0.0, 0.05, 0.05, 0.05, seed=32)
    assert np.percentile(rim[:, 2], 2) - 0.75 > FLOAT_M
    assert _floating_pair([_inst(wall), _inst(cube), _inst(rim)]) == (0, 2)
    # of another colour, or level with nothing, or too far to be one container with it: left alone
    assert _floating_pair([_inst(wall), _inst(rim, colour="grey")]) is None
    high = _box(0, 0.11, 0.30, 0.01, 0.03, z0=0.88, seed=33)
    assert _floating_pair([_inst(wall), _inst(high)]) is None
    away = _box(0, 0.40, 0.30, 0.01, 0.03, z0=0.83, seed=34)
    assert _floating_pair([_inst(wall), _inst(away)]) is None
    # standing things are no pieces
    assert _floating_pair([_inst(wall), _inst(_box(0, 0.11, 0.30, 0.01, 0.11, seed=35))]) is None


def test_a_cup_seen_from_one_side_is_scored_on_its_fitted_circle():
    arc = _arc(0.3, -0.2, 0.036, -2.2, -0.9)  # 75 deg of its wall: a thin crescent in xy
    f = shape_features(arc, 0.75)
    assert f["width"] < 0.03 and abs(f["diameter"] - 0.072) < 0.004
    # the fitted circle's centre is the cup's axis; the crescent's rectangle is ~3 cm off it
    assert math.dist((f["circle_x"], f["circle_y"]), (0.3, -0.2)) < 0.004
    assert math.dist((f["cx"], f["cy"]), (0.3, -0.2)) > 0.02
    scores, _ = category_scores(f)
    assert max(scores, key=scores.get) in ("cup", "mug"), scores
    # without the circle the crescent's box is a cube's
    scores_box, _ = category_scores({**f, "diameter": 0.0})
    assert scores_box["cup"] < scores["cup"]
    # a box's corners are not a handle, and a box has no fitted diameter
    fb = shape_features(_box(0, 0, 0.30, 0.22, 0.12, n=3000), 0.75)
    assert fb["handle"] == 0.0 and fb["diameter"] == 0.0


def test_a_cup_seen_from_one_side_only_is_one_instance_at_its_axis():
    """pick_place seed 107 with noise (as bench_tamma): every scan view sees the blue cup from one side;
    its fused points are a crescent 1.8 cm wide, which the furniture-edge filter used to drop."""
    from tamma_lerobot import rig as rigs
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv

    env = TammaRoomEnv(task="pick_place", width=160, height=120, scan_views=12, room_views=0, noise=True,
                       rig="test_cup_one_side")
    try:
        env.reset(seed=107)
        cup = next(o for o in env.sim.ground_truth_objects() if o["name"] == "blue_cup")
        views = [v for v in rigs.get("test_cup_one_side", "scan")["views"] if v.subscene == cup["table"]]
        sem = build_semantics(views, ClassicalSegmenter())
    finally:
        env.close()
    near = [i for i in sem.instances if math.dist(i.centre[:2], cup["centre"][:2]) < 0.05]
    assert len(near) == 1, [(i.colour, i.category, i.centre) for i in near]
    inst = near[0]
    assert (inst.colour, inst.category) == ("blue", "cup")
    assert math.dist(inst.centre[:2], cup["centre"][:2]) < 0.015
    assert abs(inst.extent[1] - 0.072) < 0.015  # its diameter, not the crescent's width


def test_fine_cube_poses_from_the_completed_views_under_noise():
    """Stack seed 100 with noise, scanned at 320x240 as bench_tamma: both cubes' yaw within 5 deg (mod
    90) and centre within 6 mm from the scan views (no refinement needed for that source); the
    memory-only source is worse on the same scan. (At 160x120 the blue cube's instance fuses 4 of
    table_0's 12 views and is named a cup, 2.4 cm off.)"""
    from tamma_lerobot import rig as rigs
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv
    from tamma_lerobot.perception.pose import estimate_pose
    from tamma_lerobot.perception.query import parse_instruction
    from tamma_lerobot.policies.tamma.configuration_tamma import TammaConfig
    from tamma_lerobot.policies.tamma.perceive import Perception

    env = TammaRoomEnv(task="stack", width=160, height=120, scan_width=320, scan_height=240, scan_views=12,
                       room_views=0, noise=True, rig="test_pose_src")
    try:
        _, info = env.reset(seed=100)
        import tempfile

        with tempfile.TemporaryDirectory() as cache:
            cfg = TammaConfig(refine_iters=0, imagine=False, cache_dir=cache)
            p = Perception(cfg)
            p.load_scan(rigs.get("test_pose_src", "scan"))
            world, task = p.coarse_world(parse_instruction(info["instruction"]), rigs.get("test_pose_src", "base_map"))
            p.refine(world, task, p.task_subscenes(world, task))
            gt = {o["name"]: o for o in env.sim.ground_truth_objects()}
            for key in ("object", "target"):
                o = world.objects[task[key]]
                g = min(gt.values(), key=lambda q: np.linalg.norm(q["centre"][:2] - o["centre"][:2]))
                assert g["category"] == "cube" and o["estimated"] == "refined"
                yaw = lambda T: math.degrees(math.atan2(T[1, 0], T[0, 0]))  # noqa: E731
                dy = (yaw(o["T_map_obj"]) - yaw(g["T_map_obj"])) % 90
                assert min(dy, 90 - dy) < 5.0, (task[key], dy)
                assert np.linalg.norm(o["centre"][:2] - g["centre"][:2]) < 0.006
            # the memory-only source on the same (unrefined) memory: the blue cube's cloud differs
            o = world.objects[task["object"]]
            pts_v = p.instance_cloud(o["instance"], o["table"], source="views")
            pts_m = p.instance_cloud(o["instance"], o["table"], source="memory")
            plane = np.array([0, 0, 1.0, -p.tables[o["table"]]["height"]])
            e_v, e_m = estimate_pose(pts_v, "cube", plane=plane), estimate_pose(pts_m, "cube", plane=plane)
            assert e_v.score >= e_m.score - 1e-6
    finally:
        env.close()


def test_the_instruction_names_the_category_when_the_classifier_confused_it():
    """'the brown basket' resolved to an instance classified a pot: the world object becomes a basket
    (its template's size, so the objects that fit inside a basket fit); an exact match is left alone."""
    from tamma_lerobot.perception.query import QueryResult, parse_query
    from tamma_lerobot.policies.tamma.configuration_tamma import TammaConfig
    from tamma_lerobot.policies.tamma.perceive import Perception
    from tamma_lerobot.policies.tamma.world import _T, template_spec

    p = Perception(TammaConfig())
    obj = {"category": "pot", "size": tuple(template_spec("pot").size), "T_map_obj": _T(1.0, 0.0, 0.7)}
    p._take_named_category(obj, QueryResult(None, np.zeros(3), "table_0", 0.1, False, parse_query("brown basket")))
    basket = template_spec("basket")
    assert obj["category"] == "basket" and obj["size"] == tuple(basket.size)
    assert abs(obj["centre"][2] - (0.7 + basket.size[2] / 2)) < 1e-9
    cup = {"category": "cup", "size": tuple(template_spec("cup").size), "T_map_obj": _T(0.0, 0.0, 0.7)}
    p._take_named_category(cup, QueryResult(None, np.zeros(3), "table_0", 1.0, True, parse_query("red cup")))
    assert cup["category"] == "cup" and "named_category" not in cup


def test_closing_fingers_centre_the_held_object():
    """A bottle perceived 2 cm off along the fingers' closing axis (TCP y) is held centred between
    them after the grasp; along the approach (TCP z) the perceived offset stays; the world follows."""
    from tamma_lerobot.policies.tamma.world import _T, PerceivedWorld, WorldModel, template_spec

    class Hand:
        def T_map_tcp(self):
            return _T(1.0, 2.0, 0.9)

    spec = template_spec("bottle")
    world = WorldModel(objects={"bottle": {"category": "bottle", "size": tuple(spec.size), "T_map_obj": np.eye(4)}})
    perceived = PerceivedWorld(world, Hand())
    R = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # object z (its axis) along TCP -x
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = (0.0, 0.02, 0.015)
    out = perceived.on_grasp("bottle", T)
    c = out @ np.r_[0.0, 0.0, spec.size[2] / 2, 1.0]
    assert abs(c[1]) < 1e-12 and np.allclose(out[[0, 2], 3], T[[0, 2], 3])
    assert np.allclose(world.objects["bottle"]["T_map_obj"], Hand().T_map_tcp() @ out)


def test_a_toy_is_planned_with_the_kind_perception_named():
    """A toy the segmenter named a car plans with the car's template even where its estimated box
    fits a duck's better (dev rooms 300-339: the perceived kind was right for 75 of 78 toys, the kind
    whose box fits best for about 64); the grasp is the car's. Without a perceived kind the box
    chooses, as before."""
    from types import SimpleNamespace

    from tamma_lerobot.objects import categories
    from tamma_lerobot.policies.tamma.perceive import Perception
    from tamma_lerobot.policies.tamma.world import PerceivedWorld, WorldModel

    categories.use_templates("family")
    try:
        duck_box = tuple(categories.category_template("toy", kind="duck").size)
        assert categories.category_template("toy", duck_box).params["kind"] == "duck"
        inst = SimpleNamespace(id=3, category="toy", kind="car", extent=np.array(duck_box), subscene="t",
                               centre=np.array([1.0, 2.0, 0.8]), support_height=0.75, yaw=0.0, colour="red")
        fake = SimpleNamespace(names={3: "red_car#3"}, tables={})
        obj = Perception._object(fake, inst)
        assert obj["kind"] == "car"
        world = PerceivedWorld(WorldModel(objects={obj["name"]: obj}), robot=None)
        assert world.spec("red_car#3").params["kind"] == "car"
        obj.pop("kind")
        obj["size"] = duck_box
        assert world.spec("red_car#3").params["kind"] == "duck"
    finally:
        categories.use_templates("catalogue")


def test_a_fine_pose_far_from_the_coarse_one_needs_a_good_fit():
    """The fine stage's guard, on bench_tamma's numbers: tidy-up baskets whose ICP slid 5-10 cm at
    scores 0.16-0.51 keep their coarse pose (within ~1 cm of the truth there); a toy car 3.1 cm off at
    score 1.0 and small corrections at any score are taken."""
    from tamma_lerobot.policies.tamma.configuration_tamma import TammaConfig
    from tamma_lerobot.policies.tamma.perceive import trust_fine_pose

    coarse = np.array([-1.052, -0.271, 0.84])
    assert not trust_fine_pose(coarse, [-1.0598, -0.376, 0.84], 0.163)  # 10.5 cm, poor fit
    assert not trust_fine_pose(coarse, coarse + [0.0, 0.074, 0.0], 0.512)
    assert trust_fine_pose(coarse, coarse + [0.031, 0.0, 0.0], 1.0)  # far, but a good fit
    assert trust_fine_pose(coarse, coarse + [0.005, -0.004, 0.02], 0.1)  # near: a refinement
    assert trust_fine_pose(coarse, coarse + [0.0, 0.05, 0.0], 0.3, max_shift_m=0.06)
    # a basket or a pot needs a fit that locked: long room 100's basket slid 3.0 cm at score 0.67
    assert trust_fine_pose(coarse, coarse + [0.0298, 0.0, 0.0], 0.672, category="cube")
    assert not trust_fine_pose(coarse, coarse + [0.0298, 0.0, 0.0], 0.672, category="basket")
    assert not trust_fine_pose(coarse, coarse + [0.02, 0.0, 0.0], 0.85, category="pot")
    assert trust_fine_pose(coarse, coarse + [0.025, 0.0, 0.0], 0.987, category="pot")  # locked
    assert trust_fine_pose(coarse, coarse + [0.006, 0.0, 0.0], 0.2, category="basket")  # near
    with pytest.raises(ValueError, match="fine_min_score"):
        TammaConfig(fine_min_score=1.5)
