"""Multi-view fusion into object instances and text queries, checked against the simulator's ground truth
(seed 0 of the three-table room, a 10-views-per-table scan at 320 x 240)."""

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from tamma_lerobot.perception.query import (
    AmbiguousQueryError,
    InstructionError,
    QueryError,
    UnknownObjectError,
    find_object,
    parse_instruction,
    parse_query,
    resolve_instruction,
)
from tamma_lerobot.perception.segmentation.classical import ClassicalSegmenter
from tamma_lerobot.perception.semantics import ObjectInstance, build_semantics, fuse_views


@pytest.fixture(scope="module")
def room():
    from tamma_lerobot.sim.tamma_room import TammaRoomSim
    from tamma_lerobot.sim.tamma_room.scan import sim_scan

    sim = TammaRoomSim(layout="three_tables", seed=0, width=320, height=240)
    views = sim_scan(sim, n_views=10, room_views=2)
    segs = ClassicalSegmenter().segment_views(views)
    scene = fuse_views(views, segs)
    gt = sim.ground_truth_objects()
    yield {"sim": sim, "views": views, "segs": segs, "scene": scene, "gt": gt}
    sim.close()


def _match(scene, gt, tol=0.05):
    """GT index -> instance (centre within ``tol``), by the Hungarian method on centre distance."""
    G = np.array([g["centre"] for g in gt])
    C = np.array([i.centre for i in scene.instances])
    D = np.linalg.norm(G[:, None] - C[None], axis=-1)
    r, c = linear_sum_assignment(D)
    return {int(a): scene.instances[b] for a, b in zip(r, c, strict=True) if D[a, b] < tol}, D


def test_fusion_finds_the_objects_with_their_centres_colours_categories_and_tables(room):
    scene, gt = room["scene"], room["gt"]
    m, D = _match(scene, gt)
    assert len(m) >= 13, f"found {len(m)}/15 objects within 5 cm: {scene.summary()}"
    assert len(m) / len(scene.instances) >= 0.85, f"{len(scene.instances)} instances for {len(m)} objects"
    err = [float(np.linalg.norm(m[k].centre - gt[k]["centre"])) for k in m]
    assert np.median(err) < 0.02
    colour_ok = [m[k].colour == gt[k]["colour"] for k in m]
    cat_ok = [m[k].category == gt[k]["category"] for k in m]
    sub_ok = [m[k].subscene == gt[k]["table"] for k in m]
    assert np.mean(colour_ok) >= 0.8, [
        (gt[k]["name"], m[k].colour) for k in m if m[k].colour != gt[k]["colour"]
    ]
    assert np.mean(cat_ok) >= 0.8, [
        (gt[k]["name"], m[k].category) for k in m if m[k].category != gt[k]["category"]
    ]
    assert np.mean(sub_ok) >= 0.95
    # size: the basket's footprint and the cubes' height
    for k, inst in m.items():
        if gt[k]["name"] == "basket":
            assert abs(inst.extent[0] - 0.30) < 0.02 and abs(inst.extent[1] - 0.22) < 0.02
        if gt[k]["category"] == "cube":
            assert abs(inst.extent[2] - gt[k]["size"][2]) < 0.01
    for inst in scene.instances:
        assert inst.points.ndim == 2 and inst.points.shape[1] == 3 and len(inst.points) > 20
        assert inst.n_views >= 2
        assert abs(sum(inst.scores["category"].values()) - 1) < 1e-6


def test_instance_images_label_the_right_pixels(room):
    scene, views, sim = room["scene"], room["views"], room["sim"]
    m, _ = _match(scene, room["gt"])
    gt_name = {inst.id: room["gt"][k]["name"] for k, inst in m.items()}
    assert len(scene.instance_images) == len(views)
    pure = []
    for v, img in list(zip(views, scene.instance_images, strict=True))[::4]:
        assert img.shape == v.depth.shape and img.dtype == np.int32
        assert img.min() >= -1 and img.max() < len(scene.instances)
        seg = sim.view_segmentation(v)
        names = np.array(seg["label_names"])[seg["labels"]]
        for iid, name in gt_name.items():
            sel = img == iid
            if sel.sum() >= 30:
                pure.append(float((names[sel] == name).mean()))
    assert len(pure) > 10 and np.mean(pure) > 0.95


