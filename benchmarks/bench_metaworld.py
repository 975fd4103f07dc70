"""MetaWorld success: Simple DP3 against LeRobot's built-in image-based ``diffusion`` policy on the
same expert demos, the final checkpoint of each evaluated on unseen seeds with ``lerobot-eval``.

Everything runs through LeRobot's own CLIs (and ``tamma-record-metaworld``), exactly as a user
would. Results are appended to ``benchmarks/results/bench_metaworld.jsonl`` (committed, so the
table survives a fresh clone) and the table between ``<!-- bench_metaworld:start/end -->`` in
docs/benchmarks.md is regenerated from all results.

    python benchmarks/bench_metaworld.py --tasks door-open-v3 reach-v3 assembly-v3 \
        --policies dp3 diffusion --steps 1500 --eval-episodes 20
    # a variant of the recipe, kept apart from the default runs:
    python benchmarks/bench_metaworld.py --tasks door-open-v3 --policies dp3 \
        --variant ref-demos-lr --post-success-steps 200 --policy-args=--policy.scheduler_decay_steps=48000
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

from docsection import write_section

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


PEAK_RSS_GB: dict[str, float] = {}


def sh(cmd: list[str], log: Path) -> float:
    """Run one CLI, log to ``log``; returns seconds and records the child's peak RSS (os.wait4)."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    t = time.perf_counter()
    with open(log, "w") as f:
        proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{cmd[0]} failed ({proc.returncode}); see {log}")
    PEAK_RSS_GB[str(log)] = round(usage.ru_maxrss / 2**20, 2)  # ru_maxrss is in KiB on Linux
    return time.perf_counter() - t


def evaluate(ckpt: Path, task: str, eval_dir: Path, log: Path, a, extra: list[str] = ()) -> dict:
    if eval_dir.exists():
        shutil.rmtree(eval_dir)
    secs = sh([str(BIN / "lerobot-eval"), f"--policy.path={ckpt}", "--policy.device=cpu", *extra,
               "--env.type=metaworld_pc", f"--env.task={task}", f"--eval.n_episodes={a.eval_episodes}",
               f"--eval.batch_size={a.eval_batch}", "--eval.use_async_envs=false", f"--seed={a.eval_seed}",
               f"--output_dir={eval_dir}"], log)
    info = json.loads((eval_dir / "eval_info.json").read_text())
    successes = [bool(x) for t in info["per_task"] for x in t["metrics"]["successes"]]
    return {
        "pc_success": info["overall"]["pc_success"], "n_episodes": info["overall"]["n_episodes"],
        # the anchor used 20 seeds: the first 20 of ours are reported beside the full count
        "pc_success_first20": round(100 * sum(successes[:20]) / max(1, len(successes[:20])), 1),
        "eval_s": round(secs, 1),
    }


