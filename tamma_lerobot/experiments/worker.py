"""One process of a multi-process training run, and the ``accelerate launch`` command that starts N.

    accelerate launch --multi_gpu --num_processes N --num_machines 1 \
        -m tamma_lerobot.experiments.worker CONFIG.json METRICS.jsonl

``CONFIG.json`` holds a ``TrainPipelineConfig`` as a plain dict (what ``tamma-exp train`` writes to
``<run>/lerobot_train_config.json``); every process decodes it and calls LeRobot's ``train()``, whose
Accelerator joins the process group that accelerate set up. ``batch_size`` is per process: the
global batch is ``batch_size x N``.

Why ``--multi_gpu`` on a CPU too: in accelerate 1.16 ``accelerate launch --cpu --num_processes 2``
starts ONE process (its CPU launcher only spreads processes through ``mpirun``); ``--multi_gpu``
goes through torchrun, and LeRobot's ``Accelerator(cpu=True)`` (``policy.device=cpu``) then runs DDP
over gloo.
"""

from __future__ import annotations

import json
import socket
import sys
from pathlib import Path


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def accelerate_command(num_processes: int, extra_args: list[str] | None = None) -> list[str]:
    """``accelerate launch`` for ``num_processes`` processes on this machine (one per GPU, or CPU
    processes when the policy runs on CPU). ``extra_args`` go to accelerate (e.g. ``--gpu_ids=0,1``,
    ``--main_process_port=29501``); a free port is chosen unless one is given, so that concurrent
    runs on one node do not collide."""
    extra = list(extra_args or [])
    cmd = [sys.executable, "-m", "accelerate.commands.launch", "--multi_gpu",
           "--num_processes", str(num_processes), "--num_machines", "1",
           "--mixed_precision", "no", "--dynamo_backend", "no"]
    if not any(a.startswith("--main_process_port") for a in extra):
        cmd += ["--main_process_port", str(free_port())]
    return cmd + extra + ["-m", "tamma_lerobot.experiments.worker"]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: python -m tamma_lerobot.experiments.worker CONFIG.json METRICS.jsonl", file=sys.stderr)
        return 2
    from tamma_lerobot.experiments import bridge
    from tamma_lerobot.experiments.metrics import record_train_metrics

    d = json.loads(Path(argv[0]).read_text())
    with record_train_metrics(argv[1]):
        bridge.train(d)
    return 0


if __name__ == "__main__":
    sys.exit(main())