def test_queries_built_from_ground_truth_return_the_right_object_and_table(room):
    scene, gt = room["scene"], room["gt"]
    m, D = _match(scene, gt)
    descs = [(g["colour"], g["category"]) for g in gt]
    ok = total = 0
    for g in gt:
        if descs.count((g["colour"], g["category"])) != 1:
            continue
        noun = {"toy_car": "toy car", "duck": "rubber duck"}.get(g["name"], g["category"])
        for text in (f"the {g['colour']} {noun}", f"{g['colour']} {noun} on {g['table']}"):
            total += 1
            try:
                r = find_object(text, scene)
            except QueryError:
                continue
            near = float(np.linalg.norm(r.centre - g["centre"])) < 0.05
            ok += int(near and r.subscene == g["table"] and 0 < r.score <= 1)
    assert total >= 24 and ok / total >= 0.85, f"{ok}/{total} queries right"


def test_ambiguous_and_unknown_queries_raise_with_the_candidates(room):
    scene = room["scene"]
    with pytest.raises(AmbiguousQueryError) as e:
        find_object("the cube", scene)
    assert len(e.value.candidates) >= 3 and "table_" in str(e.value) and "colour" in str(e.value)
    assert "\n" not in str(e.value)
    with pytest.raises(UnknownObjectError) as e:
        find_object("the pink cup", scene)
    assert "red cup" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(UnknownObjectError, match="flamingo"):
        find_object("the purple flamingo", scene)
    with pytest.raises(UnknownObjectError, match="table_2"):  # the green mug is on table_2, not table_1
        find_object("the green mug on table_1", scene)
    with pytest.raises(UnknownObjectError, match="no subscene"):
        find_object("the red cup on table_7", scene)


def _inst(i, cat, col, sub, x, kind=None):
    sc = {"category": {cat: 1.0}, "colour": {col: 1.0}, "confidence": 1.0}
    return ObjectInstance(
        i,
        cat,
        col,
        np.array([x, 0.0, 0.75]),
        np.zeros((30, 3)),
        np.array([0.05, 0.05, 0.05]),
        sub,
        5,
        sc,
        kind,
    )


def test_two_red_cubes_are_ambiguous_until_the_table_is_named():
    insts = [
        _inst(0, "cube", "red", "table_0", 0.0),
        _inst(1, "cube", "red", "table_1", 1.0),
        _inst(2, "cup", "blue", "table_1", 1.2),
        _inst(3, "toy", "yellow", "table_1", 1.3, "duck"),
        _inst(4, "toy", "red", "table_0", 0.2, "car"),
    ]
    with pytest.raises(AmbiguousQueryError) as e:
        find_object("the red cube", insts)
    msg = str(e.value)
    assert "table_0" in msg and "table_1" in msg and "table" in msg.split("say which by")[1]
    assert {c.id for c in e.value.candidates} == {0, 1}
    r = find_object("the red cube on table 1", insts)
    assert r.instance.id == 1 and r.subscene == "table_1" and np.allclose(r.centre, [1.0, 0.0, 0.75])
    assert find_object("a glass", insts).instance.id == 2
    assert find_object("the rubber duck", insts).instance.id == 3
    assert find_object("red toy car", insts).instance.id == 4
    assert find_object("the block on table_0", insts).instance.id == 0


