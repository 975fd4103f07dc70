"""Generated rooms ``tables_<n>`` (``sim.tamma_room.scene``): n tables whose sizes, heights and poses
each seed draws, in a room of 20 m^2 per table (the paper's 200 m^2 for 10 subscenes), with obstacles
at the fixed rooms' density; every table keeps its gaps, stays reachable for the base, holds a family
object set that settles, and the base's map and fence cover the whole room."""

from __future__ import annotations

import collections
import math

import numpy as np
import pytest

from tamma_lerobot.sim.tamma_room import TammaRoomSim
from tamma_lerobot.sim.tamma_room import scene as S

W, H = 64, 48


@pytest.mark.parametrize("n", [3, 6, 10])
def test_generated_room_geometry(n):
    """Over 4 seeds: n tables with sizes and heights in their ranges, drawn anew per seed; the room's
    side from the area per table; every pair of footprints at least 0.8 m apart and each one's nearest
    within 4 m, 0.6 m off the walls; the obstacle counts in the area's ranges, every obstacle inside the
    room; every table's approach band at least half reachable from the start; a seed is its room."""
    half = 0.5 * math.sqrt(n * S.AREA_PER_SUBSCENE_M2)
    sizes = set()
    for seed in range(4):
        room, specs = S.sample_family_layout(f"tables_{n}", np.random.default_rng(seed), "test")
        spec = room.spec
        assert spec.room_half == pytest.approx(half) and len(spec.subscenes) == n == len(room.subscenes)
        for s in spec.subscenes:
            assert s.kind == "table"
            assert S.TABLE_LENGTH_RANGE_M[0] <= s.size[0] <= S.TABLE_LENGTH_RANGE_M[1]
            assert S.TABLE_DEPTH_RANGE_M[0] <= s.size[1] <= S.TABLE_DEPTH_RANGE_M[1]
            assert S.TABLE_HEIGHT_RANGE_M[0] <= s.height <= S.TABLE_HEIGHT_RANGE_M[1]
            sizes.add((s.size, s.height))
            foot = S.subscene_footprint(s, room.subscenes[s.name])
            assert np.all(np.abs(foot) <= half - S.GENERATED_WALL_GAP_M + 1e-9)
        G = S._gaps(spec.subscenes, room.subscenes)
        assert G.min() >= S.GENERATED_GAP_RANGE_M[0] and G.min(1).max() <= S.GENERATED_GAP_RANGE_M[1]
        area = (2 * half) ** 2
        kinds = collections.Counter(k.split("_")[0] for k in room.obstacles)
        assert round(S.BOXES_PER_M2[0] * area) <= kinds["box"] <= round(S.BOXES_PER_M2[1] * area)
        assert round(S.CHAIRS_PER_M2[0] * area) <= kinds["chair"] <= round(S.CHAIRS_PER_M2[1] * area)
        for x, y, _ in room.obstacles.values():
            assert abs(x) < half and abs(y) < half
        reach = S.base_reachability(spec, room.subscenes, room.obstacles)
        assert reach.pop("start_free") and min(reach.values()) >= S.MIN_REACHABLE_FRACTION
        assert {pl.subscene for pl in room.objects.values()} <= set(room.subscenes)
        assert all(s.params["split"] == "test" for s in specs.values())
        again, _ = S.sample_family_layout(f"tables_{n}", np.random.default_rng(seed), "test")
        assert again.subscenes == room.subscenes and again.spec == spec
    assert len(sizes) == 4 * n  # every table of every room its own size and height


def test_the_varying_layout_draws_three_to_six_tables():
    """``tables``: the number of tables is drawn per seed in 3..6 (every count turns up in 12 seeds), the
    room's size and its objects follow that number, and a seed is its room."""
    seen = set()
    for seed in range(12):
        room, specs = S.sample_family_layout("tables", np.random.default_rng(seed), "train")
        n = len(room.subscenes)
        seen.add(n)
        assert room.spec.room_half == pytest.approx(0.5 * math.sqrt(n * S.AREA_PER_SUBSCENE_M2))
        assert room.spec.name == f"tables_{n}"
        hi = sum(h for _, h in S.family_room("tables", room.spec).counts.values())
        assert len(specs) <= hi
        again, _ = S.sample_family_layout("tables", np.random.default_rng(seed), "train")
        assert again.subscenes == room.subscenes
    assert seen == {3, 4, 5, 6}


