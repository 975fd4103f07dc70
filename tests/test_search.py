"""Searching the tables for an object the scan did not show (``perception.search``, the policy's
``_search``): where to look follows from what the scan saw, a search view adds only what the scene
lacks, and in a dev room whose scan never showed the asked cup the policy finds it with the wrist
camera and goes on with the task."""

import math
import numpy as np
import pytest

TABLE = {"name": "table_0", "centre": (1.0, 2.0), "size": (0.9, 0.6), "yaw": 0.4, "height": 0.7}


def _to_map(u, v, z):
    c, s = math.cos(TABLE["yaw"]), math.sin(TABLE["yaw"])
    return np.stack([TABLE["centre"][0] + u * c - v * s, TABLE["centre"][1] + u * s + v * c, z], -1)


def _top_points(hide=None, step=0.01):
    """The table top sampled every ``step`` in its own frame (u along its length), without the points
    in the box ``hide`` = (u0, u1, v0, v1) (what a tall object hid from every view)."""
    u, v = np.meshgrid(np.arange(-0.45, 0.45, step), np.arange(-0.3, 0.3, step), indexing="ij")
    u, v = u.ravel(), v.ravel()
    keep = np.ones(len(u), bool)
    if hide is not None:
        keep = ~((u >= hide[0]) & (u < hide[1]) & (v >= hide[2]) & (v < hide[3]))
    return _to_map(u[keep], v[keep], np.full(keep.sum(), TABLE["height"]))


def _instance(u, v, size, iid=0, table="table_0"):
    from tamma_lerobot.perception.semantics import ObjectInstance

    centre = _to_map(np.array(u), np.array(v), np.array(TABLE["height"] + size[2] / 2))
    return ObjectInstance(id=iid, category="cube", colour="red", centre=centre, points=centre[None], extent=np.asarray(size, float),
                          subscene=table, n_views=1, scores={}, yaw=TABLE["yaw"])


def test_an_unseen_patch_is_a_spot_and_a_seen_table_has_none():
    from tamma_lerobot.perception.search import search_spots

    assert search_spots(_top_points(), TABLE, []) == []
    # a 12 x 9 cm patch nothing saw (behind a pot, say): one spot, aimed at its middle on the top
    pts = _top_points(hide=(0.10, 0.22, -0.05, 0.04))
    spots = search_spots(pts, TABLE, [])
    assert len(spots) == 1
    sp = spots[0]
    want = _to_map(np.array(0.16), np.array(-0.005), np.array(TABLE["height"]))
    assert np.linalg.norm(sp.aim - want) < 0.03 and sp.table == "table_0" and sp.stray == 0
    # the cells wholly inside the patch (those it cuts hold some of the top's points)
    assert 0.4 * 0.12 * 0.09 <= sp.area_m2 <= 0.12 * 0.09 and sp.hidden == round(sp.area_m2 / 0.03**2)


def test_what_an_instance_covers_is_no_spot_and_stray_points_are():
    from tamma_lerobot.perception.search import search_spots

    # the patch lies under a fused instance's footprint: its object hid it, nothing to search
    pts = _top_points(hide=(0.10, 0.22, -0.05, 0.04))
    assert search_spots(pts, TABLE, [_instance(0.16, -0.005, (0.14, 0.11, 0.1))]) == []
    # an instance on another table explains nothing here
    assert len(search_spots(pts, TABLE, [_instance(0.16, -0.005, (0.14, 0.11, 0.1), table="table_1")])) == 1
    # a few points 3 cm above the top that fused into no instance (a small cube barely seen): a spot
    # of stray cells, first of the list although smaller than the unseen patch
    blob = _to_map(np.full(6, -0.30), np.linspace(0.10, 0.11, 6), np.full(6, TABLE["height"] + 0.03))
    spots = search_spots(np.concatenate([pts, blob]), TABLE, [])
    assert len(spots) == 2 and spots[0].stray >= 1 and spots[1].stray == 0
    assert np.linalg.norm(spots[0].aim[:2] - blob[0, :2]) < 0.04
    # under an instance the same points are that instance's
    assert all(sp.stray == 0 for sp in search_spots(np.concatenate([pts, blob]), TABLE,
                                                    [_instance(-0.30, 0.105, (0.05, 0.05, 0.05))]))


def test_a_long_unseen_strip_is_cut_into_view_sized_spots():
    from tamma_lerobot.perception.search import search_spots

    pts = _top_points(hide=(-0.40, 0.40, 0.0, 0.06))  # 80 cm along the table's length, 6 cm across
    spots = search_spots(pts, TABLE, [])
    # the strip's inner cells span ~75 cm: three pieces, each within a view's span, none overlapping
    assert len(spots) == 3
    along = sorted(float((sp.aim[:2] - _to_map(np.array(0.0), np.array(0.03), np.array(0.0))[:2])
                         @ [math.cos(TABLE["yaw"]), math.sin(TABLE["yaw"])]) for sp in spots)
    assert np.allclose(np.diff(along), 0.75 / 3, atol=0.03)  # evenly along it
    assert all(sp.hidden * 0.03**2 == pytest.approx(sp.area_m2) for sp in spots)


