"""tamma-record-metaworld: expert demos into a loadable LeRobotDataset v3, interrupt-safe."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from tamma_lerobot.datasets import record_metaworld as rec  # noqa: E402

TASK = "door-open-v3"


def _load(root):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("local/x", root=root)


def _column(ds, key) -> np.ndarray:
    return np.stack([np.asarray(x) for x in ds.hf_dataset[key]])


def test_records_two_successful_episodes_with_video(tmp_path):
    root = tmp_path / "ds"
    summary = rec.record_metaworld(TASK, n_episodes=2, root=root, seed=0, video=True, progress=False)
    assert summary["episodes_kept"] == 2 and not summary["interrupted"]

    ds = _load(root)
    assert ds.num_episodes == 2 and ds.num_frames == summary["frames"]
    assert ds.meta.robot_type == "sawyer"
    feats = ds.meta.features
    assert tuple(feats["observation.pointcloud"]["shape"]) == (512, 3)
    assert tuple(feats["observation.state"]["shape"]) == (9,)
    assert tuple(feats["action"]["shape"]) == (4,)
    assert feats["observation.images.corner2"]["dtype"] == "video"
    actions = _column(ds, "action")
    assert actions.shape == (ds.num_frames, 4) and np.abs(actions).max() <= 1.0
    clouds = _column(ds, "observation.pointcloud")
    assert clouds.shape == (ds.num_frames, 512, 3) and clouds.dtype == np.float32

    frame = ds[0]
    assert tuple(frame["observation.images.corner2"].shape) == (3, 256, 256)
    assert frame["task"] == "Open a door with a revolving joint"

    side = json.loads((root / "meta" / "pointcloud.json").read_text())
    assert side["task"] == TASK and side["n_points"] == 512
    assert np.asarray(side["T_world_cam"]).shape == (4, 4)
    assert {"fx", "fy", "cx", "cy", "width", "height"} <= set(side["intrinsics"])
    assert side["seeds_kept"] == summary["seeds_kept"]


def test_interrupt_keeps_saved_episodes_and_finalizes(tmp_path, monkeypatch):
    real = rec._rollout_expert
    calls = {"n": 0}

    def interrupt_on_second(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(rec, "_rollout_expert", interrupt_on_second)
    root = tmp_path / "ds"
    summary = rec.record_metaworld(TASK, n_episodes=3, root=root, video=False, progress=False)
    assert summary["interrupted"] and summary["episodes_kept"] == 1
    ds = _load(root)
    assert ds.num_episodes == 1 and ds.num_frames == summary["frames"]
    assert (root / "meta" / "pointcloud.json").exists()


def test_failed_episodes_are_dropped_and_new_seeds_tried(tmp_path, monkeypatch):
    real = rec._rollout_expert

    def first_fails(env, policy, seed, **kwargs):
        ep = real(env, policy, seed, **kwargs)
        if seed == 0:
            ep.success = False
        return ep

    monkeypatch.setattr(rec, "_rollout_expert", first_fails)
    summary = rec.record_metaworld(TASK, n_episodes=1, root=tmp_path / "ds", video=False, progress=False)
    assert summary["dropped"] == 1 and summary["attempts"] == 2 and summary["seeds_kept"] == [1]
    assert _load(tmp_path / "ds").num_episodes == 1


def test_cli_refuses_non_empty_root(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("data")
    rc = rec.main(["--task", TASK, "--episodes", "1", "--root", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--overwrite" in err[0]
    assert (tmp_path / "keep.txt").exists()


def test_cli_rejects_unknown_task(tmp_path, capsys):
    rc = rec.main(["--task", "dor-open-v3", "--root", str(tmp_path / "ds")])
    assert rc == 2
    assert "unknown MetaWorld task" in capsys.readouterr().err


@pytest.mark.parametrize("n", [0])
def test_rejects_bad_episode_count(tmp_path, n):
    with pytest.raises(rec.RecordError, match="n_episodes"):
        rec.record_metaworld(TASK, n_episodes=n, root=tmp_path / "ds")


def test_post_success_steps_sets_the_demo_length():
    from tamma_lerobot.envs.metaworld_pc import MetaWorldPointCloudEnv, expert_policy

    env = MetaWorldPointCloudEnv(TASK, episode_length=200, terminate_on_success=False)
    try:
        policy = expert_policy(TASK)
        short = rec._rollout_expert(env, policy, 0, post_success_steps=3, video=False)
        assert short.success and len(short.frames) == short.first_success_step + 4
        # 200: the whole episode, as the DP3 authors' recorder keeps it
        whole = rec._rollout_expert(env, policy, 0, post_success_steps=200, video=False)
        assert whole.success and len(whole.frames) == 200
        assert whole.first_success_step == short.first_success_step  # same seed, same expert
    finally:
        env.close()
    with pytest.raises(rec.RecordError, match="post_success_steps"):
        rec.record_metaworld(TASK, n_episodes=1, root="unused", post_success_steps=-1)
