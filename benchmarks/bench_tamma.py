"""TaMMa on the simulated room through LeRobot's own ``lerobot-eval``: success per task with and
without depth completion (the paper's "Ours" / "Ours*"), the time of each stage, and moving while
optimising against the sequential order.

    python benchmarks/bench_tamma.py                       # 10 episodes per task, both variants
    python benchmarks/bench_tamma.py --tasks long --episodes 3   # the four-subscene long task
    python benchmarks/bench_tamma.py --episodes 2 --tasks stack pick_place --variants ours
    python benchmarks/bench_tamma.py --tasks tidy_up --variants ours_star --resume   # 7 rooms kept: run 3 more
    python benchmarks/bench_tamma.py --tasks pick_place --rerun 106   # room 106 again, the other 9 lines kept

Each run is ``lerobot-eval --policy.type=tamma --env.type=tamma_room --env.task=<task>`` with an
``--env.episode_log`` whose lines carry the policy's stage report. Each task/variant's episode
lines are copied to ``benchmarks/results/bench_tamma/<task>_<variant>.jsonl`` (committed, so the
table survives a fresh clone) and the ``bench_tamma`` section of docs/benchmarks.md is rebuilt from
them. ``published_2026-12-13.json`` there holds the counts of the first full run, whose episode
lines were not kept: the table shows them for a task/variant until it is run again.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from bench_segmentation import parse_seeds  # seed lists such as 106 or 103,106
from docsection import write_section

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
RESULTS = REPO / "benchmarks" / "results" / "bench_tamma"
TASKS = ("pick_place", "stack", "pour", "tidy_up", "long")  # long: the four-subscene task (paper's appendix B)
PAPER = {"pick_place": (9, 8), "stack": (7, 5), "pour": (5, 3), "tidy_up": (7, 5)}  # (Ours, Ours*) out of 10
BASELINES = {"HomeRobot": (5, 4, 1, 2), "F3RM": (5, 2, 0, 1)}  # the paper's Table 2; none for the long task
VARIANTS = {"ours": ["--policy.depth_completion=shape_prior"], "ours_star": ["--policy.depth_completion=none"],
            "sequential": ["--policy.depth_completion=shape_prior", "--policy.concurrent=false"],
            "oracle": ["--policy.world=oracle"],
            # the same policy on a denser scan: 16 views per table instead of --scan-views
            "ours_16views": ["--policy.depth_completion=shape_prior", "--env.scan_views=16"]}


def _commit() -> str | None:
    """The code's commit (BENCH_COMMIT when run from a copy of the tree without .git)."""
    if os.environ.get("BENCH_COMMIT"):
        return os.environ["BENCH_COMMIT"]
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              check=True).stdout.strip() or None
    except (OSError, subprocess.CalledProcessError):
        return None


def results_folder(layout, scan_drive: bool, pose_error: bool, appearance_noise: bool, objects: str, split: str,
                   templates: str, tag) -> str:
    """The name of the results folder of a setting (``bench_tamma`` for the published table's own,
    ``bench_tamma_<setting>[_<tag>]`` for any variant of it)."""
    extra = (([layout] if layout else []) + (["scan_drive"] if scan_drive else []) + (["pose_error"] if pose_error else [])
             + (["appearance"] if appearance_noise else []) + ([f"families_{split}"] if objects == "families" else [])
             + ([f"templates_{templates}"] if templates != "catalogue" else []) + ([tag] if tag else []))
    return "_".join(["bench_tamma", *extra])


def resumable(rows: list[dict], a) -> list[dict]:
    """The committed rows a ``--resume`` run extends: episodes ``a.seed``, ``a.seed + 1``... in order,
    at this run's scan resolution (anything else is run again from the start)."""
    keep = []
    for k, r in enumerate(rows):
        if r.get("seed") != a.seed + k or r.get("scan_resolution", "160x120") != scan_resolution(a):
            break
        keep.append(r)
    return keep