def test_parse_query_synonyms_and_subscenes():
    q = parse_query("the gray Tumbler on table 2")
    assert (q.colour, q.categories, q.subscene) == ("grey", ("cup",), "table_2")
    assert parse_query("block").categories == ("cube",)
    assert parse_query("a rubber duck").categories == ("toy",) and parse_query("a rubber duck").kind == "duck"
    assert parse_query("violet dish").colour == "purple" and parse_query("violet dish").categories == (
        "plate",
    )
    assert (
        "basket" in parse_query("the container").categories and "cup" in parse_query("container").categories
    )
    assert parse_query("bin").categories == ("basket",) and parse_query("saucepan").categories == ("pot",)
    assert parse_query("the pink cup").colour == "pink"
    assert parse_query("the toy car on the shelf").subscene == "shelf"
    assert parse_query("the flamingo").unknown_words == ("flamingo",)


def test_parse_the_four_instruction_forms():
    assert parse_instruction("Move the red cube to the white plate") == {
        "kind": "pick_place",
        "object": "red cube",
        "target": "white plate",
    }
    assert parse_instruction("Stack the blue cube onto the yellow cube.") == {
        "kind": "stack",
        "object": "blue cube",
        "target": "yellow cube",
    }
    assert parse_instruction("Pour the liquid in the green bottle into the red cup") == {
        "kind": "pour",
        "object": "green bottle",
        "target": "red cup",
    }
    assert parse_instruction("Tidy up the table with the basket") == {
        "kind": "tidy_up",
        "table": None,
        "into": "basket",
    }
    assert parse_instruction("tidy up table_1 with the brown basket") == {
        "kind": "tidy_up",
        "table": "table_1",
        "into": "brown basket",
    }
    assert parse_instruction("Tidy up the table with the rubber duck") == {
        "kind": "tidy_up",
        "table": None,
        "table_of": "rubber duck",
        "into": "basket",
    }
    # variants
    assert parse_instruction("put the sponge in the bowl")["kind"] == "pick_place"
    assert parse_instruction("Stack the green cube on top of the red cube")["target"] == "red cube"
    assert (
        parse_instruction("Move the green mug on table_2 to the basket")["object"] == "green mug on table_2"
    )
    assert parse_instruction("pour the bottle into the blue cup") == {
        "kind": "pour",
        "object": "bottle",
        "target": "blue cup",
    }
    for bad in (
        "dance",
        "Move the cube",
        "Stack the cube",
        "Pour the liquid",
        "Tidy up the room with the basket",
        "",
    ):
        with pytest.raises(InstructionError) as e:
            parse_instruction(bad)
        msg = str(e.value)
        assert "\n" not in msg and "Move the [A] to the [B]" in msg and "Tidy up the table with [A]" in msg
        assert "Stack the [A] onto the [B]" in msg and "Pour the liquid in the [A] into the [B]" in msg


def test_resolve_instructions_on_the_scanned_room(room):
    scene, gt = room["scene"], room["gt"]
    by_name = {g["name"]: g for g in gt}
    t = resolve_instruction("Move the red cube to the white plate", scene)
    assert np.linalg.norm(t["object"].centre - by_name["red_cube"]["centre"]) < 0.05
    assert t["target"].subscene == by_name["plate"]["table"]
    t = resolve_instruction("Pour the liquid in the bottle into the blue cup", scene)
    assert t["object"].instance.category == "bottle" and t["target"].subscene == by_name["blue_cup"]["table"]
    t = resolve_instruction("Tidy up table_1 with the basket", scene)
    assert t["table"] == "table_1" and t["into"].instance.category == "basket"
    small = {g["name"] for g in gt if g["table"] == "table_1" and g["category"] in ("cube", "sponge", "toy")}
    assert len(t["objects"]) >= len(small) - 1
    with pytest.raises(AmbiguousQueryError):
        resolve_instruction("Stack the cube onto the yellow cube", scene)


def test_build_semantics_with_a_backend_name_and_few_views(room):
    views = [v for v in room["views"] if v.subscene == "table_2"][:3]
    scene = build_semantics(views, "classical")
    assert 1 <= len(scene) <= 8
    assert all(i.subscene == "table_2" for i in scene)
    assert set(scene.subscenes) == {"table_2"}
    with pytest.raises(ValueError, match="one per view"):
        fuse_views(views, room["segs"][:2])


