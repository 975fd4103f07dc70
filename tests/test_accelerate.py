"""DP3 training in two processes (DDP over gloo on CPU, what ``tamma-exp train
experiment.num_processes=2`` starts with ``accelerate launch``) follows the same loss curve as one
process with the same global batch.

Same global batch: LeRobot's ``batch_size`` is per process, so 1 x 8 against 2 x 4. LeRobot's
sampler gives every rank the same seeded permutation and accelerate hands rank r the batches
r, r+2, ...: step k of the 2-process run sees exactly the 8 samples of step k of the 1-process run.

What still differs is the diffusion noise: each process draws noise and timesteps from its own RNG
stream, so the two runs would agree only statistically. For this test a ``sitecustomize`` module
(imported by every Python process started with it on PYTHONPATH, the DDP workers included) makes
DP3's ``forward`` draw each sample's noise and timestep from a generator seeded by that sample's
dataset index. With that, the two runs do the same arithmetic except for float32 summation order
(the all-reduce averages two 4-sample gradients instead of one 8-sample mean; thread counts
differ): measured, the losses agree to 5e-6 relative and the weights to 2e-6 (relative L2) after 5
steps. The tolerance, 1e-4, is 20x that; a wrong global batch (2 x 8) moves the losses by 2e-2 to
0.3 and the weights by 4e-2, and unsynchronised gradients would too.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from helpers import make_tiny_pointcloud_dataset

EXP = [sys.executable, "-m", "tamma_lerobot.experiments"]
CKPT = Path("train/checkpoints/last/pretrained_model")
STEPS = 5  # 40 samples: inside the first epoch (46 usable frames), so no epoch-end padding by accelerate
RTOL = 1e-4

SITECUSTOMIZE = '''
"""Test-only: DP3's training noise and timesteps drawn per sample, seeded by the dataset index."""
import importlib.abc
import importlib.util
import sys

TARGET = "tamma_lerobot.policies.dp3.modeling_dp3"


def _patch(module):
    import torch

    forward = module.DP3Policy.forward
    randn_like, randint = torch.randn_like, torch.randint

    def per_sample_forward(self, batch, reduction="mean"):
        idx = [int(i) for i in batch["index"].reshape(-1)]

        def noise_like(x, **kwargs):
            gens = [torch.Generator().manual_seed(i) for i in idx]
            noise = [torch.randn(x.shape[1:], generator=g, dtype=x.dtype) for g in gens]
            return torch.stack(noise).to(x.device)

        def timesteps(low, high, size, **kwargs):
            gens = [torch.Generator().manual_seed(1_000_003 + i) for i in idx]
            vals = [int(randint(low, high, (1,), generator=g)) for g in gens]
            return torch.tensor(vals, dtype=kwargs.get("dtype", torch.long), device=kwargs.get("device"))

        torch.randn_like, torch.randint = noise_like, timesteps
        try:
            return forward(self, batch, reduction)
        finally:
            torch.randn_like, torch.randint = randn_like, randint

    module.DP3Policy.forward = per_sample_forward


class _PatchOnImport(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name != TARGET:
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        exec_module = spec.loader.exec_module

        def exec_and_patch(module):
            exec_module(module)
            _patch(module)

        spec.loader.exec_module = exec_and_patch
        return spec


sys.meta_path.insert(0, _PatchOnImport())
'''


def run(args, cwd, env):
    env = {**os.environ, "HF_HUB_OFFLINE": "1", **env}
    proc = subprocess.run([str(a) for a in args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=900)
    assert proc.returncode == 0, f"{args[:4]} failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    return proc


def metrics(run_dir):
    lines = [json.loads(s) for s in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return lines[0], [m["loss"] for m in lines[1:]]


def rel_l2(a: dict, b: dict, prefix: str) -> float:
    keys = [k for k in a if k.startswith(prefix)]
    num = sum(float(((a[k].double() - b[k].double()) ** 2).sum()) for k in keys)
    den = sum(float((a[k].double() ** 2).sum()) for k in keys)
    return (num / den) ** 0.5


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    work = tmp_path_factory.mktemp("ddp")
    data = work / "tiny_pc"
    make_tiny_pointcloud_dataset(data, n_points=64)
    (work / "site").mkdir()
    (work / "site" / "sitecustomize.py").write_text(SITECUSTOMIZE)
    env = {"PYTHONPATH": f"{work / 'site'}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    # no warm-up, a large lr: the weights move far enough in 5 steps for a sync error to show
    common = ["dataset.repo_id=local/tiny_pc", f"dataset.root={data}", "policy.device=cpu", f"steps={STEPS}",
              "num_workers=0", "log_freq=1", "seed=0", "policy.scheduler_warmup_steps=0", "policy.optimizer_lr=1e-3"]
    one = run([*EXP, "train", *common, "batch_size=8", f"hydra.run.dir={work / 'one'}"], work, env)
    two = run([*EXP, "train", *common, "batch_size=4", "experiment.num_processes=2",
               f"hydra.run.dir={work / 'two'}"], work, env)
    return work, one, two


@pytest.mark.slow  # two training processes: 45 s of the 2-core CI budget
def test_two_processes_run_ddp_over_gloo_with_half_the_batch_each(runs):
    work, _, two = runs
    header, losses = metrics(work / "two")
    assert header == {"num_processes": 2, "distributed_type": "DistributedType.MULTI_CPU", "backend": "gloo"}
    assert len(losses) == STEPS
    assert "Effective batch size: 4 x 2 = 8" in two.stdout + two.stderr
    train_cfg = json.loads((work / "two" / CKPT / "train_config.json").read_text())
    assert train_cfg["batch_size"] == 4
    assert json.loads((work / "two" / "run.json").read_text())["status"] == "done"
    assert metrics(work / "one")[0]["num_processes"] == 1


@pytest.mark.slow  # shares the two training runs above
def test_two_processes_follow_the_one_process_loss_curve(runs):
    work = runs[0]
    _, one = metrics(work / "one")
    _, two = metrics(work / "two")
    assert min(one[2:]) < 0.8 * one[0], f"training barely moved ({one}): the comparison would be vacuous"
    assert two == pytest.approx(one, rel=RTOL)
    wa = load_file(work / "one" / CKPT / "model.safetensors")
    wb = load_file(work / "two" / CKPT / "model.safetensors")
    assert wa.keys() == wb.keys()
    assert rel_l2(wa, wb, "model.") < RTOL
    assert rel_l2(wa, wb, "ema_model.") < RTOL
    assert torch.equal(wa["ema_step"], wb["ema_step"])
