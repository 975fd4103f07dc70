"""The ARX5 desk workflow through LeRobot's installed CLIs with both sim backends, no flags beyond
a user's: lerobot-record -> tamma-add-pointclouds -> lerobot-train -> lerobot-eval and
lerobot-rollout; and a camera that fails mid-recording."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

BIN = Path(sys.executable).parent
CAM = "--robot.cameras={d435: {type: tamma_sim_rgbd, width: 160, height: 120, fps: 10}}"


def run(args, cwd, check=True):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    if check:
        assert proc.returncode == 0, f"{args[0]} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def record_args(root, episodes, extra=()):
    return [BIN / "lerobot-record", "--robot.type=tamma_arx5_follower", "--robot.task=drawer", "--robot.id=ci",
            CAM, "--teleop.type=tamma_arx5_leader", "--dataset.repo_id=local/desk_drawer",
            f"--dataset.root={root}", f"--dataset.num_episodes={episodes}", "--dataset.episode_time_s=10",
            "--dataset.reset_time_s=0", "--dataset.fps=10", "--dataset.push_to_hub=false",
            "--dataset.single_task=close the drawer", "--display_data=false", "--play_sounds=false", *extra]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("desk") / "rec"
    run(record_args(root, 2), root.parent)
    return root


def test_record_with_sim_leader_and_follower(recorded):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/desk_drawer", root=recorded)
    assert ds.meta.total_episodes == 2
    assert {"observation.images.d435", "observation.images.d435_depth", "observation.state", "action"} <= set(
        ds.meta.features)
    assert ds.meta.features["observation.state"]["names"][:2] == ["joint1.pos", "joint2.pos"]
    episodes = [json.loads(x) for x in (recorded / "meta" / "tamma_episodes.jsonl").read_text().splitlines()]
    assert [e["seed"] for e in episodes] == [0, 1] and all(e["success"] for e in episodes)
    cams = json.loads((recorded / "meta" / "cameras.json").read_text())
    assert cams["d435"]["intrinsics"]["width"] == 160 and np.asarray(cams["d435"]["T_base_cam"]).shape == (4, 4)
    # the scripted leader's actions are what the follower executed (after its safety clipping)
    item = ds[10]
    assert item["action"].shape == (7,) and item["observation.images.d435_depth"].shape == (1, 120, 160)


def test_pointclouds_train_eval_rollout(recorded, tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    pc = tmp_path / "pc"
    run([BIN / "tamma-add-pointclouds", "--root", recorded, "--repo-id", "local/desk_drawer", "--new-root", pc,
         "--n-points", "256"], tmp_path)
    ds = LeRobotDataset("local/desk_drawer_pc", root=pc)
    assert tuple(ds.meta.features["observation.pointcloud"]["shape"]) == (256, 3)
    assert not any(k.startswith("observation.images") for k in ds.meta.features)  # numbers only
    cloud = ds[3]["observation.pointcloud"].numpy()
    from tamma_lerobot.envs.arx5_desk import DESK_CROP_MAX, DESK_CROP_MIN

    assert (cloud >= np.asarray(DESK_CROP_MIN) - 1e-6).all() and (cloud <= np.asarray(DESK_CROP_MAX) + 1e-6).all()

    train = tmp_path / "train"
    run([BIN / "lerobot-train", "--policy.type=dp3", "--policy.preset=simple", "--policy.device=cpu",
         "--policy.push_to_hub=false", "--dataset.repo_id=local/desk_drawer_pc", f"--dataset.root={pc}",
         "--steps=2", "--batch_size=4", "--num_workers=0", "--save_freq=2", "--wandb.enable=false",
         f"--output_dir={train}"], tmp_path)
    ckpt = train / "checkpoints" / "last" / "pretrained_model"
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["pointcloud_from_depth"]["depth_key"] == "observation.images.d435_depth"

    out = tmp_path / "eval"
    run([BIN / "lerobot-eval", f"--policy.path={ckpt}", "--policy.device=cpu", "--env.type=tamma_arx5_desk",
         "--env.task=drawer", "--env.width=160", "--env.height=120", "--env.n_points=256", "--env.episode_length=12",
         "--eval.n_episodes=1", "--eval.batch_size=1", "--eval.use_async_envs=false", f"--output_dir={out}"], tmp_path)
    info = json.loads((out / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 1 and "pc_success" in info["overall"]

    # on the (sim) robot: the checkpoint's preprocessor turns d435_depth into the cloud
    proc = run([BIN / "lerobot-rollout", "--strategy.type=base", f"--policy.path={ckpt}",
                "--robot.type=tamma_arx5_follower", "--robot.task=drawer", CAM, "--task=close the drawer",
                "--duration=2", "--fps=10", "--device=cpu"], tmp_path)
    assert "Rollout finished" in proc.stdout + proc.stderr


def test_camera_failure_mid_recording_keeps_saved_episodes(tmp_path):
    """The camera times out during episode 2: the arm is damped, the error names the camera, and
    episode 1 stays on disk in a dataset LeRobot loads; ``--resume=true`` then continues with the
    next scene, not the first one again."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "rec"
    cam = "--robot.cameras={d435: {type: tamma_sim_rgbd, width: 160, height: 120, fps: 10, fault_after_reads: 200}}"
    args = record_args(root, 3)
    args[args.index(CAM)] = cam
    proc = run(args, tmp_path, check=False)
    assert proc.returncode != 0
    log = proc.stdout + proc.stderr
    assert "camera 'd435'" in log and "damping mode" in log
    ds = LeRobotDataset("local/desk_drawer", root=root)
    assert ds.meta.total_episodes == 1 and len(ds) == ds.meta.total_frames > 0

    run(record_args(root, 1, ["--resume=true"]), tmp_path)
    ds = LeRobotDataset("local/desk_drawer", root=root)
    assert ds.meta.total_episodes == 2
    episodes = [json.loads(x) for x in (root / "meta" / "tamma_episodes.jsonl").read_text().splitlines()]
    assert [(e["episode_index"], e["seed"]) for e in episodes] == [(0, 0), (1, 1)]
