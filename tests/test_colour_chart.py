"""Achromatic names on simulator renders: every object of a generated room painted grey, seen by the
scan's views, named by the classical segmenter. A grey top face in full light is as bright as a white
side face, so the value alone named most flat grey objects (plates, cubes) white; the name divides
each pixel's value by the light its surface's orientation gets (``classical.achromatic_name``)."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.mujoco


def _named(colour: str | None, use_orientation: bool, seed: int = 204, categories=None,
           subscenes=("table_0", "table_1"), n_views: int = 6) -> tuple[int, int]:
    """(views whose mask of an object is named its colour, such views): every object painted
    ``colour`` (None: as they are), the masks of ``categories`` (default: all but sponges and toys,
    whose scourer or cabin is not painted)."""
    from tamma_lerobot.perception.segmentation import classical
    from tamma_lerobot.sim.tamma_room import TammaRoomSim
    from tamma_lerobot.sim.tamma_room.appearance import paint_objects
    from tamma_lerobot.sim.tamma_room.scan import sim_scan

    # dev seed 204 of the three-table generated room, train-split objects (the chart's constants
    # were measured on dev rooms 200-202)
    sim = TammaRoomSim(layout="tables_3", seed=seed, width=160, height=120, max_render_size=(320, 240),
                       objects="families", split="train")
    try:
        if colour is not None:
            assert paint_objects(sim, colour) > 10
        views = sim_scan(sim, n_views=n_views, room_views=0, size=(320, 240), subscenes=list(subscenes))
        seg = classical.ClassicalSegmenter()
        ok = n = 0
        for v in views:
            labels = sim.view_segmentation(v)
            names = labels["label_names"]
            for m in seg.segment(v).masks:
                lab = np.bincount(labels["labels"][m.mask], minlength=len(names)).argmax()
                spec = sim.object_specs.get(names[lab])
                if spec is None or m.mask.sum() < 60:
                    continue
                if (spec.category not in categories) if categories else spec.category in ("sponge", "toy"):
                    continue
                if use_orientation:
                    name = m.colour
                else:
                    name = classical.colour_name(classical.colour_scores(np.asarray(v.rgb)[m.mask]))
                ok += name == (colour or spec.colour)
                n += 1
        return ok, n
    finally:
        sim.close()


def test_grey_objects_are_named_grey_whichever_way_they_face():
    ok, n = _named("grey", use_orientation=True)
    ok_value, _ = _named("grey", use_orientation=False)
    assert n >= 20
    assert ok >= 0.85 * n, f"{ok}/{n} grey views named grey"
    assert ok_value < 0.7 * n, "the value alone names these grey: the check would not tell the rules apart"


@pytest.mark.parametrize("colour", ["white", "black"])
def test_white_and_black_objects_keep_their_names(colour):
    ok, n = _named(colour, use_orientation=True)
    assert n >= 20 and ok >= 0.85 * n, f"{ok}/{n} {colour} views named {colour}"


def test_a_sponge_is_named_by_its_body_not_its_scourer():
    """The sponges of dev rooms 204 and 206 (blue, yellow and green bodies, a green scourer on top):
    named by their sides' hue, not the top's that fills most of a view from above (all pixels
    voting: 10 of 28 views right)."""
    tables = ("table_0", "table_1", "table_2")
    ok = n = ok_all = 0
    for seed in (204, 206):
        a, m = _named(None, use_orientation=True, seed=seed, categories=("sponge",), subscenes=tables, n_views=12)
        b, _ = _named(None, use_orientation=False, seed=seed, categories=("sponge",), subscenes=tables, n_views=12)
        ok, n, ok_all = ok + a, n + m, ok_all + b
    assert n >= 20 and ok >= 0.8 * n, f"{ok}/{n} sponge views named right"
    assert ok_all < 0.6 * n, "all pixels voting names these right: the check would not tell the rules apart"


def test_paint_objects_refuses_a_colour_outside_the_palette(room_sim):
    from tamma_lerobot.sim.tamma_room.appearance import paint_objects

    sim = room_sim("three_tables")
    with pytest.raises(ValueError, match="not a palette colour"):
        paint_objects(sim, "magenta")