def run(task: str, variant: str, a, out: Path) -> list[dict]:
    d = out / f"{task}_{variant}"
    log = d / "episodes.jsonl"
    committed = RESULTS / f"{task}_{variant}.jsonl"
    if a.rerun:  # the committed episodes stay; the named rooms are run again and their lines replaced
        if not committed.exists():
            raise SystemExit(f"--rerun needs the committed episodes of {task}/{variant} ({committed}); run it whole")
        rows = [json.loads(x) for x in committed.read_text().splitlines() if x.strip()]
        for seed in parse_seeds(a.rerun):
            new = _eval(task, variant, a, out / f"{task}_{variant}_seed{seed}", 1, seed)
            rows = [r for r in rows if r.get("seed") != seed] + new
        return _keep(task, variant, sorted(rows, key=lambda r: r["seed"]))
    if log.exists() and not a.force:
        rows = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
        if len(rows) >= a.episodes:
            return _keep(task, variant, rows[: a.episodes])
    done = []
    if a.resume and committed.exists():
        done = resumable([json.loads(x) for x in committed.read_text().splitlines() if x.strip()], a)[: a.episodes]
        if len(done) == a.episodes:
            return _keep(task, variant, done)
    return _keep(task, variant, done + _eval(task, variant, a, d, a.episodes - len(done), a.seed + len(done),
                                             f" (after {len(done)} earlier episodes)" if done else ""))


def _eval(task: str, variant: str, a, d: Path, n: int, seed: int, note: str = "") -> list[dict]:
    """``n`` episodes from ``seed`` through lerobot-eval in the fresh folder ``d``: their episode lines,
    stamped with the scan resolution and the commit."""
    log = d / "episodes.jsonl"
    if d.exists():
        import shutil

        shutil.rmtree(d)
    d.mkdir(parents=True)
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [BIN / "lerobot-eval", "--policy.type=tamma", "--env.type=tamma_room", f"--env.task={task}",
           *([f"--env.layout={a.layout}"] if a.layout else []),
           *(["--env.scan_drive=true"] if a.scan_drive else []),
           f"--env.width={a.width}", f"--env.height={a.height}",
           f"--env.scan_width={a.scan_width}", f"--env.scan_height={a.scan_height}",
           *([] if any(x.startswith("--env.scan_views=") for x in VARIANTS[variant]) else [f"--env.scan_views={a.scan_views}"]),
           "--env.room_views=0", f"--env.noise={str(a.noise).lower()}", f"--env.episode_log={log}",
           f"--env.pose_error={str(a.pose_error).lower()}",
           f"--env.appearance_noise={str(a.appearance_noise).lower()}", f"--env.objects={a.objects}",
           f"--env.object_split={a.split}", f"--policy.templates={a.templates}",
           f"--policy.refine_iters={a.refine_iters}", f"--policy.cache_dir={d.parent / 'cache'}",
           f"--eval.n_episodes={n}", "--eval.batch_size=1", "--eval.use_async_envs=false",
           "--policy.device=cpu", f"--output_dir={d / 'eval'}", f"--seed={seed}", *VARIANTS[variant]]
    t = time.perf_counter()
    with open(d / "eval.log", "w") as f:
        rc = subprocess.call([str(c) for c in cmd], stdout=f, stderr=subprocess.STDOUT, env=env, cwd=d)
    if rc != 0:
        raise SystemExit(f"lerobot-eval failed ({rc}) for {task}/{variant}; see {d / 'eval.log'}")
    stamp = {"scan_resolution": scan_resolution(a), "commit": _commit(), "pose_error": a.pose_error, "appearance_noise": a.appearance_noise,
             "objects": a.objects, "object_split": a.split, "templates": a.templates,
             **({"layout": a.layout} if a.layout else {}), **({"scan_drive": True} if a.scan_drive else {})}
    rows = [json.loads(x) | stamp for x in log.read_text().splitlines() if x.strip()]
    info = json.loads((d / "eval" / "eval_info.json").read_text())
    pc = info["per_group"]["tamma_room"]["pc_success"]
    print(f"{task:10s} {variant:10s} {pc:5.1f}% of {len(rows)} from seed {seed} in {time.perf_counter() - t:.0f} s"
          + note, flush=True)
    return rows


def scan_resolution(a) -> str:
    return f"{a.scan_width}x{a.scan_height}"


def row_scan_resolution(rows: list[dict]) -> str:
    """The scan resolution of a task/variant's episodes (runs before the option existed scanned at the
    wrist camera's 160x120)."""
    return "/".join(sorted({r.get("scan_resolution", "160x120") for r in rows}))