def record(task: str, demos: int, out: Path, post_success_steps: int = 10) -> tuple[Path, Path]:
    tag = "" if post_success_steps == 10 else f"_ps{post_success_steps}"
    root, pc_root = out / f"dataset{tag}", out / f"dataset{tag}_pc"
    if not (root / "meta" / "info.json").exists():
        sh([str(BIN / "tamma-record-metaworld"), "--task", task, "--episodes", str(demos), "--root", str(root),
            "--post-success-steps", str(post_success_steps), "--overwrite"], out / f"record{tag}.log")
    if not (pc_root / "meta" / "info.json").exists():
        edit = [str(BIN / "lerobot-edit-dataset"), f"--repo_id=local/metaworld_{task}", f"--root={root}",
                f"--new_repo_id=local/metaworld_{task}_pc", f"--new_root={pc_root}",
                "--operation.type=remove_feature", '--operation.feature_names=["observation.images.corner2"]']
        sh(edit, out / f"edit{tag}.log")
        if (root / "meta" / "pointcloud.json").is_file():  # the cloud camera, for the card and tamma-viz-episode
            shutil.copy(root / "meta" / "pointcloud.json", pc_root / "meta" / "pointcloud.json")
        sh([str(BIN / "tamma-dataset-card"), str(pc_root), "--generator", "lerobot-edit-dataset",
            "--command", shlex.join(["lerobot-edit-dataset", *edit[1:]]), "--license", "apache-2.0",
            "--description", f"{root} without its video (tamma-record-metaworld demos)"], out / f"card{tag}.log")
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
    name = f"{policy}_{a.variant}" if a.variant else policy
    label = f"{policy} ({a.variant})" if a.variant else policy
    train_dir = out / f"train_{name}"
    log = out / f"train_{name}.log"
    ckpt = train_dir / "checkpoints" / "last" / "pretrained_model"
    row_file = out / f"train_{name}.json"
    if a.reuse and row_file.exists() and ckpt.exists():
        base = json.loads(row_file.read_text())  # evaluate an earlier run's checkpoint again
    else:
        if train_dir.exists():
            shutil.rmtree(train_dir)
        secs = sh([str(BIN / "lerobot-train"), *policy_args(policy, task, root, pc_root), *a.policy_args,
                   "--policy.device=cpu",
                   "--policy.push_to_hub=false", f"--steps={a.steps}", f"--batch_size={a.batch_size}",
                   "--num_workers=0", f"--save_freq={a.steps}", "--log_freq=50", f"--seed={a.seed}",
                   "--wandb.enable=false", f"--output_dir={train_dir}"], log)
        losses = [float(x) for x in re.findall(r"loss:([0-9.]+)", log.read_text())]
        base = {
            "task": task, "policy": label, "steps": a.steps, "batch_size": a.batch_size, "demos": a.demos,
            "post_success_steps": a.post_success_steps,
            "train_s": round(secs, 1), "steps_per_s": round(a.steps / secs, 3),
            "train_peak_rss_gb": PEAK_RSS_GB[str(log)],
            "final_loss": losses[-1] if losses else None, "eval_seed": a.eval_seed,
            "machine": f"{os.cpu_count()} CPU cores ({platform.machine()}), no GPU",
            **({"train_args": " ".join(a.policy_args)} if a.policy_args else {}),
            **({"note": a.note} if a.note else {}),
        }
        row_file.write_text(json.dumps(base))
    extra = ["--env.include_pixels=true"] if policy == "diffusion" else []  # the image policy sees the video frames
    rows = [{**base, **evaluate(ckpt, task, out / f"eval_{name}", out / f"eval_{name}.log", a, extra)}]
    if policy == "dp3" and a.fast_eval:
        # the same checkpoint through the opt-in fast inference path, on the same seeds
        fast = ["--policy.inference_dtype=bfloat16", "--policy.inference_backend=torchscript"]
        rows.append({**base, "policy": f"{label} bf16+TorchScript inference",
                     **evaluate(ckpt, task, out / f"eval_{name}_fast", out / f"eval_{name}_fast.log", a, fast)})
    return rows


