"""MetaWorld success: Simple DP3 against LeRobot's built-in image-based ``diffusion`` policy on the
same expert demos, the final checkpoint of each evaluated on unseen seeds with ``lerobot-eval``.

Everything runs through LeRobot's own CLIs (and ``tamma-record-metaworld``), exactly as a user
would. Results are appended to ``runs/bench_metaworld/results.jsonl`` and the table between
``<!-- bench_metaworld:start/end -->`` in docs/benchmarks.md is regenerated from all results.

    python benchmarks/bench_metaworld.py --tasks door-open-v3 reach-v3 assembly-v3 \
        --policies dp3 diffusion --steps 1500 --eval-episodes 20
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "benchmarks.md"
START, END = "<!-- bench_metaworld:start -->", "<!-- bench_metaworld:end -->"
BIN = Path(sys.executable).parent


def sh(cmd: list[str], log: Path) -> float:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    t = time.perf_counter()
    with open(log, "w") as f:
        rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT, env=env)
    if rc != 0:
        raise SystemExit(f"{cmd[0]} failed ({rc}); see {log}")
    return time.perf_counter() - t


def record(task: str, demos: int, out: Path) -> tuple[Path, Path]:
    root, pc_root = out / "dataset", out / "dataset_pc"
    if not (root / "meta" / "info.json").exists():
        sh([str(BIN / "tamma-record-metaworld"), "--task", task, "--episodes", str(demos), "--root", str(root),
            "--overwrite"], out / "record.log")
    if not (pc_root / "meta" / "info.json").exists():
        sh([str(BIN / "lerobot-edit-dataset"), f"--repo_id=local/metaworld_{task}", f"--root={root}",
            f"--new_repo_id=local/metaworld_{task}_pc", f"--new_root={pc_root}",
            "--operation.type=remove_feature", '--operation.feature_names=["observation.images.corner2"]'],
           out / "edit.log")
    return root, pc_root


def policy_args(policy: str, task: str, root: Path, pc_root: Path) -> list[str]:
    if policy == "dp3":
        return ["--policy.type=dp3", "--policy.preset=simple", f"--dataset.repo_id=local/metaworld_{task}_pc",
                f"--dataset.root={pc_root}"]
    # LeRobot's own Diffusion Policy on the RGB video, with DP3's horizon and DDIM schedule so that
    # only the observation (image vs point cloud) and the network differ; no pretrained weights offline.
    return ["--policy.type=diffusion", "--policy.horizon=16", "--policy.n_action_steps=8",
            "--policy.drop_n_last_frames=7", "--policy.noise_scheduler_type=DDIM",
            "--policy.num_inference_steps=10", "--policy.pretrained_backbone_weights=null",
            "--policy.resize_shape=[96,96]", "--policy.down_dims=[128,256,384]",
            f"--dataset.repo_id=local/metaworld_{task}", f"--dataset.root={root}"]


def train_eval(policy: str, task: str, root: Path, pc_root: Path, out: Path, a) -> dict:
    train_dir = out / f"train_{policy}"
    if train_dir.exists():
        shutil.rmtree(train_dir)
    log = out / f"train_{policy}.log"
    secs = sh([str(BIN / "lerobot-train"), *policy_args(policy, task, root, pc_root), "--policy.device=cpu",
               "--policy.push_to_hub=false", f"--steps={a.steps}", f"--batch_size={a.batch_size}",
               "--num_workers=0", f"--save_freq={a.steps}", "--log_freq=50", f"--seed={a.seed}",
               "--wandb.enable=false", f"--output_dir={train_dir}"], log)
    losses = [float(x) for x in re.findall(r"loss:([0-9.]+)", log.read_text())]
    ckpt = train_dir / "checkpoints" / "last" / "pretrained_model"
    eval_dir = out / f"eval_{policy}"
    if eval_dir.exists():
        shutil.rmtree(eval_dir)
    eval_s = sh([str(BIN / "lerobot-eval"), f"--policy.path={ckpt}", "--policy.device=cpu",
                 "--env.type=metaworld_pc", f"--env.task={task}", f"--eval.n_episodes={a.eval_episodes}",
                 f"--eval.batch_size={a.eval_batch}", "--eval.use_async_envs=false", f"--seed={a.eval_seed}",
                 f"--output_dir={eval_dir}"], out / f"eval_{policy}.log")
    info = json.loads((eval_dir / "eval_info.json").read_text())["overall"]
    return {
        "task": task, "policy": policy, "steps": a.steps, "batch_size": a.batch_size, "demos": a.demos,
        "train_s": round(secs, 1), "steps_per_s": round(a.steps / secs, 3),
        "final_loss": losses[-1] if losses else None, "pc_success": info["pc_success"],
        "n_episodes": info["n_episodes"], "eval_s": round(eval_s, 1), "eval_seed": a.eval_seed,
        "machine": f"{os.cpu_count()} CPU cores ({platform.machine()}), no GPU",
    }


def write_doc(results: list[dict]) -> None:
    lines = [
        "## MetaWorld success (expert demos -> lerobot-train -> lerobot-eval)",
        "",
        "`python benchmarks/bench_metaworld.py`. Final checkpoint (never best-of-N), unseen eval seeds "
        "from 1000, 200-step episodes, 10 expert demos per task (seeds 0..).",
        "",
        "| task | policy | demos | steps x batch | train min | steps/s | final loss | success | episodes | machine |",
        "|---|---|---:|---|---:|---:|---:|---:|---:|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['task']} | {r['policy']} | {r['demos']} | {r['steps']} x {r['batch_size']} | "
            f"{r['train_s'] / 60:.1f} | {r['steps_per_s']:.2f} | {r['final_loss']} | {r['pc_success']:.0f}% | "
            f"{r['n_episodes']} | {r['machine']} |"
        )
    lines += [
        "",
        "Anchor (authors' code on this kind of machine, 20 min of CPU training, 20 unseen seeds): "
        "reach-v3 15%, door-open-v3 100%.",
    ]
    doc = DOC.read_text() if DOC.exists() else "# Benchmarks\n"
    block = START + "\n" + "\n".join(lines) + "\n" + END
    if START in doc:
        doc = doc[: doc.index(START)] + block + doc[doc.index(END) + len(END):]
    else:
        doc = doc.rstrip() + "\n\n" + block + "\n"
    DOC.write_text(doc)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", nargs="+", default=["door-open-v3", "reach-v3", "assembly-v3"])
    ap.add_argument("--policies", nargs="+", default=["dp3", "diffusion"])
    ap.add_argument("--demos", type=int, default=10)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--batch-size", type=int, default=128)
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--eval-batch", type=int, default=10)
    ap.add_argument("--eval-seed", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(REPO / "runs" / "bench_metaworld"))
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results_file = out / "results.jsonl"
    for task in a.tasks:
        task_dir = out / task
        task_dir.mkdir(exist_ok=True)
        root, pc_root = record(task, a.demos, task_dir)
        for policy in a.policies:
            r = train_eval(policy, task, root, pc_root, task_dir, a)
            print(json.dumps(r), flush=True)
            with open(results_file, "a") as f:
                f.write(json.dumps(r) + "\n")
            write_doc([json.loads(x) for x in results_file.read_text().splitlines() if x.strip()])


if __name__ == "__main__":
    main()
