"""ARX5 desk tasks: scripted-leader demos -> DP3 -> evaluation with and without D435 noise.

Every stage is a user's command: ``lerobot-record`` (sim follower + sim leader),
``tamma-add-pointclouds``, ``lerobot-train --policy.type=dp3``, ``lerobot-eval
--env.type=tamma_arx5_desk`` (noise off and on, the same seeds). Demo counts default to the seed
paper's (bowl 20, drawer 20, lemon_bowl 40, lemon_drawer 40). Results go to
``runs/bench_arx5_desk/results.jsonl`` and the ``bench_arx5_desk`` table of docs/benchmarks.md,
beside the paper's real-robot numbers.

    python benchmarks/bench_arx5_desk.py --stages record pointclouds   # can run beside other work
    python benchmarks/bench_arx5_desk.py --stages train eval --steps 1500 --batch-size 128
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

from docsection import write_section

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent

DEMOS = {"bowl": 20, "drawer": 20, "lemon_bowl": 40, "lemon_drawer": 40}
# recorded seconds per episode: the scripted expert's slowest completion (robots/arx5/desk_tasks.md) + margin
EPISODE_S = {"bowl": 7, "drawer": 9, "lemon_bowl": 14, "lemon_drawer": 23}
TASK_TEXT = {"bowl": "grasp the bowl and lift it", "drawer": "close the drawer",
             "lemon_bowl": "put the lemon into the bowl", "lemon_drawer": "put the lemon into the drawer and close it"}
PAPER = {"bowl": (70, 14.6), "drawer": (100, 11.1), "lemon_bowl": (30, 55.6), "lemon_drawer": (10, 65.7)}


def sh(cmd, log: Path) -> float:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    t = time.perf_counter()
    with open(log, "w") as f:
        rc = subprocess.call([str(c) for c in cmd], stdout=f, stderr=subprocess.STDOUT, env=env)
    if rc != 0:
        raise SystemExit(f"{cmd[0]} failed ({rc}); see {log}")
    return time.perf_counter() - t


def record(task: str, out: Path, a) -> None:
    root = out / "rec"
    n = a.demos or DEMOS[task]
    resume = []
    if (root / "meta" / "info.json").exists():
        have = json.loads((root / "meta" / "info.json").read_text())["total_episodes"]
        if have >= n:
            return
        resume = ["--resume=true"]  # an interrupted recording: keep its episodes, continue with the next scenes
        n -= have
    sh([BIN / "lerobot-record", *resume, "--robot.type=tamma_arx5_follower", f"--robot.task={task}", "--robot.id=bench",
        f"--robot.sim_seed={a.demo_seed}", "--teleop.type=tamma_arx5_leader", f"--dataset.repo_id=local/desk_{task}",
        f"--dataset.root={root}", f"--dataset.num_episodes={n}", f"--dataset.episode_time_s={EPISODE_S[task] * a.episode_scale:g}",
        "--dataset.reset_time_s=0", "--dataset.fps=10", "--dataset.push_to_hub=false",
        f"--dataset.single_task={TASK_TEXT[task]}", "--display_data=false", "--play_sounds=false",
        f"--robot.sim_noise={str(a.d435_demos).lower()}"],
       out / "record.log")


def pointclouds(task: str, out: Path, a) -> None:
    if (out / "pc" / "meta" / "info.json").exists():
        return
    sh([BIN / "tamma-add-pointclouds", "--root", out / "rec", "--repo-id", f"local/desk_{task}", "--new-root",
        out / "pc", "--n-points", a.n_points], out / "pointclouds.log")


def train(task: str, out: Path, a) -> dict:
    tdir = out / "train"
    if tdir.exists():
        shutil.rmtree(tdir)
    log = out / "train.log"
    secs = sh([BIN / "lerobot-train", "--policy.type=dp3", "--policy.preset=simple", "--policy.device=cpu",
               "--policy.push_to_hub=false", f"--dataset.repo_id=local/desk_{task}_pc", f"--dataset.root={out / 'pc'}",
               f"--steps={a.steps}", f"--batch_size={a.batch_size}", "--num_workers=0", f"--save_freq={a.steps}",
               "--log_freq=50", "--seed=0", "--wandb.enable=false", f"--output_dir={tdir}"], log)
    losses = [float(x) for x in re.findall(r"loss:([0-9.]+)", log.read_text())]
    return {"train_s": round(secs, 1), "steps_per_s": round(a.steps / secs, 3), "final_loss": losses[-1] if losses else None}


def evaluate(task: str, out: Path, a, noise: bool) -> dict:
    tag = "noise" if noise else "clean"
    edir = out / f"eval_{tag}"
    if edir.exists():
        shutil.rmtree(edir)
    log_file = out / f"episodes_{tag}.jsonl"
    log_file.unlink(missing_ok=True)
    secs = sh([BIN / "lerobot-eval", f"--policy.path={out / 'train' / 'checkpoints' / 'last' / 'pretrained_model'}",
               "--policy.device=cpu", "--env.type=tamma_arx5_desk", f"--env.task={task}", f"--env.noise={str(noise).lower()}",
               f"--env.n_points={a.n_points}", f"--env.episode_log={log_file}", f"--eval.n_episodes={a.eval_episodes}",
               f"--eval.batch_size={a.eval_batch}", "--eval.use_async_envs=false", f"--seed={a.eval_seed}",
               f"--output_dir={edir}"], out / f"eval_{tag}.log")
    info = json.loads((edir / "eval_info.json").read_text())["overall"]
    eps = [json.loads(x) for x in log_file.read_text().splitlines()] if log_file.exists() else []
    eps = [e for e in eps if e["seed"] is not None]  # auto-reset episodes after the last one
    times = [e["completion_time_s"] for e in eps if e["success"] and e["completion_time_s"] is not None]
    return {"noise": noise, "pc_success": info["pc_success"], "n_episodes": info["n_episodes"],
            "completion_s": round(sum(times) / len(times), 2) if times else None, "eval_s": round(secs, 1)}


def demo_info(out: Path) -> dict:
    info = json.loads((out / "rec" / "meta" / "info.json").read_text())
    eps = [json.loads(x) for x in (out / "rec" / "meta" / "tamma_episodes.jsonl").read_text().splitlines()]
    return {"demos": info["total_episodes"], "demo_frames": info["total_frames"],
            "demo_success": sum(e["success"] for e in eps)}


def write_doc(results: list[dict]) -> None:
    lines = [
        "## ARX5 desk tasks (simulated desk, DP3)",
        "",
        "`python benchmarks/bench_arx5_desk.py`. Demonstrations by the scripted sim leader through "
        "`lerobot-record` (10 Hz), clouds by `tamma-add-pointclouds` (1024 points, arm base frame), Simple DP3 "
        "by `lerobot-train`, final checkpoint evaluated by `lerobot-eval --env.type=tamma_arx5_desk` on unseen "
        "seeds (from 1000), the same seeds with the D435-like depth noise off and on. Completion time: mean "
        "simulated seconds to success over successful trials.",
        "",
        "| task | demos (frames) | steps x batch | train min | success, clean | success, D435 noise | completion s "
        "(clean) | trials | paper: real-robot success, completion s | machine |",
        "|---|---|---|---:|---:|---:|---:|---:|---|---|",
    ]
    for r in results:
        ps, pt = PAPER[r["task"]]
        label = r["task"] + (" (demos with D435 noise)" if r.get("d435_demos") else "")
        c, n = r.get("clean") or {}, r.get("noisy") or {}
        clean = f"{c['pc_success']:.0f}%" if c else "not run"
        trials = c.get("n_episodes") or n.get("n_episodes") or 0
        lines.append(
            f"| {label} | {r['demos']} ({r['demo_frames']}) | {r['steps']} x {r['batch_size']} | "
            f"{r['train_s'] / 60:.1f} | {clean} | "
            f"{(str(round(n['pc_success'])) + '%') if n else 'n/m'} | {c['completion_s'] if c.get('completion_s') is not None else '-'} | "
            f"{trials} | {ps}%, {pt} s | {r['machine']} |")
    lines += ["", "The paper's numbers are a real ARX5 with human teleoperated demos (20/20/40/40 episodes, "
              "longer than our scripted ones); ours are a simulated desk with simple geometry, so the columns are "
              "beside each other for orientation, not as a like-for-like comparison."]
    write_section("bench_arx5_desk", "\n".join(lines))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tasks", nargs="+", default=list(DEMOS))
    ap.add_argument("--stages", nargs="+", default=["record", "pointclouds", "train", "eval"])
    ap.add_argument("--demos", type=int, default=None, help="override the paper's demo counts")
    ap.add_argument("--demo-seed", type=int, default=0)
    ap.add_argument("--episode-scale", type=float, default=1.0,
                    help="longer recorded episodes (lerobot-record ends them by wall time: on a loaded machine the "
                         "simulated expert gets fewer seconds)")
    ap.add_argument("--n-points", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--batch-size", type=int, default=128)
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--eval-batch", type=int, default=5)
    ap.add_argument("--eval-seed", type=int, default=1000)
    ap.add_argument("--eval", choices=["both", "clean", "noise"], default="both",
                    help="which depth to evaluate on; the other is kept from an earlier run of the same checkpoint")
    ap.add_argument("--d435-demos", action="store_true",
                    help="record the demonstrations with the D435 noise model on (runs/.../<task>_d435)")
    ap.add_argument("--out", default=str(REPO / "runs" / "bench_arx5_desk"))
    a = ap.parse_args()
    base = Path(a.out)
    results_file = base / "results.jsonl"
    bar = stage_bar(len(a.tasks) * len(a.stages), "bench_arx5_desk")
    for task in a.tasks:
        variant = task + ("_d435" if a.d435_demos else "")
        out = base / variant
        out.mkdir(parents=True, exist_ok=True)
        if "record" in a.stages:
            bar.set_postfix_str(f"{variant}: record")
            record(task, out, a)
            bar.update(1)
        if "pointclouds" in a.stages:
            bar.set_postfix_str(f"{variant}: pointclouds")
            pointclouds(task, out, a)
            bar.update(1)
        if "train" in a.stages:
            bar.set_postfix_str(f"{variant}: train")
            row = {"task": task, "d435_demos": a.d435_demos, "steps": a.steps, "batch_size": a.batch_size, **demo_info(out), **train(task, out, a),
                   "machine": f"{os.cpu_count()} CPU cores, no GPU"}
            (out / "train_row.json").write_text(json.dumps(row))
            bar.update(1)
        if "eval" in a.stages:
            bar.set_postfix_str(f"{variant}: eval")
            row = json.loads((out / "train_row.json").read_text())
            rows = [json.loads(x) for x in results_file.read_text().splitlines() if x.strip()] \
                if results_file.exists() else []
            previous = [r for r in rows if r["task"] == task and r.get("d435_demos", False) == a.d435_demos
                        and r["steps"] == row["steps"]
                        and r["batch_size"] == row["batch_size"] and r["train_s"] == row["train_s"]]
            if previous:  # the same checkpoint: keep the evaluation not repeated now
                row = {**previous[-1], **row, "note": previous[-1].get("note", "")}
            if a.eval in ("both", "clean"):
                row["clean"] = evaluate(task, out, a, noise=False)
            if a.eval in ("both", "noise"):
                row["noisy"] = evaluate(task, out, a, noise=True)
                row["note"] = ""
            print(json.dumps(row), flush=True)
            with open(results_file, "a") as f:
                f.write(json.dumps(row) + "\n")
            rows.append(row)
            latest = {(r["task"], r.get("d435_demos", False)): r for r in rows}
            write_doc([latest[k] for t in DEMOS for k in ((t, False), (t, True)) if k in latest])
            write_plots([latest[k] for t in DEMOS for k in ((t, False), (t, True)) if k in latest], base)
            bar.update(1)
    bar.close()


def stage_bar(total: int, desc: str):
    """A progress bar over the stages with an ETA (off when not a terminal or under Slurm)."""
    from plots import load_light

    return load_light("tamma_lerobot/progress.py").progress_bar(total=total, desc=desc, unit="stage")


def write_plots(rows: list[dict], base: Path) -> None:
    """PNG plots beside the table: docs/img/bench_arx5_desk_*.png (benchmarks/plots.py)."""
    try:
        from plots import arx5_desk_plots

        arx5_desk_plots(rows, base)
    except Exception as err:  # noqa: BLE001 - a plot must never lose a benchmark run
        print(f"bench_arx5_desk: plots not written ({type(err).__name__}: {err})", file=sys.stderr)


if __name__ == "__main__":
    main()
