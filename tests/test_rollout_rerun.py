"""The rerun recording of a rollout can be read back with the expected entities and frames."""

import warnings

import torch

from tamma_lerobot.policies.dp3 import DP3Config, DP3Policy, make_dp3_pre_post_processors
from tamma_lerobot.viz.rollout_rerun import chunk_to_gripper_targets, record_rollout_rrd

from helpers import dp3_features


def test_chunk_integrates_displacements():
    import numpy as np

    tcp = np.array([0.0, 0.6, 0.2])
    chunk = np.array([[1.0, 0, 0, 0], [1.0, 0, 0, 0], [0, -2.0, 0, 1]])  # -2 is clipped to -1
    targets = chunk_to_gripper_targets(tcp, chunk, 0.01)
    np.testing.assert_allclose(targets[-1], [0.02, 0.59, 0.2])
    assert targets.shape == (4, 3)


def test_rollout_rrd_has_entities_and_frames(tmp_path):
    inputs, outputs = dp3_features(n_points=128)
    cfg = DP3Config(preset="simple", device="cpu", input_features=inputs, output_features=outputs,
                    down_dims=(32, 64, 128))
    policy = DP3Policy(cfg)
    stats = {
        "observation.pointcloud": {"min": torch.tensor([-0.6, 0.2, 0.0]), "max": torch.tensor([0.6, 1.1, 1.0])},
        "observation.state": {"min": -torch.ones(9), "max": torch.ones(9) * 1.5},
        "action": {"min": -torch.ones(4), "max": torch.ones(4)},
    }
    pre, post = make_dp3_pre_post_processors(cfg, stats)
    for obj in (policy, pre, post):
        obj.save_pretrained(tmp_path / "ckpt")
    path = record_rollout_rrd(tmp_path / "ckpt", "door-open-v3", tmp_path / "r.rrd", n_points=128, max_steps=10)
    assert path.exists() and path.stat().st_size > 0

    import rerun as rr

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        schema = str(rr.recording.load_recording(str(path)).schema())
    for entity in ("/world/pointcloud", "/world/predicted_chunk", "/world/executed", "/world/camera"):
        assert entity in schema, entity
