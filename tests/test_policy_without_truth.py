"""The TaMMa policy knows categories, never instances: a whole episode in a room of unseen (test-split)
objects, with every way to the simulator's object definitions closed to the policy. The simulator
object published for the oracle raises on any use, and so do the catalogue and the families'
sampler. The env alone keeps the truth, to render the scan and to judge."""

import numpy as np
import pytest

pytestmark = [pytest.mark.mujoco, pytest.mark.timeout(900)]


class _Hidden:
    """What the policy would get if it asked for the simulator: nothing."""

    def __getattr__(self, name):
        raise AssertionError(f"the policy read the simulator's {name!r}")


def test_a_policy_episode_finishes_with_the_truth_hidden(tmp_path, monkeypatch):
    from helpers import run_policy_episode

    from tamma_lerobot import rig as rigs
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv
    from tamma_lerobot.sim.tamma_room import families
    from tamma_lerobot.sim.tamma_room import objects as room_objects
    from tamma_lerobot.policies.tamma.configuration_tamma import TammaConfig

    env = TammaRoomEnv(task="pick_place", width=64, height=48, scan_width=320, scan_height=240, scan_views=12,
                       room_views=0, objects="families", object_split="test", rig="hidden_truth",
                       episode_length=3000)
    try:
        obs, info = env.reset(seed=10000)
        # from here on the policy runs: the truth is the env's alone
        rigs.publish("hidden_truth", "room_sim", _Hidden())

        def closed(*a, **k):
            raise AssertionError("the policy read the simulator's object definitions")

        monkeypatch.setattr(room_objects, "catalogue", closed)
        monkeypatch.setattr(room_objects, "catalogue_template", closed)
        monkeypatch.setattr(families, "sample_instance", closed)
        monkeypatch.setattr(families, "sample_objects", closed)
        room_objects._by_category.cache_clear()
        cfg = TammaConfig(rig="hidden_truth", templates="family", refine_iters=5, imagine=False,
                          cache_dir=str(tmp_path / "cache"))
        link, reports = run_policy_episode(env, obs, cfg, info["instruction"])
    finally:
        env.close()
    assert link.error is None, link.error  # no AssertionError from a hidden accessor, no crash
    rep = reports[-1]
    assert rep["world"] == "perception" and rep["task"]["kind"] == "pick_place"
    assert rep["stage"] != "abort", rep  # it got past perception and the query to the arm and the base
    # the instruction named unseen objects, and the policy resolved them to perceived instances
    assert rep["task"]["object"].endswith(tuple("0123456789")) and "refined" in rep["perception"]
    # (room 10000 with these settings succeeds, 36 s on the 2-core machine; success is the benchmark's
    # to count, with its wall-clock planning budgets, not this test's)