def test_parse_the_long_task_and_discard():
    """The paper's long task (appendix B) parses into its three steps; 'discard' goes to the basket."""
    t = parse_instruction("Pour the water from the shelf bottle into the pot, discard the bottle, and place the "
                          "cleaning sponge in the pot.")
    assert t == {"kind": "long", "steps": [
        {"kind": "pour", "object": "shelf bottle", "target": "pot"},
        {"kind": "pick_place", "object": "bottle", "target": "basket"},
        {"kind": "pick_place", "object": "cleaning sponge", "target": "pot"}]}
    assert parse_instruction("Discard the red cup into the brown basket") == {
        "kind": "pick_place", "object": "red cup", "target": "brown basket"}
    two = parse_instruction("Move the red cup to the plate, then stack the blue cube onto the green cube")
    assert [s["kind"] for s in two["steps"]] == ["pick_place", "stack"]
    with pytest.raises(InstructionError, match="Discard the"):
        parse_instruction("Pour the water from the bottle into the pot, juggle the cubes")
    with pytest.raises(QueryError, match="'water' names no object"):  # pour from what?
        parse_instruction("Pour the water into the pot, then discard the bottle")


def test_a_mug_taken_for_a_cup_is_still_found_by_its_colour():
    """Under noise a mug with its handle hidden is classified a cup: 'the green mug' falls back to the
    one green cup; with a real green mug there it is that one; with two green cups it is not guessed."""
    insts = [_inst(0, "cup", "green", "table_0", 0.0), _inst(1, "cup", "white", "table_1", 1.0),
             _inst(2, "pot", "brown", "table_1", 1.3)]
    insts[0].scores = {"category": {"cup": 0.99, "mug": 0.001}, "colour": {"green": 1.0}}
    assert find_object("the green mug", insts).instance.id == 0
    assert find_object("the brown basket", insts).instance.id == 2
    mug = _inst(3, "mug", "green", "table_1", 1.5)
    assert find_object("the green mug", [*insts, mug]).instance.id == 3
    twins = [insts[0], _inst(4, "cup", "green", "table_1", 1.6)]
    twins[1].scores = insts[0].scores
    with pytest.raises((AmbiguousQueryError, UnknownObjectError)):
        find_object("the green mug", twins)


def test_an_object_seen_in_one_view_is_tentative_and_answers_only_when_nothing_confirmed_does(room):
    """Remove the red cube's masks from every scan view but one (as when other objects hide it):
    fusion keeps it out of the instances but as a tentative instance at its true centre, labelled
    in that view's instance image; 'the red cube' then finds it, marked tentative; every other
    instance is fused as before."""
    import dataclasses

    scene, views, segs, gt = room["scene"], room["views"], room["segs"], room["gt"]
    m, _ = _match(scene, gt)
    k = next(k for k in m if gt[k]["name"] == "red_cube")
    cube = m[k]
    hits = []  # (view, mask index, pixels on the cube's instance)
    for vi, (img, seg) in enumerate(zip(scene.instance_images, segs, strict=True)):
        for j, mk in enumerate(seg.masks):
            on = int((img[np.asarray(mk.mask, bool)] == cube.id).sum())
            if on > 0.5 * np.asarray(mk.mask, bool).sum():
                hits.append((vi, j, on))
    assert len({v for v, _, _ in hits}) >= 2
    keep_view = max(hits, key=lambda h: h[2])[0]
    drop = {(v, j) for v, j, _ in hits if v != keep_view}
    cut = [dataclasses.replace(s, masks=[mk for j, mk in enumerate(s.masks) if (vi, j) not in drop])
           for vi, s in enumerate(segs)]
    one = fuse_views(views, cut)
    near = lambda insts: [i for i in insts if np.linalg.norm(i.centre - gt[k]["centre"]) < 0.03]  # noqa: E731
    assert not near(one.instances)
    (t,) = near(one.tentative)
    assert t.n_views == 1 and t.category == "cube" and t.colour == "red"
    assert t.id >= len(one.instances) and (one.instance_images[keep_view] == t.id).sum() > 20
    assert len(one.instances) == len(scene.instances) - 1
    r = find_object("the red cube", one)
    assert r.tentative and r.instance is t and r.subscene == gt[k]["table"]
    assert not find_object("the red cube", scene).tentative  # seen in several views: a confirmed answer


