"""End to end through LeRobot's installed console scripts, with no discover_packages_path flag:
record with our recorder, train with lerobot-train, evaluate with lerobot-eval."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent


def run(args, cwd):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"{args[0]} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


def test_plugin_types_visible_to_installed_clis(tmp_path):
    # The CLIs' --help lists registered choices only after the plugin scan imported us.
    out = run([str(BIN / "lerobot-train"), "--help"], tmp_path).stdout
    assert "dp3" in out
    out = run([str(BIN / "lerobot-eval"), "--help"], tmp_path).stdout
    assert "metaworld_pc" in out


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("rec") / "ds"
    run(
        [str(BIN / "tamma-record-metaworld"), "--task", "door-open-v3", "--episodes", "2", "--root", str(root),
         "--no-video"],
        root.parent,
    )
    return root


def test_train_then_eval_with_lerobot_clis(recorded, tmp_path):
    out = tmp_path / "train"
    run(
        [
            str(BIN / "lerobot-train"),
            "--policy.type=dp3",
            "--policy.preset=simple",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--dataset.repo_id=local/metaworld_door-open-v3",
            f"--dataset.root={recorded}",
            "--steps=3",
            "--batch_size=8",
            "--num_workers=0",
            "--save_freq=3",
            "--wandb.enable=false",
            f"--output_dir={out}",
        ],
        tmp_path,
    )
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    assert (ckpt / "model.safetensors").exists()
    assert (ckpt / "policy_preprocessor.json").exists()
    assert json.loads((ckpt / "config.json").read_text())["type"] == "dp3"

    eval_dir = tmp_path / "eval"
    run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={ckpt}",
            "--policy.device=cpu",
            "--env.type=metaworld_pc",
            "--env.task=door-open-v3",
            "--env.episode_length=16",
            "--eval.n_episodes=2",
            "--eval.batch_size=2",
            "--eval.use_async_envs=false",
            "--seed=1000",
            f"--output_dir={eval_dir}",
        ],
        tmp_path,
    )
    info = json.loads((eval_dir / "eval_info.json").read_text())
    overall = info["overall"]
    assert overall["n_episodes"] == 2
    assert 0.0 <= overall["pc_success"] <= 100.0
    assert list(eval_dir.rglob("*.mp4")), "lerobot-eval wrote no video"
