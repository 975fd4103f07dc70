"""PNG plots beside the benchmark tables (docs/img/<bench>_*.png), from the same results.

Called at the end of ``bench_metaworld.py`` and ``bench_arx5_desk.py`` whenever they rewrite their
table; ``python benchmarks/plots.py`` redraws all of them from what ``runs/`` holds:

    docs/img/bench_metaworld_success.png           success per results row (first 20 seeds, all seeds)
    docs/img/bench_metaworld_training_<task>.png   lerobot-train loss of every run found for the task
    docs/img/bench_arx5_desk_success.png           clean vs D435 noise vs the paper's real robot
    docs/img/bench_arx5_desk_training.png          lerobot-train loss per desk task
"""

from __future__ import annotations

import importlib.util
import json
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
IMG = REPO / "docs" / "img"


def load_light(rel: str):
    """A module of ours that needs only its own imports (matplotlib, tqdm), loaded from its file
    without ``tamma_lerobot/__init__`` (which imports torch, MuJoCo and every plugin)."""
    name = "_tamma_light_" + Path(rel).stem
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, REPO / rel)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


_plots = load_light("tamma_lerobot/viz/plots.py")
plot_success_bars, plot_training_curve = _plots.plot_success_bars, _plots.plot_training_curve

PAPER = {"bowl": (70, 14.6), "drawer": (100, 11.1), "lemon_bowl": (30, 55.6), "lemon_drawer": (10, 65.7)}


def _read_rows(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()] if path.is_file() else []


def _run_label(log: Path, fallback: str) -> str:
    text = log.read_text(errors="replace")[:200_000]
    steps = re.search(r"cfg\.steps=(\d+)", text)
    batch = re.search(r"'batch_size':\s*(\d+)", text)
    if steps and batch:
        return f"{fallback}, {steps.group(1)} x {batch.group(1)}"
    return fallback


def metaworld_plots(results: list[dict], run_dirs: list[Path], img_dir: Path = IMG) -> list[Path]:
    out = []
    rows = []
    for r in results:
        first20 = r.get("pc_success_first20", r["pc_success"] if r.get("n_episodes") == 20 else None)
        rows.append({"label": f"{r['task']} | {r['policy']} | {r['steps']} x {r['batch_size']}",
                     "first20": first20, "all": r["pc_success"], "n": f"{r.get('n_episodes')} ep"})
    if rows:
        out.append(plot_success_bars(rows, img_dir / "bench_metaworld_success.png", value_keys=("first20", "all"),
                                     value_labels=("first 20 seeds", "all seeds"), annotate_key="n",
                                     title="MetaWorld: success of the final checkpoint on unseen seeds"))
    tasks = list(dict.fromkeys(r["task"] for r in results))
    for task in tasks:
        runs = {}
        for d in run_dirs:
            for log in sorted((Path(d) / task).glob("train_*.log")):
                policy = log.stem.removeprefix("train_")
                runs[_run_label(log, f"{policy} ({Path(d).name})")] = log
        if runs:
            out.append(plot_training_curve(runs, img_dir / f"bench_metaworld_training_{task}.png",
                                           title=f"{task}: lerobot-train loss"))
    return out


def arx5_desk_plots(rows: list[dict], base: Path, img_dir: Path = IMG) -> list[Path]:
    out = []
    bars = []
    for r in rows:
        label = r["task"] + (" (D435 demos)" if r.get("d435_demos") else "") + f" | {r['demos']} demos"
        bars.append({"label": label, "clean": (r.get("clean") or {}).get("pc_success"),
                     "noisy": (r.get("noisy") or {}).get("pc_success"), "paper": PAPER.get(r["task"], (None,))[0],
                     "n": f"{(r.get('clean') or {}).get('n_episodes', '?')} trials"})
    if bars:
        out.append(plot_success_bars(bars, img_dir / "bench_arx5_desk_success.png",
                                     value_keys=("clean", "noisy", "paper"),
                                     value_labels=("sim, clean depth", "sim, D435 noise", "paper, real robot"),
                                     annotate_key="n", title="ARX5 desk tasks: DP3 success (lerobot-eval)"))
    runs = {}
    for r in rows:
        variant = r["task"] + ("_d435" if r.get("d435_demos") else "")
        log = Path(base) / variant / "train.log"
        if log.is_file():
            runs[_run_label(log, variant)] = log
    if runs:
        out.append(plot_training_curve(runs, img_dir / "bench_arx5_desk_training.png",
                                       title="ARX5 desk tasks: lerobot-train loss (DP3)"))
    return out


def latest_arx5_rows(results: list[dict]) -> list[dict]:
    """The rows the docs table shows: the latest per (task, D435 demos), in the table's order."""
    latest = {(r["task"], r.get("d435_demos", False)): r for r in results}
    return [latest[k] for t in PAPER for k in ((t, False), (t, True)) if k in latest]


def main() -> int:
    written = []
    mw = REPO / "runs" / "bench_metaworld"
    written += metaworld_plots(_read_rows(mw / "results.jsonl"), [mw, REPO / "runs" / "bench_metaworld_matched"])
    desk = REPO / "runs" / "bench_arx5_desk"
    written += arx5_desk_plots(latest_arx5_rows(_read_rows(desk / "results.jsonl")), desk)
    for p in written:
        print(p.relative_to(REPO))
    return 0


if __name__ == "__main__":
    sys.exit(main())