def write_doc(results: list[dict]) -> None:
    lines = [
        "## MetaWorld success (expert demos -> lerobot-train -> lerobot-eval)",
        "",
        "`python benchmarks/bench_metaworld.py`. Final checkpoint (never best-of-N), unseen eval seeds "
        "from 1000, 200-step episodes, 10 expert demos per task (seeds 0..).",
        "",
        "| task | policy | demos | steps x batch | train min | steps/s | train peak RSS | final loss "
        "| success (first 20 seeds) | success (all) | episodes | machine | note |",
        "|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    for r in results:
        rss = f"{r['train_peak_rss_gb']:.1f} GB" if r.get("train_peak_rss_gb") else "n/m"
        first20 = r.get("pc_success_first20", r["pc_success"] if r["n_episodes"] == 20 else None)
        first20 = f"{first20:.0f}%" if first20 is not None else "n/m"
        lines.append(
            f"| {r['task']} | {r['policy']} | {r['demos']} | {r['steps']} x {r['batch_size']} | "
            f"{r['train_s'] / 60:.1f} | {r['steps_per_s']:.2f} | {rss} | {r['final_loss']} | {first20} | "
            f"{r['pc_success']:.0f}% | {r['n_episodes']} | {r['machine']} | {r.get('note', '')} |"
        )
    lines += [
        "",
        "Anchor (authors' code on this kind of machine, 20 min of CPU training, 20 unseen seeds): "
        "reach-v3 15%, door-open-v3 100%.",
    ]
    write_section("bench_metaworld", "\n".join(lines))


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
    ap.add_argument("--reuse", action="store_true", help="evaluate existing checkpoints instead of retraining")
    ap.add_argument("--doc-only", action="store_true", help="rebuild the docs table from --results and exit")
    ap.add_argument("--fast-eval", action="store_true",
                    help="also evaluate each DP3 checkpoint with bf16 + TorchScript inference")
    ap.add_argument("--variant", default="", help="name of a recipe variant: its own run folders and table rows")
    ap.add_argument("--policy-args", nargs="*", default=[],
                    help="extra lerobot-train arguments of the variant, e.g. --policy-args=--policy.x=1")
    ap.add_argument("--post-success-steps", type=int, default=10,
                    help="demo steps kept after the first success (200: whole episodes, as the DP3 authors record)")
    ap.add_argument("--note", default="", help="a note for the table rows of this run")
    ap.add_argument("--out", default=str(REPO / "runs" / "bench_metaworld"))
    ap.add_argument("--results", default=str(REPO / "benchmarks" / "results" / "bench_metaworld.jsonl"),
                    help="JSON lines shared by all runs; docs/benchmarks.md's table is rebuilt from it")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results_file = Path(a.results)
    results_file.parent.mkdir(parents=True, exist_ok=True)
    if a.doc_only:
        write_doc([json.loads(x) for x in results_file.read_text().splitlines() if x.strip()])
        write_plots([json.loads(x) for x in results_file.read_text().splitlines() if x.strip()], out)
        return
    bar = stage_bar(len(a.tasks) * (1 + len(a.policies)), "bench_metaworld")
    for task in a.tasks:
        task_dir = out / task
        task_dir.mkdir(exist_ok=True)
        bar.set_postfix_str(f"{task}: record")
        root, pc_root = record(task, a.demos, task_dir, a.post_success_steps)
        bar.update(1)
        for policy in a.policies:
            bar.set_postfix_str(f"{task}: train + eval {policy}")
            for r in train_eval(policy, task, root, pc_root, task_dir, a):
                print(json.dumps(r), flush=True)
                with open(results_file, "a") as f:
                    f.write(json.dumps(r) + "\n")
            bar.update(1)
            write_doc([json.loads(x) for x in results_file.read_text().splitlines() if x.strip()])
            write_plots([json.loads(x) for x in results_file.read_text().splitlines() if x.strip()], out)
    bar.close()


def stage_bar(total: int, desc: str):
    """A progress bar over the stages with an ETA (off when not a terminal or under Slurm)."""
    from plots import load_light

    return load_light("tamma_lerobot/progress.py").progress_bar(total=total, desc=desc, unit="stage")


def write_plots(results: list[dict], out: Path) -> None:
    """PNG plots beside the table: docs/img/bench_metaworld_*.png (benchmarks/plots.py)."""
    try:
        from plots import metaworld_plots

        dirs = list(dict.fromkeys([out, REPO / "runs" / "bench_metaworld", REPO / "runs" / "bench_metaworld_matched"]))
        metaworld_plots(results, dirs)
    except Exception as err:  # noqa: BLE001 - a plot must never lose a benchmark run
        print(f"bench_metaworld: plots not written ({type(err).__name__}: {err})", file=sys.stderr)


if __name__ == "__main__":
    main()