def _keep(task: str, variant: str, rows: list[dict]) -> list[dict]:
    """The episode lines of a task/variant, copied into the repository's results folder."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{task}_{variant}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return rows


def failure_cause(row: dict) -> str:
    """A short name for why an episode failed, from the policy's report in the episode log."""
    p = row.get("policy") or {}
    stage, msg = p.get("stage"), p.get("message") or ""
    if stage == "abort":
        if msg.startswith("nothing in the scene") or msg.startswith("no ") or "there is no subscene" in msg:
            return "abort: object not found"
        if "matches" in msg:
            return "abort: ambiguous (duplicate instances)"
        return "abort: " + msg.split(":")[0][:40]
    if stage:
        return f"stage {stage}"
    judge = row.get("judge")
    if judge:  # the env's success test in its parts, at the episode's end
        names = {"goal": "goal not met in the simulator", "let_go": "the robot still touches an object",
                 "still": "something still moving"}
        if any(k.startswith("step") for k in judge):  # a long task: its steps name the goal that failed
            names["goal"] = None
        failed = [names.get(k, f"{k}'s goal not met") for k, ok in judge.items() if not ok and names.get(k, k)]
        return "the runner finished: " + (", ".join(failed) if failed else "judged too late")
    return "time limit or not judged a success (the runner finished)"


def published(results: dict) -> dict:
    """Counts of earlier runs whose episode lines were not kept, for the task/variants not run since."""
    f = RESULTS / "published_2026-12-13.json"
    if not f.exists():
        return {}
    old = json.loads(f.read_text())
    keep = lambda k: tuple(k.split("/")) not in results  # noqa: E731
    return {"success": {tuple(k.split("/")): v for k, v in old["success"].items() if keep(k)},
            "stage": {t: row for t, row in old.get("stage_rows_ours", {}).items() if keep(f"{t}/ours")},
            "failures": {tuple(k.split("/")): row for k, row in old.get("failure_rows", {}).items() if keep(k)},
            "sequential": old.get("sequential_rows", []) if keep("stack/sequential") else []}


def _max(xs):
    xs = [x for x in xs if x is not None]
    return max(xs) if xs else None


