"""The held-out TaMMa table (issue 18, part 5): every task on the test split, at one commit.

    python benchmarks/bench_tamma_heldout.py                       # ours on 20 rooms per task, 10 long
    python benchmarks/bench_tamma_heldout.py --variants ours ours_star oracle --jobs 2
    python benchmarks/bench_tamma_heldout.py --table-only          # tabulate what has run, run nothing

The protocol: test-split rooms (seeds from 10000, the families' test instances, whose shapes and
colours no development used), three-table rooms (the long task: its four-subscene room), pose errors
and appearance noise on (bench_tamma's defaults for families), the train-family category templates,
the same rooms for every variant. Nothing is tuned on these rooms: a fix found by looking at one of
them makes that room a dev room, and the next table starts on fresh seeds (``--seed``).

The rooms run in chunks of ``--chunk`` episodes per (task, variant), ``--jobs`` chunks at a time, each
chunk a ``bench_tamma.py`` run with its own tag (``<tag>_<task>_<variant>_<first seed>``), so a run
stopped midway loses only the chunks in flight, and running the same command again runs only the
chunks not done. Every episode line must carry one commit: a chunk from another commit stops the
table with a message (finish it from a worktree at that commit, or start a new table on fresh
seeds). The table, with each row's commit and rooms, goes to docs/benchmarks.md (``heldout``
section) once every chunk has run; ``--table-only`` prints it before then.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from bench_tamma import TASKS, VARIANTS, failure_cause, results_folder
from docsection import cpu_line, write_section

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
PAPER = {"pick_place": "9/10 / 8/10", "stack": "7/10 / 5/10", "pour": "5/10 / 3/10", "tidy_up": "7/10 / 5/10",
         "long": "demonstrated, no rate"}


def chunks(a) -> list[tuple[str, str, int, int]]:
    """(task, variant, first seed, episodes) of every chunk, variant by variant, tasks in order."""
    out = []
    for v in a.variants:
        for t in a.tasks:
            n = a.long_rooms if t == "long" else a.rooms
            out += [(t, v, a.seed + k, min(a.chunk, n - k)) for k in range(0, n, a.chunk)]
    return out


def chunk_file(a, t: str, v: str, s: int) -> Path:
    """Where bench_tamma keeps a chunk's episode lines (its ``results_folder`` for the chunk's run)."""
    folder = results_folder(None if t == "long" else "tables_3", False, True, True, "families", "test", "family",
                            f"{a.tag}_{t}_{v}_{s}")
    return RESULTS / folder / f"{t}_{v}.jsonl"


def rows_of(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()] if path.exists() else []


def run_chunk(a, t: str, v: str, s: int, n: int) -> str:
    f = chunk_file(a, t, v, s)
    if len(rows_of(f)) >= n:
        return f"{t}/{v} {s}: done earlier"
    tag = f"{a.tag}_{t}_{v}_{s}"
    cmd = [sys.executable, str(REPO / "benchmarks" / "bench_tamma.py"), "--tasks", t, "--variants", v,
           "--episodes", str(n), "--seed", str(s), "--objects", "families", "--split", "test",
           "--templates", "family", "--tag", tag, "--no-doc", "--out", str(REPO / "runs" / tag),
           *([] if t == "long" else ["--layout", "tables_3"])]
    t0 = time.perf_counter()
    with open(REPO / "runs" / f"{tag}.log", "w") as log:
        rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
    if rc != 0:
        return f"{t}/{v} {s}: FAILED (rc {rc}, see runs/{tag}.log)"
    ok = sum(bool(r.get("success")) for r in rows_of(f))
    return f"{t}/{v} {s}-{s + n - 1}: {ok}/{n} in {time.perf_counter() - t0:.0f} s"


def table(a) -> tuple[str, bool]:
    """The markdown table of what has run, and whether every chunk has."""
    complete = True
    commits = set()
    cells, causes, rooms = {}, {}, {}
    for t, v, s, n in chunks(a):
        rows = rows_of(chunk_file(a, t, v, s))[:n]
        if len(rows) < n:
            complete = False
        commits |= {r.get("commit") for r in rows}
        c = cells.setdefault((t, v), [0, 0])
        c[0] += sum(bool(r.get("success")) for r in rows)
        c[1] += len(rows)
        for r in rows:
            if not r.get("success"):
                k = failure_cause(r)
                causes.setdefault((t, v), {}).setdefault(k, []).append(r["seed"])
        rooms[t] = (a.seed, a.seed + (a.long_rooms if t == "long" else a.rooms) - 1)
    if len(commits - {None}) > 1:
        raise SystemExit(f"the chunks ran at several commits ({sorted(c for c in commits if c)}): a table is one "
                         "commit's; finish it from a worktree at one of them, or start a new one on fresh seeds")
    commit = next(iter(commits - {None}), "not run")
    head = "| task | rooms | " + " | ".join(a.variants) + " | paper ours / ours* |"
    lines = [f"Test split at {commit}: rooms never used in development (seeds {a.seed}.., the families' test "
             f"instances), three-table rooms (the long task: its four-subscene room), pose errors and appearance "
             f"noise on, train-family templates; {cpu_line()}. `python benchmarks/bench_tamma_heldout.py "
             f"--seed {a.seed} --rooms {a.rooms} --long-rooms {a.long_rooms} --variants {' '.join(a.variants)}`"
             + ("" if complete else " (**incomplete: chunks still to run**)") + ".", "",
             head, "|" + "---|" * (head.count("|") - 1)]
    for t in a.tasks:
        vals = [f"{cells[(t, v)][0]}/{cells[(t, v)][1]}" if cells.get((t, v), [0, 0])[1] else "not run"
                for v in a.variants]
        lines.append(f"| {t} | {rooms[t][0]}-{rooms[t][1]} | " + " | ".join(vals) + f" | {PAPER[t]} |")
    lines += ["", "Why episodes failed (rooms):", "", "| task | variant | failures |", "|---|---|---|"]
    for (t, v), ks in sorted(causes.items(), key=lambda kv: (TASKS.index(kv[0][0]), kv[0][1])):
        lines.append(f"| {t} | {v} | " + "; ".join(f"{k}: {', '.join(map(str, ss))}" for k, ss in sorted(ks.items())) + " |")
    return "\n".join(lines), complete


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", type=int, default=10189, help="the first test room (>= 10000), fresh for each table")
    ap.add_argument("--rooms", type=int, default=20, help="rooms per task")
    ap.add_argument("--long-rooms", type=int, default=10)
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    ap.add_argument("--variants", nargs="+", default=["ours"], choices=list(VARIANTS))
    ap.add_argument("--chunk", type=int, default=5, help="episodes per bench_tamma run")
    ap.add_argument("--jobs", type=int, default=2, help="chunks at once (one per core pair is plenty)")
    ap.add_argument("--tag", default="heldout")
    ap.add_argument("--table-only", action="store_true")
    a = ap.parse_args()
    if a.seed < 10000:
        raise SystemExit(f"--seed {a.seed}: the test split starts at 10000 (dev rooms are below it)")
    if min(a.rooms, a.long_rooms, a.chunk, a.jobs) < 1:
        raise SystemExit("--rooms, --long-rooms, --chunk and --jobs must be at least 1")
    if not a.table_only:
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True).stdout.strip()
        if dirty:
            raise SystemExit("the checkout has uncommitted changes: a held-out table runs at one commit "
                             "(commit them, or run from a clean worktree)")
        (REPO / "runs").mkdir(exist_ok=True)
        os.environ.setdefault("HF_HUB_OFFLINE", "1")
        # this checkout's code, also where the installed package is another checkout's (a worktree)
        os.environ["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])
        os.environ.setdefault("MUJOCO_GL", "egl")
        with ThreadPoolExecutor(a.jobs) as pool:
            for msg in pool.map(lambda c: run_chunk(a, *c), chunks(a)):
                print(msg, flush=True)
    text, complete = table(a)
    print(text)
    if complete and not a.table_only:
        write_section("heldout", text)


if __name__ == "__main__":
    main()