def test_tentative_instances_are_the_fallback_never_a_rival():
    from tamma_lerobot.perception.semantics import SceneSemantics

    confirmed = [_inst(0, "cube", "red", "table_0", 0.0), _inst(1, "basket", "brown", "table_1", 1.0)]
    tentative = [_inst(5, "cube", "yellow", "table_0", 0.2), _inst(6, "bottle", "green", "shelf", 2.0),
                 _inst(7, "cup", "blue", "table_1", 1.2), _inst(8, "cup", "blue", "table_0", 0.3),
                 _inst(9, "cube", "red", "table_0", 0.05)]
    for t in tentative:
        t.n_views = 1
    subs = {"table_0": {"centre": (0, 0, 0.75), "n_views": 4}, "table_1": {"centre": (1, 0, 0.75), "n_views": 4},
            "shelf": {"centre": None, "n_views": 0}}  # no shelf view had depth at its centre pixel
    scene = SceneSemantics(confirmed, [], [], subs, tentative=tentative)
    r = find_object("the yellow cube", scene)
    assert r.tentative and r.instance.id == 5 and r.subscene == "table_0"
    # a confirmed answer wins: the one-view red cube beside it is not a second candidate
    r = find_object("the red cube", scene)
    assert r.instance.id == 0 and not r.tentative
    # a subscene the scan covered exists even when nothing confirmed stands on it
    assert find_object("the green bottle on the shelf", scene).instance.id == 6
    with pytest.raises(UnknownObjectError, match="nothing in the scene is a purple cube") as e:
        find_object("the purple cube", scene)
    assert "yellow" not in str(e.value)  # the message lists what was confirmed
    # two tentative blue cups: no guess, and the answer is the confirmed search's, not "ambiguous"
    with pytest.raises(UnknownObjectError, match="nothing in the scene is a blue cup"):
        find_object("the blue cup", scene)
    assert find_object("the blue cup on table_1", scene).instance.id == 7
    t = resolve_instruction("Tidy up table_0 with the brown basket", scene)
    assert {i.id for i in t["objects"]} == {0, 5, 9}
    assert resolve_instruction("Move the green bottle on the shelf to the brown basket", scene)["object"].tentative


def test_a_one_view_copy_of_a_confirmed_object_is_not_kept_but_an_object_in_a_basket_is():
    """Depth noise in one view makes a shifted second copy of an object (seeds 103 and 108: a bottle
    2 mm and a cup 2.4 cm from the confirmed one): fusion must not keep it as a tentative object (a
    tidy-up would try to pick it up). A real object seen once stands beside the others, or in a
    container of another colour."""
    from tamma_lerobot.perception.semantics import _copy_of, _Track

    def track(centre, half=0.02, n=200):
        t = _Track(0.005)
        pts = np.asarray(centre, float) + np.random.default_rng(0).uniform(-half, half, (n, 3))
        t.add(0, 0, pts, np.zeros((n, 3)))
        return t

    cube, cube_t = _inst(0, "cube", "red", "table_0", 0.0), track([0.0, 0.0, 0.75])
    cube.extent = np.array([0.05, 0.05, 0.05])
    basket, basket_t = _inst(1, "basket", "brown", "table_0", 1.0), track([1.0, 0.0, 0.75], 0.1)
    basket.extent, basket.yaw = np.array([0.30, 0.22, 0.12]), 0.3
    near = _inst(2, "cube", "red", "table_0", 0.035)  # 3.5 cm from the cube: over its footprint + 1.5 cm
    apart = _inst(3, "cube", "yellow", "table_0", 0.07)  # beside it (the one the toy car hid)
    inside = _inst(4, "cube", "yellow", "table_0", 1.08)
    brown = _inst(5, "cube", "brown", "table_0", 1.08)  # the basket's colour: a piece of its wall
    far_t = lambda x: track([x, 0.0, 0.75], 0.01)  # noqa: E731
    assert _copy_of(near, far_t(0.035), cube, cube_t, 0.015, 0.3)
    assert not _copy_of(apart, far_t(0.07), cube, cube_t, 0.015, 0.3)
    assert not _copy_of(inside, far_t(1.08), basket, basket_t, 0.015, 0.3)
    assert _copy_of(brown, far_t(1.08), basket, basket_t, 0.015, 0.3)
    # most of its points on the confirmed object's: a copy wherever its centre came out
    assert _copy_of(apart, track([0.0, 0.0, 0.75], 0.015), cube, cube_t, 0.015, 0.3)