def _median(xs):
    xs = sorted(x for x in xs if x is not None)
    return xs[len(xs) // 2] if xs else None


def table(results: dict, a, old: dict | None = None) -> str:
    """Markdown tables from the episode rows; ``old`` (published()) fills what was not run again."""
    old = old or {}
    old_success = old.get("success", {})
    lines = ["## TaMMa in the simulated room (lerobot-eval --policy.type=tamma)", "",
             f"`python benchmarks/bench_tamma.py --episodes {a.episodes}` on this 2-core CPU (shared), "
             f"{a.width}x{a.height} wrist camera, {a.scan_views} scan views per table at {scan_resolution(a)} "
             f"(`--env.scan_width/scan_height`; a cell says so where its runs scanned at another resolution), "
             f"refine_iters={a.refine_iters}, "
             f"noise={'on' if a.noise else 'off'}, seeds {a.seed}.. (each episode a new randomised room and a "
             "cross-table task; the long task: the four-subscene room). Success from the simulator's state; the "
             "paper's numbers are real-robot trials out of 10. *ours*: `--policy.depth_completion=shape_prior` "
             "(glass found as depth holes and completed before fusion, fine poses from the completed scan views); "
             "*ours\\**: `--policy.depth_completion=none` (glass stays unseen, no completion before the pose); "
             "*oracle poses*: `--policy.world=oracle`, the same runner on ground-truth poses; *ours, 16 views*: "
             "`--variants ours_16views`, ours on a scan of 16 views per table.", "",
             "| task | ours (with depth completion) | ours, 16 views | ours* (without) | oracle poses (upper bound) | "
             "paper ours / ours* | HomeRobot | F3RM |", "|---|---|---|---|---|---|---|---|"]
    for i, t in enumerate(TASKS):
        def cell(v):
            rows = results.get((t, v))
            if not rows:
                return f"{old_success[(t, v)]} (2026-12-13, 160x120 scan)" if (t, v) in old_success else "not run"
            res = row_scan_resolution(rows)
            return f"{sum(r['success'] for r in rows)}/{len(rows)}" + ("" if res == scan_resolution(a) else f" ({res} scan)")
        if t not in PAPER:  # the long task: the paper shows it run, with no success rate
            lines.append(f"| {t} (four subscenes) | {cell('ours')} | {cell('ours_16views')} | {cell('ours_star')} | "
                         f"{cell('oracle')} | demonstrated, no rate | - | - |")
            continue
        lines.append(f"| {t} | {cell('ours')} | {cell('ours_16views')} | {cell('ours_star')} | {cell('oracle')} | "
                     f"{PAPER[t][0]}/10 / "
                     f"{PAPER[t][1]}/10 | {BASELINES['HomeRobot'][i]}/10 | {BASELINES['F3RM'][i]}/10 |")
    lines += ["", "Stage wall times (median s per episode, variant `ours`; query/navigation/refinement overlap when "
              "moving while optimising; imagination runs after them, planning is part of execution):", "",
              "| task | memory (scan -> memory, cached) | query | refinement | navigation | wait for refinement | "
              "imagination | planning | execution | first base motion | execution start | sim s | "
              "episode CPU s, median (max) (instruction to end, incl. simulator) | episode wall s |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for t in TASKS:
        rows = [r for r in results.get((t, "ours"), []) if r.get("policy")]
        if not rows:
            if t in old.get("stage", {}):
                lines.append(old["stage"][t].replace(f"| {t} |", f"| {t} (2026-12-13) |", 1) + " n/m | n/m |")
            continue
        g = lambda k: _median([r["policy"].get("timings_s", {}).get(k) for r in rows])  # noqa: E731
        m = lambda k: _median([r["policy"].get("marks_s", {}).get(k) for r in rows])  # noqa: E731
        f = lambda x: "-" if x is None else f"{x:.1f}"  # noqa: E731
        # rows logged before the env asked the runner for its times at success lack them
        late = "n/r" if any(r["success"] and "execution" not in r["policy"].get("timings_s", {}) for r in rows) else None
        lines.append(f"| {t} | {f(g('memory'))} | {f(g('query'))} | {f(g('refinement'))} | {f(g('navigation'))} | "
                     f"{f(g('wait_refinement'))} | {f(g('imagination'))} | {late or f(g('planning'))} | "
                     f"{late or f(g('execution'))} | "
                     f"{f(m('first_base_motion'))} | "
                     f"{f(m('execution_start'))} | {f(_median([r.get('completion_time_s') for r in rows]))} | "
                     f"{f(_median([r.get('cpu_s') for r in rows]))} ({f(_max([r.get('cpu_s') for r in rows]))}) | "
                     f"{f(_median([r.get('wall_s') for r in rows]))} |")
    lines += ["", "n/r: not recorded. Rows logged before 0a484ae carry the report published when execution "
              "started (the env ends an episode at success while the runner still executes), so a successful "
              "row there has no planning or execution time.", "",
              "Why episodes failed (count per task and variant; from each episode's policy report):", "",
              "| task | variant | failures |", "|---|---|---|"]
    for (t, v), rows in sorted(results.items(), key=lambda kv: (TASKS.index(kv[0][0]), kv[0][1])):
        causes: dict[str, int] = {}
        for r in rows:
            if not r["success"]:
                c = failure_cause(r)
                causes[c] = causes.get(c, 0) + 1
        if rows:
            lines.append(f"| {t} | {v} | {'; '.join(f'{k}: {n}' for k, n in sorted(causes.items(), key=lambda kv: -kv[1])) or 'none'} |")
    for (t, v), row in sorted(old.get("failures", {}).items(), key=lambda kv: (TASKS.index(kv[0][0]), kv[0][1])):
        lines.append(row.replace(f"| {t} | {v} |", f"| {t} | {v} (2026-12-13) |", 1))
    seq = [(t, results.get((t, "ours")), results.get((t, "sequential"))) for t in TASKS]
    seq = [(t, c, s) for t, c, s in seq if c and s]
    # the same rooms for both orders
    seq = [(t, [r for r in c if r["seed"] in {x["seed"] for x in s}], [r for r in s if r["seed"] in {x["seed"] for x in c}])
           for t, c, s in seq]
    seq = [(t, c, s) for t, c, s in seq if c and s]
    if seq or old.get("sequential"):
        lines += ["", "Moving while optimising vs sequential (median over the same seeds): time to first base motion "
                  "and time to the start of execution (s, wall).", "",
                  "| task | first motion, concurrent | first motion, sequential | execution start, concurrent | "
                  "execution start, sequential | ratio |", "|---|---|---|---|---|---|"]
        for t, c, s in seq:
            mc = lambda rows, k: _median([r.get("policy", {}).get("marks_s", {}).get(k) for r in rows])  # noqa: E731
            fc, fs = mc(c, "first_base_motion"), mc(s, "first_base_motion")
            ec, es = mc(c, "execution_start"), mc(s, "execution_start")
            ratio = f"{es / ec:.2f}x" if ec and es else "-"
            lines.append(f"| {t} ({len(c)} rooms) | {fc} | {fs} | {ec} | {es} | {ratio} |")
        lines += [row.replace(" rooms) |", " rooms, 2026-12-13) |", 1) for row in old.get("sequential", [])]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    ap.add_argument("--variants", nargs="+", default=["ours", "ours_star"], choices=list(VARIANTS))
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    ap.add_argument("--scan-views", type=int, default=12)
    ap.add_argument("--scan-width", type=int, default=320, help="scan views' width (the wrist stream stays --width)")
    ap.add_argument("--scan-height", type=int, default=240)
    ap.add_argument("--refine-iters", type=int, default=60)
    ap.add_argument("--clean", dest="noise", action="store_false",
                    help="no D435-like depth noise (default: noise on the scan and the wrist camera, as on the robot)")
    ap.add_argument("--pose-error", action=argparse.BooleanOptionalAction, default=None,
                    help="SLAM base drift and hand-eye error in the poses the policy gets (--env.pose_error). "
                         "Default: on with --objects families (the unseen-object benchmark: what a real robot "
                         "faces), off for the catalogue table, whose published rows were measured on exact "
                         "poses; --no-pose-error gives exact poses. Its episode lines go to their own results "
                         "folder (bench_tamma_..._pose_error...) and docs/benchmarks.md is left alone")
    ap.add_argument("--appearance-noise", action=argparse.BooleanOptionalAction, default=None,
                    help="lighting per room, white balance and RGB sensor noise (--env.appearance_noise); "
                         "default as --pose-error; its own results folder")
    ap.add_argument("--objects", default="catalogue", choices=("catalogue", "families"),
                    help="families: each room draws its objects from tamma_lerobot.sim.tamma_room.families "
                         "(--env.objects); its episode lines go to their own results folder")
    ap.add_argument("--split", default="train", choices=("train", "test"),
                    help="the families' instance set (--env.object_split); the test split is run with "
                         "seeds from 10000")
    ap.add_argument("--templates", default="catalogue", choices=("catalogue", "family"),
                    help="the shapes the policy plans with (--policy.templates): family = the train split's "
                         "typical instance fitted to the estimated size; its own results folder")
    ap.add_argument("--layout", default=None,
                    help="--env.layout for every task (tables_<n>: n tables drawn per room, with --objects families); "
                         "default: the task's own room")
    ap.add_argument("--scan-drive", action="store_true",
                    help="record each episode's scan by driving the tamma_scanner (--env.scan_drive=true)")
    ap.add_argument("--force", action="store_true")
    ap.add_argument("--resume", action="store_true",
                    help="keep the committed episodes of a task/variant (seeds from --seed on, same scan) and run "
                         "only the missing ones")
    ap.add_argument("--rerun", default=None, metavar="SEEDS",
                    help="run only these rooms again (e.g. 106 or 103,106) and replace their lines in the committed "
                         "episodes of each task/variant; the other rooms' lines stay as they were")
    ap.add_argument("--tag", default=None, help="a name for this run's setting: its episode lines go to "
                    "benchmarks/results/bench_tamma_<setting>_<tag>/ and docs/benchmarks.md is left alone")
    ap.add_argument("--no-doc", action="store_true")
    ap.add_argument("--table-only", action="store_true", help="tabulate the runs already in --out, run nothing")
    ap.add_argument("--out", default=str(REPO / "runs" / "bench_tamma"))
    a = ap.parse_args()
    for k in ("pose_error", "appearance_noise"):  # what a real robot faces, by default on unseen objects
        if getattr(a, k) is None:
            setattr(a, k, a.objects == "families")
    folder = results_folder(a.layout, a.scan_drive, a.pose_error, a.appearance_noise, a.objects, a.split,
                            a.templates, a.tag)
    global RESULTS
    if folder != RESULTS.name:  # a variant of the setting: its own results folder, never the published table's rows
        RESULTS = RESULTS.with_name(folder)
        a.no_doc = True
    out = Path(a.out).resolve()  # lerobot-eval runs in each task's directory: every path it gets is absolute
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    for t in a.tasks if not a.table_only else ():
        for v in a.variants:
            results[(t, v)] = run(t, v, a, out)
    # earlier runs of the other tasks/variants stay in the table
    for t in TASKS:
        for v in VARIANTS:
            for log in (RESULTS / f"{t}_{v}.jsonl", out / f"{t}_{v}" / "episodes.jsonl"):
                if (t, v) not in results and log.exists():
                    results[(t, v)] = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
    text = table(results, a, published(results))
    print(text)
    if not a.no_doc:
        write_section("bench_tamma", text)


if __name__ == "__main__":
    main()