def test_generated_room_object_counts_scale_with_tables():
    """A 10-table room's ranges are the three-table room's per table times ten, capped by the palettes
    (every instance of a category has its own colour); one bottle; no anchors."""
    from tamma_lerobot.sim.tamma_room.families import COLOURS

    base, room = S.FAMILY_ROOMS["three_tables"].counts, S.family_room("tables_10")
    assert room.counts["bottle"] == (1, 1) and room.anchors == {}
    for c, (lo, hi) in room.counts.items():
        assert lo >= base[c][0] and hi >= base[c][1]
        assert hi <= min(len(p) for p in COLOURS[c].values())
    assert sum(hi for _, hi in room.counts.values()) > 1.5 * sum(hi for _, hi in base.values())
    assert S.family_room("three_tables") is S.FAMILY_ROOMS["three_tables"]


def test_generated_room_simulates_and_maps():
    """A 4-table test-split room builds, settles (objects stay on their tables, upright), puts its own
    tables in the ground truth; the base's map and the robot's fence span the whole room; another seed
    builds another room (other tables, other model)."""
    from tamma_lerobot.sim.tamma_room.base_map import sim_base_map

    sim = TammaRoomSim("tables_4", seed=3, width=W, height=H, objects="families", split="test")
    assert sim.room_half == pytest.approx(0.5 * math.sqrt(80))
    tables = {t["name"]: t for t in sim.ground_truth_tables()}
    assert set(tables) == {f"table_{i}" for i in range(4)}
    for s in sim.spec.subscenes:
        assert tables[s.name]["height"] == s.height and tables[s.name]["size"] == s.size
    before = {o["name"]: o for o in sim.ground_truth_objects()}
    assert before and all(o["table"] is not None for o in before.values())
    for _ in range(5):
        sim.step()
    for o in sim.ground_truth_objects():
        assert o["table"] == before[o["name"]]["table"] and o["T_map_obj"][2, 2] > 0.99, o["name"]
    grid = sim_base_map(sim)
    h = sim.room_half
    (x0, y0), (ny, nx) = grid.origin_xy, grid.occupied.shape
    assert x0 == pytest.approx(-h, abs=0.05) and y0 == pytest.approx(-h, abs=0.05)
    assert x0 + nx * grid.resolution >= h - 0.05 and y0 + ny * grid.resolution >= h - 0.05
    from tamma_lerobot.sim.tamma_room.robot_backend import SimMobileBackend

    backend = SimMobileBackend("three_tables", 0, 10.0, W, H, "test_generated_rooms")
    backend.sim = sim  # the robot's fence (room_bounds) of this room, not the fixed rooms' 6 m
    assert backend.room_bounds(margin=0.3) == pytest.approx((0.3 - h, 0.3 - h, h - 0.3, h - 0.3))
    model, spec = sim.model, sim.spec
    sim.reset(4)
    assert sim.model is not model and sim.spec != spec
    assert {t["name"] for t in sim.ground_truth_tables()} == {f"table_{i}" for i in range(4)}
    sim.close()


def test_generated_layout_errors():
    """Each wrong use is one sentence naming the fix: catalogue objects in a generated room, a table
    count outside 3..10, a name that is no layout; the env config says the same before any sim runs."""
    from tamma_lerobot.envs.tamma_room import TammaRoomEnvConfig, episode_seconds

    with pytest.raises(ValueError, match="objects='families'"):
        TammaRoomSim("tables_3", width=W, height=H)
    assert S.generated_tables("tables_7") == (7, 7) and S.generated_tables("tables") == (3, 6)
    assert S.generated_tables("three_tables") is None
    for bad in ("tables_11", "tables_2", "tables_x", "four_tables"):
        with pytest.raises(ValueError, match="tables_<n> with n in 3..10"):
            S.generated_tables(bad)
    with pytest.raises(ValueError, match="--env.objects=families"):
        TammaRoomEnvConfig(layout="tables_6")
    cfg = TammaRoomEnvConfig(layout="tables_6", objects="families", object_split="test")
    assert cfg.layout == "tables_6"
    # the episode's time grows with the room's side: the 200 m^2 room's side is 2.36 times the 36 m^2 one's
    assert episode_seconds("pick_place", "three_tables") == 240
    assert episode_seconds("pick_place", "tables_10") == pytest.approx(240 * math.sqrt(200) / 6)
    assert episode_seconds("pick_place", "tables_3") == 240 * math.sqrt(60) / 6
    assert episode_seconds("stack", "tables") == episode_seconds("stack", "tables_6")  # its largest room