def _station_errors(views, rng, sigma_m=0.025, sigma_deg=1.2):
    """Copies of ``views`` whose camera poses carry one planar localisation error per base station
    (the scan's views from one base pose share it), as a SLAM base gives them."""
    import copy
    import math

    from tamma_lerobot.geometry.transforms import se2_to_T

    errs, out = {}, []
    for v in views:
        key = tuple(np.round(v.meta.get("base_pose", (0.0, 0.0, 0.0)), 3))
        if key not in errs:
            e = rng.normal(0.0, 1.0, 3) * [sigma_m, sigma_m, math.radians(sigma_deg)]
            bx, by = key[0], key[1]  # turn about the base, then shift
            errs[key] = se2_to_T(bx + e[0], by + e[1], e[2]) @ np.linalg.inv(se2_to_T(bx, by, 0.0))
        w = copy.copy(v)
        w.T_map_cam = errs[key] @ np.asarray(v.T_map_cam, float)
        out.append(w)
    return out, len(errs)


def test_one_object_placed_twice_by_the_stations_localisation_errors_is_fused_once(room):
    """Scan stations whose poses disagree by a Hermes-class base's errors place one object in two
    spots a few cm apart, as two instances of one colour and category. Fusion with the spread those
    errors allow (``station_spread_m``) joins them; on exact poses it changes nothing."""
    from tamma_lerobot.perception.semantics import station_spread_m

    views, segs = room["views"], room["segs"]
    spread = station_spread_m(0.025, 1.2)
    exact = fuse_views(views, segs, station_spread_m=spread)
    assert sorted(i.label() for i in exact.instances) == sorted(i.label() for i in room["scene"].instances)

    def copies(scene) -> int:
        labels = [(i.category, i.colour, i.subscene) for i in scene.instances]
        return len(labels) - len(set(labels))

    base = copies(room["scene"])  # same-looking objects the room really holds twice
    before, after, n_st = [], [], 0
    for seed in range(3):
        noisy, n_st = _station_errors(views, np.random.default_rng(seed))
        before.append(copies(fuse_views(noisy, segs)) - base)
        after.append(copies(fuse_views(noisy, segs, station_spread_m=spread)) - base)
    assert n_st >= 4
    assert sum(before) >= 5, before  # the errors do make copies (1, 3 and 3 pairs on these seeds)
    # joined where no view saw two: at most half of them remain (0, 1 and 2 measured), never more
    assert all(a <= b for a, b in zip(after, before, strict=True)) and sum(after) <= sum(before) / 2, (before, after)


