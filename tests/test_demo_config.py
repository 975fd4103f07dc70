"""The main job's settings reach the recorder and lerobot-train (configs/demo.yaml -> tamma-demo)."""

from __future__ import annotations

import inspect
from pathlib import Path

from omegaconf import OmegaConf

from tamma_lerobot.datasets.record_metaworld import record_metaworld  # the real one, before patching
from tamma_lerobot.scripts import demo

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "demo.yaml"


def test_demo_config_reaches_the_recorder_and_lerobot_train(tmp_path, monkeypatch):
    cfg = OmegaConf.load(CONFIG)
    seen = {}

    def fake_record(**kw):
        seen["record"] = kw

    monkeypatch.setattr("tamma_lerobot.datasets.record_metaworld.record_metaworld", fake_record)
    monkeypatch.setattr(demo, "_run", lambda cmd, log: seen.setdefault("train", cmd))
    demo.record(cfg, tmp_path)
    demo.train(cfg, tmp_path, "local/x_pc", tmp_path / "pc")
    rec, cmd = seen["record"], seen["train"]
    assert rec["task"] == cfg.task and rec["n_episodes"] == cfg.record.episodes
    assert rec["post_success_steps"] == cfg.record.post_success_steps
    assert f"--steps={cfg.train.steps}" in cmd and "--policy.type=dp3" in cmd
    assert f"--policy.scheduler_decay_steps={cfg.train.scheduler_decay_steps}" in cmd
    # without the keys: LeRobot's defaults (10 steps after success, the cosine over --steps)
    del cfg.record["post_success_steps"], cfg.train["scheduler_decay_steps"]
    seen.clear()
    demo.record(cfg, tmp_path)
    demo.train(cfg, tmp_path, "local/x_pc", tmp_path / "pc")
    # left to the recorder, whose default is 10 steps after the first success
    assert "post_success_steps" not in seen["record"]
    assert inspect.signature(record_metaworld).parameters["post_success_steps"].default == 10
    assert not any(a.startswith("--policy.scheduler_decay_steps") for a in seen["train"])
