"""The policy's perception on a whole noisy room, as ``benchmarks/bench_tamma_recognition.py`` runs it
(D435-like noise, 12 scan views per table at 320x240, train-split family objects): dev room 328 has a
white bowl and a white cup that the scan sees from one side only. Before round bodies were fitted
by distance with a sloping wall, the bowl's near wall was a toy car beside a second bowl instance,
and the cup's a toy robot."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.mujoco


@pytest.fixture(scope="module")
def room328(tmp_path_factory):
    from tamma_lerobot import rig as rigs
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv
    from tamma_lerobot.policies.tamma.configuration_tamma import TammaConfig
    from tamma_lerobot.policies.tamma.perceive import Perception

    rig = "test_recognition_328"
    env = TammaRoomEnv(task="pick_place", layout="tables_3", width=160, height=120, scan_views=12, room_views=0,
                       noise=True, rig=rig, scan_width=320, scan_height=240, objects="families",
                       object_split="train")
    try:
        env.reset(seed=328)
        gt = {o["name"]: o for o in env.sim.ground_truth_objects() if o["table"]}
        p = Perception(TammaConfig(cache_dir=str(tmp_path_factory.mktemp("sem")), rig=rig, templates="family"))
        p.load_scan(rigs.get(rig, "scan"))
        yield gt, p.semantics
    finally:
        env.close()


def _near(sem, centre, r=0.08):
    return [i for i in [*sem.instances, *sem.tentative] if np.linalg.norm(np.asarray(i.centre)[:2] - centre[:2]) < r]


@pytest.mark.parametrize("name,noun", [("white_bowl", "bowl"), ("white_cup", "cup")])
def test_a_round_body_seen_from_one_side_is_one_instance_of_its_category(room328, name, noun):
    from tamma_lerobot.perception.query import find_object

    gt, sem = room328
    centre = np.asarray(gt[name]["centre"])
    near = _near(sem, centre)
    assert [i.description for i in near] == [f"white {noun}"], [(i.description, i.centre) for i in near]
    assert np.linalg.norm(np.asarray(near[0].centre)[:2] - centre[:2]) < 0.02
    res = find_object(f"the white {noun}", sem)
    assert np.linalg.norm(res.centre[:2] - centre[:2]) < 0.02