def test_registering_the_stations_by_their_objects_undoes_their_localisation_errors(room):
    """``perception.register``: each station's planar error estimated from the objects the stations
    share brings their disagreement from centimetres to millimetres, fusion then finds each object
    once, and on exact poses nothing is corrected."""
    import copy

    from tamma_lerobot.perception.register import apply_corrections, register_stations
    from tamma_lerobot.perception.semantics import station_spread_m

    views, segs = room["views"], room["segs"]
    spread = station_spread_m(0.025, 1.2)
    corr, rep = register_stations(views, segs, spread, 0.025, 1.2, fuse=fuse_views)
    assert corr == {} and "already agree" in rep["skipped"] and rep["median_before_mm"] < 5.0, rep
    labels = lambda s: [(i.category, i.colour, i.subscene) for i in s.instances]  # noqa: E731
    for seed in range(2):
        noisy, _ = _station_errors(views, np.random.default_rng(seed))
        corr, rep = register_stations(noisy, segs, spread, 0.025, 1.2, fuse=fuse_views)
        assert rep["median_before_mm"] > 30.0 and rep["median_after_mm"] < 5.0, rep
        fixed = [copy.copy(v) for v in noisy]
        assert apply_corrections(fixed, corr) == sum(1 for v in views if v.subscene != "room")
        # each station's camera moved back towards its true pose (up to one shift of the whole table)
        for sub in {v.subscene for v in views if v.subscene != "room"}:
            idx = [i for i, v in enumerate(views) if v.subscene == sub]
            d0 = np.array([noisy[i].T_map_cam[:2, 3] - views[i].T_map_cam[:2, 3] for i in idx])
            d1 = np.array([fixed[i].T_map_cam[:2, 3] - views[i].T_map_cam[:2, 3] for i in idx])
            spread0 = np.linalg.norm(d0 - d0.mean(0), axis=1).mean()
            spread1 = np.linalg.norm(d1 - d1.mean(0), axis=1).mean()
            assert spread1 < 0.5 * spread0, (sub, spread0, spread1)
        sem = fuse_views(fixed, segs, station_spread_m=spread)
        assert len(labels(sem)) - len(set(labels(sem))) == len(labels(room["scene"])) - len(set(labels(room["scene"])))


def test_of_two_exact_matches_the_far_likelier_is_taken_and_equals_stay_ambiguous():
    """A green bottle seen only in its lower half is named a cup with P(cup) 0.59 beside the real green
    cup (0.94): still refused (ratio 1.6 < 3). A pot fragment that barely won "cup" (0.29) does not
    make the well-seen red cup (0.96) ambiguous. Two cups the scores cannot tell apart stay ambiguous."""
    cup = _inst(0, "cup", "red", "table_0", 0.0)
    cup.scores = {"category": {"cup": 0.96, "mug": 0.01}, "colour": {"red": 1.0}}
    frag = _inst(1, "cup", "red", "table_0", 0.4)
    frag.scores = {"category": {"cup": 0.29, "bowl": 0.27, "toy": 0.24}, "colour": {"red": 0.61, "black": 0.38}}
    r = find_object("the red cup", [frag, cup])
    assert r.instance.id == 0 and r.exact and r.score == pytest.approx(0.96)
    bottle = _inst(2, "cup", "red", "table_1", 1.0)
    bottle.scores = {"category": {"cup": 0.59, "toy": 0.40}, "colour": {"red": 1.0}}
    with pytest.raises(AmbiguousQueryError) as e:
        find_object("the red cup", [cup, bottle])
    assert {c.id for c in e.value.candidates} == {0, 2}
    no_scores = [_inst(3, "cup", "red", "table_0", 0.0), _inst(4, "cup", "red", "table_1", 1.0)]
    for i in no_scores:
        i.scores = {}
    with pytest.raises(AmbiguousQueryError):
        find_object("the red cup", no_scores)


