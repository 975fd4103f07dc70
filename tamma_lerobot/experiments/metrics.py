"""Every optimiser step's loss and time, written to a JSON-lines file while LeRobot trains.

LeRobot 0.6.1 keeps no loss history on disk (only wandb, or log lines averaged over ``log_freq``
steps and printed to 3 decimals). This wraps ``lerobot.scripts.lerobot_train.update_policy`` --
the function its training loop calls once per step, looked up as a module global on every call --
and leaves the step itself untouched.

In a multi-process run each rank's loss covers its shard of the global batch; the recorded loss is
their mean (one extra all-reduce of a scalar per step), i.e. the loss of the global batch, which is
what a one-process run with the same global batch reports. Only the main process writes.

Line format: ``{"step", "loss", "grad_norm", "lr", "update_s", "t_s"}``; ``t_s`` is seconds since
the first step started, taken after each step, so it includes data loading. The first line is a
header ``{"num_processes", "distributed_type", "backend"}``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

FINAL_LOSS_WINDOW = 10  # steps averaged for "final loss": one diffusion step's loss is noisy


@contextmanager
def record_train_metrics(path: str | Path) -> Iterator[Path]:
    import torch
    from lerobot.scripts import lerobot_train

    path = Path(path)
    original = lerobot_train.update_policy
    state: dict = {"t0": None, "step": 0, "file": None}

    def update_policy(train_metrics, *args, **kwargs):
        accelerator = kwargs.get("accelerator", args[4] if len(args) > 4 else None)
        if state["t0"] is None:
            state["t0"] = time.perf_counter()
        result = original(train_metrics, *args, **kwargs)
        loss = train_metrics.loss.val
        if accelerator is not None and accelerator.num_processes > 1:
            loss = accelerator.reduce(torch.tensor(loss, device=accelerator.device), reduction="mean").item()
        is_main = accelerator is None or accelerator.is_main_process
        if is_main:
            if state["file"] is None:
                path.parent.mkdir(parents=True, exist_ok=True)
                state["file"] = open(path, "w")
                state["file"].write(json.dumps(_header(accelerator)) + "\n")
            state["step"] += 1
            line = {
                "step": state["step"],
                "loss": loss,
                "grad_norm": train_metrics.grad_norm.val,
                "lr": train_metrics.lr.val,
                "update_s": train_metrics.update_s.val,
                "t_s": time.perf_counter() - state["t0"],
            }
            state["file"].write(json.dumps(line) + "\n")
            state["file"].flush()
        return result

    lerobot_train.update_policy = update_policy
    try:
        yield path
    finally:
        lerobot_train.update_policy = original
        if state["file"] is not None:
            state["file"].close()


def _header(accelerator) -> dict:
    import torch.distributed as dist

    if accelerator is None:
        return {"num_processes": 1, "distributed_type": "NO", "backend": None}
    backend = dist.get_backend() if dist.is_available() and dist.is_initialized() else None
    return {
        "num_processes": accelerator.num_processes,
        "distributed_type": str(accelerator.distributed_type),
        "backend": backend,
    }


def read_metrics(path: str | Path) -> tuple[dict, list[dict]]:
    """(header, per-step lines) of a metrics file."""
    lines = [json.loads(s) for s in Path(path).read_text().splitlines() if s.strip()]
    if not lines:
        return {}, []
    header, steps = (lines[0], lines[1:]) if "step" not in lines[0] else ({}, lines)
    return header, steps


def summarize_metrics(path: str | Path) -> dict:
    """Steps, training speed and final loss of one run.

    ``steps_per_s`` is the steady rate between the end of the first and the end of the last step
    (data loading included, start-up and the first step's warm-up excluded); ``final_loss`` is the
    mean loss of the last ``FINAL_LOSS_WINDOW`` steps."""
    header, steps = read_metrics(path)
    if not steps:
        return {"steps": 0}
    last = steps[-FINAL_LOSS_WINDOW:]
    out = {
        "steps": steps[-1]["step"],
        "final_loss": sum(s["loss"] for s in last) / len(last),
        "last_loss": steps[-1]["loss"],
        "train_time_s": steps[-1]["t_s"],
        "num_processes": header.get("num_processes", 1),
    }
    if len(steps) > 1 and steps[-1]["t_s"] > steps[0]["t_s"]:
        out["steps_per_s"] = (len(steps) - 1) / (steps[-1]["t_s"] - steps[0]["t_s"])
    else:
        out["steps_per_s"] = 1.0 / steps[0]["t_s"] if steps[0]["t_s"] > 0 else None
    return out
