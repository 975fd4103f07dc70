"""Achromatic names on simulator renders: every object of a generated room painted grey, seen by the
scan's views, named by the classical segmenter. A grey top face in full light is as bright as a white
side face, so the value alone named most flat grey objects (plates, cubes) white; the name divides
each pixel's value by the light its surface's orientation gets (``classical.achromatic_name``)."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.mujoco


def _named(colour: str, use_orientation: bool) -> tuple[int, int]:
    from tamma_lerobot.perception.segmentation import classical
    from tamma_lerobot.sim.tamma_room import TammaRoomSim
    from tamma_lerobot.sim.tamma_room.appearance import paint_objects
    from tamma_lerobot.sim.tamma_room.scan import sim_scan

    # dev seed 204 of the three-table generated room, train-split objects (the chart's constants
    # were measured on dev rooms 200-202)
    sim = TammaRoomSim(layout="tables_3", seed=204, width=160, height=120, max_render_size=(320, 240),
                       objects="families", split="train")
    try:
        assert paint_objects(sim, colour) > 10
        views = sim_scan(sim, n_views=6, room_views=0, size=(320, 240), subscenes=["table_0", "table_1"])
        seg = classical.ClassicalSegmenter()
        ok = n = 0
        for v in views:
            labels = sim.segmentation(v.T_map_cam, size=(320, 240))
            names = labels["label_names"]
            for m in seg.segment(v).masks:
                lab = np.bincount(labels["labels"][m.mask], minlength=len(names)).argmax()
                spec = sim.object_specs.get(names[lab])
                # a sponge's green scourer, a car's white cabin: not the painted colour's to name
                if spec is None or spec.category in ("sponge", "toy") or m.mask.sum() < 60:
                    continue
                if use_orientation:
                    name = m.colour
                else:
                    name = classical.colour_name(classical.colour_scores(np.asarray(v.rgb)[m.mask]))
                ok += name == colour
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