def test_a_mug_named_a_cup_beside_a_cup_is_told_by_its_score_for_mug():
    """Two purple "cups" on one table, one a mug whose handle no scan view showed: its category
    score for mug (0.12) is what a mug named a cup scores (dev rooms 300-339: 0.044-0.47), the cup's
    (0.01) what a cup scores (<= 0.04). "purple cup" takes the cup, "purple mug" the mug. Two real
    cups stay ambiguous for "purple cup", and "purple mug" finds neither."""
    from tamma_lerobot.perception.query import SIBLING_EVIDENCE

    cup = _inst(0, "cup", "purple", "table_0", 0.0)
    cup.scores = {"category": {"cup": 0.97, "mug": 0.01, "toy": 0.02}, "colour": {"purple": 1.0}}
    mug = _inst(1, "cup", "purple", "table_0", 0.3)
    mug.scores = {"category": {"cup": 0.86, "mug": 0.12, "toy": 0.02}, "colour": {"purple": 1.0}}
    assert 0.01 < SIBLING_EVIDENCE <= 0.12
    assert find_object("the purple cup", [mug, cup]).instance.id == 0
    assert find_object("the purple mug", [cup, mug]).instance.id == 1
    other = _inst(2, "cup", "purple", "table_0", 0.6)
    other.scores = {"category": {"cup": 0.98, "mug": 0.02}, "colour": {"purple": 1.0}}
    with pytest.raises(AmbiguousQueryError):
        find_object("the purple cup", [cup, other])
    with pytest.raises(UnknownObjectError):
        find_object("the purple mug", [cup, other])
    # a weaker sign of a mug (0.06, below the soft match's 0.08) still tells it from the cup
    faint = _inst(4, "cup", "purple", "table_0", 1.2)
    faint.scores = {"category": {"cup": 0.93, "mug": 0.06}, "colour": {"purple": 1.0}}
    assert find_object("the purple mug", [cup, faint]).instance.id == 4
    # two that both may be mugs: neither is told apart
    mug2 = _inst(3, "cup", "purple", "table_0", 0.9)
    mug2.scores = {"category": {"cup": 0.8, "mug": 0.2}, "colour": {"purple": 1.0}}
    with pytest.raises(AmbiguousQueryError):
        find_object("the purple mug", [cup, mug, mug2])
    with pytest.raises(AmbiguousQueryError):
        find_object("the purple cup", [mug, mug2])


def test_an_object_s_shape_comes_from_its_near_sightings_when_they_give_enough_of_it():
    """Dev stack room 611 with the policy's pose errors: three views of another table, metres away,
    saw a 5 cm cube as a blob 20 cm wide and 3 cm taller; fused with the two near views, the cube
    came out 11 x 5 x 8 cm and was named a toy. The shape is now taken from the near sightings alone
    when they give at least NEAR_SHARE_MIN of the points (the far ones still vote for the table)."""
    import types

    from tamma_lerobot.perception import semantics as S

    rng = np.random.default_rng(0)
    cube = rng.uniform(-0.025, 0.025, (600, 3)) + [1.0, 1.0, 0.725]  # a 5 cm cube on a 0.70 m table
    blob = rng.uniform([-0.10, -0.03, -0.03], [0.10, 0.03, 0.06], (400, 3)) + [1.0, 1.0, 0.725]
    views = [types.SimpleNamespace(subscene=s) for s in ("table_a", "table_a", "table_b")]
    aim = {"table_a": np.array([1.2, 1.1, 0.7]), "table_b": np.array([3.5, 1.0, 0.7])}
    grey = np.full((600, 3), 120)

    def track(parts):
        tr = S._Track(0.005)
        for v, pts in parts:
            tr.add(v, 0, pts, grey[: len(pts)])
        return tr

    tr = track([(0, cube[:300]), (1, cube[300:]), (2, blob)])
    near = S._near_sightings(tr, views, aim)
    assert [v for v, _ in near.members] == [0, 1]
    span = lambda t: np.ptp(t.centres(), axis=0)  # noqa: E731
    assert (span(near) < 0.052).all() and span(tr)[0] > 0.19  # the cube alone, or smeared by the blob
    few = track([(0, cube[:40]), (2, blob)])  # the near view gives under a fifth: all of it counts
    assert S._near_sightings(few, views, aim) is few
    far = track([(2, blob)])
    assert S._near_sightings(far, views, aim) is far
