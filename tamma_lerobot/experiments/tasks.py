"""The hydra task functions behind ``tamma-exp train|eval|record|record-metaworld``.

Each turns the composed config into a plain dict, removes the ``experiment`` block (our own knobs;
LeRobot never sees it) and hands the rest to LeRobot through :mod:`tamma_lerobot.experiments.bridge`.
Every job writes ``run.json`` into its hydra output directory (overrides, status, wall time, where
its outputs are), which is what the sweep summary reads. Functions are module-level so that
hydra's submitit launcher can pickle them into Slurm (or local) jobs.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import subprocess
import time
import traceback
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from tamma_lerobot.experiments import bridge
from tamma_lerobot.experiments import config_tree  # noqa: F401  (registers the lerobot_default resolver)
from tamma_lerobot.experiments.metrics import record_train_metrics, summarize_metrics
from tamma_lerobot.experiments.summary import METRICS_FILE, RUN_RECORD
from tamma_lerobot.experiments.worker import accelerate_command

log = logging.getLogger(__name__)

LEROBOT_CONFIG_FILE = "lerobot_train_config.json"


class RunRecord:
    """``run.json`` of one job: written as "running" at the start, "done" or "failed" at the end
    (a failure is recorded, then re-raised so hydra and the shell see it)."""

    def __init__(self, run_dir: Path, kind: str):
        self.run_dir = run_dir
        hc = HydraConfig.get()
        self.data: dict[str, Any] = {
            "kind": kind,
            "job": hc.job.get("num"),
            "overrides": list(hc.overrides.task),
            "status": "running",
            "started": dt.datetime.now().isoformat(timespec="seconds"),
        }

    def write(self) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / RUN_RECORD).write_text(json.dumps(self.data, indent=2) + "\n")

    def __enter__(self) -> "RunRecord":
        self._t0 = time.perf_counter()
        self.write()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.data["wall_s"] = time.perf_counter() - self._t0
        if exc is None:
            self.data["status"] = "done"
        else:
            self.data["status"] = "failed"
            self.data["error"] = f"{exc_type.__name__}: {exc}"
            self.data["traceback"] = traceback.format_exception(exc_type, exc, tb)[-3:]
        self.write()
        return False


def _run_dir() -> Path:
    return Path(HydraConfig.get().runtime.output_dir)


def _plain(cfg: DictConfig) -> tuple[dict, dict]:
    d = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    experiment = d.pop("experiment", None) or {}
    return d, experiment


def _relative(path: Path, run_dir: Path) -> str:
    """``path`` relative to ``run_dir`` when inside it (symlinks such as ``checkpoints/last`` kept)."""
    try:
        return str(path.absolute().relative_to(run_dir.absolute()))
    except ValueError:
        return str(path)


def train_multiprocess(d: dict, run_dir: Path, num_processes: int, accelerate_args: list[str]) -> None:
    """The same training under ``accelerate launch`` (DDP, ``batch_size`` per process)."""
    config_json = run_dir / LEROBOT_CONFIG_FILE
    cmd = accelerate_command(num_processes, accelerate_args) + [str(config_json), str(run_dir / METRICS_FILE)]
    log.info("launching %d processes: %s", num_processes, " ".join(cmd))
    proc = subprocess.run(cmd)
    if proc.returncode != 0:
        raise RuntimeError(f"accelerate launch exited with {proc.returncode}: {' '.join(cmd)}")


def train_task(cfg: DictConfig) -> dict:
    """``tamma-exp train``: LeRobot's ``train()``, then (with an env) ``lerobot-eval`` on the last
    checkpoint."""
    run_dir = _run_dir()
    d, exp = _plain(cfg)
    if d.get("output_dir") is None:
        d["output_dir"] = str(run_dir / "train")
    with RunRecord(run_dir, "train") as rec:
        rec.data["metrics"] = METRICS_FILE
        rec.data["train_dir"] = _relative(Path(d["output_dir"]), run_dir)
        (run_dir / LEROBOT_CONFIG_FILE).write_text(json.dumps(d, indent=2) + "\n")
        num_processes = int(exp.get("num_processes", 1))
        if num_processes > 1:
            train_multiprocess(d, run_dir, num_processes, list(exp.get("accelerate_args") or []))
        else:
            with record_train_metrics(run_dir / METRICS_FILE):
                bridge.train(d)
        rec.data["checkpoint"] = _relative(bridge.last_checkpoint(d["output_dir"]), run_dir)
        rec.write()
        info = None
        if exp.get("eval_after_train", True) and d.get("env"):
            eval_dir = run_dir / "eval"
            policy = {"path": str(bridge.last_checkpoint(d["output_dir"]))}
            if (d.get("policy") or {}).get("device") is not None:
                policy["device"] = d["policy"]["device"]
            info = bridge.evaluate(
                {
                    "env": d["env"],
                    "eval": d.get("eval") or {},
                    "policy": policy,
                    "seed": exp.get("eval_seed", 1000),
                    "output_dir": str(eval_dir),
                }
            )
            rec.data["eval_dir"] = "eval"
    out = summarize_metrics(run_dir / METRICS_FILE) if (run_dir / METRICS_FILE).is_file() else {}
    if info is not None:
        out["pc_success"] = info["overall"]["pc_success"]
    return out


def eval_task(cfg: DictConfig) -> dict:
    """``tamma-exp eval``: ``lerobot-eval`` of ``policy.path`` with the other ``policy.*`` keys as
    overrides of the checkpoint's config."""
    run_dir = _run_dir()
    d, _ = _plain(cfg)
    if d.get("output_dir") is None:
        d["output_dir"] = str(run_dir / "eval")
    with RunRecord(run_dir, "eval") as rec:
        rec.data["eval_dir"] = _relative(Path(d["output_dir"]), run_dir)
        rec.write()
        info = bridge.evaluate(d)
    return info["overall"]


def record_task(cfg: DictConfig) -> None:
    """``tamma-exp record``: ``lerobot-record`` (robot + teleoperator)."""
    d, _ = _plain(cfg)
    with RunRecord(_run_dir(), "record") as rec:
        rec.data["dataset"] = (d.get("dataset") or {}).get("root")
        bridge.record(d)


def record_metaworld_task(cfg: DictConfig) -> dict:
    """``tamma-exp record-metaworld``: scripted-expert MetaWorld demos (``tamma-record-metaworld``)."""
    from tamma_lerobot.datasets.record_metaworld import record_metaworld

    d, _ = _plain(cfg)
    with RunRecord(_run_dir(), "record_metaworld") as rec:
        rec.data["dataset"] = d["root"]
        summary = record_metaworld(**d)  # the config keys are its keyword arguments
        rec.data["recorded"] = {k: v for k, v in summary.items() if isinstance(v, int | float | str | bool)}
        if summary["episodes_kept"] < d["n_episodes"]:
            raise RuntimeError(f"kept {summary['episodes_kept']} of {d['n_episodes']} episodes")
    return summary