def test_a_search_view_adds_only_what_the_scene_lacks():
    from tamma_lerobot.perception.search import new_instances

    scene = [_instance(0.0, 0.0, (0.10, 0.08, 0.1), iid=3), _instance(0.3, 0.1, (0.06, 0.06, 0.09), iid=7)]
    seen_again = _instance(0.02, 0.01, (0.10, 0.08, 0.1), iid=0)  # the first object, seen again
    new = _instance(-0.25, -0.15, (0.05, 0.05, 0.05), iid=1)
    other_table = _instance(0.0, 0.0, (0.05, 0.05, 0.05), iid=2, table="table_1")
    added = new_instances([seen_again, new, other_table], scene, first_id=8)
    assert [a.id for a in added] == [8, 9]
    assert np.allclose(added[0].centre, new.centre) and added[1].subscene == "table_1"


def test_the_search_looks_at_stray_points_first_then_the_nearest_table_and_never_twice_at_one_spot():
    from tamma_lerobot.perception.search import SearchSpot
    from tamma_lerobot.policies.tamma.pipeline import next_spot

    def spot(table, x, y, area):
        return SearchSpot(table, np.array([x, y, 0.7]), area, 1, 0)

    spots = [spot("far", 5.0, 0.0, 0.05), spot("near", 1.0, 0.0, 0.01), spot("near", 1.2, 0.3, 0.005)]
    assert next_spot(spots, (0.0, 0.0, 0.0)).aim[0] == 1.0  # the near table, its largest spot
    assert next_spot(spots, (0.0, 0.0, 0.0), tried=[np.array([1.0, 0.0])]).aim[1] == 0.3
    tried = [np.array([1.0, 0.0]), np.array([1.2, 0.3])]
    assert next_spot(spots, (0.0, 0.0, 0.0), tried=tried).table == "far"
    assert next_spot(spots, (0.0, 0.0, 0.0), tried=tried + [np.array([5.05, 0.0])]) is None
    # points that fused into no instance are something there: such a spot first, however far
    stray = SearchSpot("far", np.array([5.0, 1.0, 0.7]), 0.001, 0, 2)
    assert next_spot([*spots, stray], (0.0, 0.0, 0.0)) is stray
    assert next_spot([*spots, stray], (0.0, 0.0, 0.0), tried=[stray.aim]).aim[0] == 1.0


@pytest.mark.mujoco
@pytest.mark.timeout(900)
def test_the_policy_finds_a_sponge_the_scan_never_showed(tmp_path):
    """Dev room 312 (train split, three tables, the bench's scan: D435 noise, 12 views per table at
    320x240): the yellow sponge lies behind the brown basket and no scan view shows a pixel of it
    (one of the two such objects of the recognition bench's dev rooms 300-339), so the query finds
    no yellow sponge. The policy looks where the scan did not show table_1, finds it (on the 2nd
    look) and resolves the task to the new instance."""
    from helpers import run_policy_episode

    from tamma_lerobot.envs.tamma_room import TammaRoomEnv
    from tamma_lerobot.policies.tamma.configuration_tamma import TammaConfig

    env = TammaRoomEnv(task="pick_place", layout="tables_3", width=160, height=120, scan_width=320, scan_height=240,
                       scan_views=12, room_views=0, objects="families", object_split="train", rig="search_312",
                       noise=True, episode_length=3000)
    try:
        obs, _ = env.reset(seed=312)
        obj = next(o for o in env.sim.ground_truth_objects() if o["name"] == "yellow_sponge")
        cfg = TammaConfig(rig="search_312", templates="family", refine_iters=5, imagine=False,
                          cache_dir=str(tmp_path / "cache"))  # search_looks: the default (4)
        # stop once the task is resolved: what follows is the pick & place the other tests run
        link, reports = run_policy_episode(env, obs, cfg, "Put the yellow sponge on the green bowl",
                                           stop=lambda reps: bool(reps and reps[-1].get("task")))
    finally:
        env.close()
    assert link.error is None, link.error
    rep = reports[-1]
    search = rep["search"]
    assert search["found"] and rep["stage"] != "abort", rep.get("message")
    assert 1 <= len(search["looks"]) <= cfg.search_looks
    assert any("yellow sponge" in lk.get("added", []) for lk in search["looks"])
    assert rep["task"]["object"].startswith("yellow_sponge")
    coarse = np.asarray(rep["perception"]["coarse"][rep["task"]["object"]])
    assert np.hypot(*(coarse[:2] - np.asarray(obj["centre"])[:2])) < 0.03  # the sponge the search saw
