"""TaMMa in rooms of 3, 6 and 10 subscenes (the paper's appendix: "about 200 m^2 with about 10
subscenes", obstacles on the way): what the scan and the scene memory cost as the room grows, and
whether the four tasks still succeed in the 10-subscene room.

    python benchmarks/bench_tamma_scale.py                  # 5 test rooms: pick & place at 3 and 6 tables, all four tasks at 10 (ours and the oracle)
    python benchmarks/bench_tamma_scale.py --table-only     # tabulate the committed episodes again
    python benchmarks/bench_tamma_scale.py --tables 10 --tasks pour --episodes 5

Each room is ``--env.layout=tables_<n>`` (``sim.tamma_room.scene``: n tables of drawn size and height
in 20 m^2 per table, boxes and chairs at the fixed rooms' density) with test-split object families
and the policy's family templates, D435 noise, 12 scan views per table at 320x240; every episode runs
through ``bench_tamma.py`` (``lerobot-eval``) with ``--tag scale``, whose episode lines are committed in
``benchmarks/results/bench_tamma_tables_<n>_families_test_templates_family_scale/``. The numbers come
from the policy's own report in those lines: the scan's views and megabytes, the wall seconds of the
semantics (segmentation, completion, registration, fusion) and of the Gaussian memory (never cached:
each run has a fresh cache), the Gaussians, the process's peak resident memory, the query's time and
the episode's CPU seconds from the instruction to the end. Rooms are test seeds from 10004, never used
to tune anything; the section of docs/benchmarks.md and docs/img/bench_tamma_scale.png are rebuilt.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from bench_tamma import failure_cause
from docsection import cpu_line, write_section

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
TASKS = ("pick_place", "stack", "pour", "tidy_up")
AREA_PER_TABLE_M2 = 20.0  # sim.tamma_room.scene.AREA_PER_SUBSCENE_M2 (not imported: no MuJoCo for a table)


def results_dir(n: int) -> Path:
    return RESULTS / f"bench_tamma_tables_{n}_families_test_templates_family_scale"


def rows_of(n: int, task: str, variant: str = "ours") -> list[dict]:
    f = results_dir(n) / f"{task}_{variant}.jsonl"
    return [json.loads(x) for x in f.read_text().splitlines() if x.strip()] if f.exists() else []


def run(n: int, tasks: list[str], variant: str, a) -> None:
    cmd = [sys.executable, str(REPO / "benchmarks" / "bench_tamma.py"), "--tasks", *tasks, "--variants", variant,
           "--episodes", str(a.episodes), "--seed", str(a.seed), "--objects", "families", "--split", "test",
           "--templates", "family", "--layout", f"tables_{n}", "--tag", "scale", "--out", str(Path(a.out) / f"tables_{n}")]
    print(" ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)


def _med(xs):
    xs = sorted(x for x in xs if x is not None)
    return xs[len(xs) // 2] if xs else None


def _max(xs):
    xs = [x for x in xs if x is not None]
    return max(xs) if xs else None


def scale_rows(tables: list[int]) -> list[dict]:
    """Per room size: medians over every episode run there (any task) of what the policy reported."""
    out = []
    for n in tables:
        rows = [r for t in TASKS for r in rows_of(n, t)]
        if not rows:
            continue
        per = [(r.get("policy") or {}) for r in rows]
        went = [r for r in rows if (r.get("policy") or {}).get("stage") != "abort"]
        perc = [p.get("perception") or {} for p in per]
        # build times where the build ran (the tasks of one room size share a cache: a room seen by an
        # earlier task loads its semantics and memory)
        sem_built = [q for q in perc if q.get("semantics_cached") is False]
        mem_built = [q for q in perc if q.get("memory_cached") is False]
        out.append({
            "n": n, "area_m2": n * AREA_PER_TABLE_M2, "episodes": len(rows),
            "commits": sorted({r.get("commit") or "?" for r in rows}),
            "views": _med([(q.get("scan") or {}).get("views") for q in perc]),
            "scan_mb": _med([(q.get("scan") or {}).get("mb") for q in perc]),
            "built": len(sem_built),
            "semantics_s": _med([(q.get("build_s") or {}).get("semantics") for q in sem_built]),
            "memory_s": _med([(q.get("build_s") or {}).get("memory") for q in mem_built]),
            "gaussians": _med([q.get("n_gaussians") for q in perc]),
            "rss_mb": _max([q.get("peak_rss_mb") for q in perc]),
            "query_s": _med([((r.get("policy") or {}).get("timings_s") or {}).get("query") for r in went]),
            # an episode that perception aborted ends in seconds: the episode times are the others'
            "past": len(went), "cpu_s": _med([r.get("cpu_s") for r in went]),
            "cpu_max_s": _max([r.get("cpu_s") for r in went]),
            "sim_s": _med([r.get("completion_time_s") or (r.get("policy") or {}).get("sim_s") for r in went]),
        })
    return out


def success_rows(n: int) -> list[dict]:
    out = []
    for t in TASKS:
        for v in ("ours", "oracle"):
            rows = rows_of(n, t, v)
            if not rows:
                continue
            fails = [f"{r['seed']}: {failure_cause(r)}" for r in rows if not r.get("success")]
            out.append({"task": t, "variant": v, "ok": sum(bool(r.get("success")) for r in rows), "n": len(rows),
                        "seeds": f"{min(r['seed'] for r in rows)}-{max(r['seed'] for r in rows)}",
                        "commits": sorted({r.get("commit") or "?" for r in rows}), "fails": fails,
                        "cpu_s": _med([r.get("cpu_s") for r in rows]), "cpu_max_s": _max([r.get("cpu_s") for r in rows])})
    return out


def _f(x, fmt="{:.1f}"):
    return "-" if x is None else fmt.format(x)


def table(tables: list[int]) -> str:
    sc = scale_rows(tables)
    lines = ["## TaMMa at the paper's scale: 3, 6 and 10 subscenes", "",
             "`python benchmarks/bench_tamma_scale.py`: generated rooms `--env.layout=tables_<n>` (n tables of drawn "
             "size and height, 20 m^2 of floor per table, boxes and chairs on the way at the fixed rooms' density), "
             "test-split object families, `--policy.templates=family`, D435 noise, 12 scan views per table at "
             "320x240, test seeds from 10004 (no constant was tuned on them). Two episodes ran at a time on this "
             f"2-core machine ({cpu_line()}): wall times include that load. Medians over the room's episodes; "
             "build times over the episodes that built the room's semantics and memory (*builds*: the tasks of a "
             "room size share a cache, so a room an earlier task saw is loaded); query and episode times over the "
             "episodes that got past perception (an abort ends in seconds); memory is the evaluating process's "
             "peak (simulator, renderer and policy together). In brackets: the ratio to the smallest room's.", "",
             "| tables | floor m^2 | episodes | scan views | scan MB | builds | semantics build s | Gaussian memory build s "
             "| Gaussians | peak RSS MB | query s | episodes past perception | their CPU s, median (max) "
             "| their simulated s to success or end | commit |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    base = sc[0] if sc else {}

    def x(r, k, fmt="{:.1f}"):  # the value, and its ratio to the smallest room's (the baseline of this run)
        v, b = r.get(k), base.get(k)
        return _f(v, fmt) + (f" ({v / b:.1f}x)" if v is not None and b and r is not base else "")

    for r in sc:
        lines.append(f"| {r['n']} | {r['area_m2']:.0f} | {r['episodes']} | {_f(r['views'], '{:d}')} | {_f(r['scan_mb'])} | {r['built']} "
                     f"| {x(r, 'semantics_s')} | {x(r, 'memory_s')} | {_f(r['gaussians'], '{:,d}')} | {x(r, 'rss_mb', '{:.0f}')} "
                     f"| {_f(r['query_s'], '{:.3f}')} | {r['past']} | {_f(r['cpu_s'], '{:.0f}')} ({_f(r['cpu_max_s'], '{:.0f}')}) "
                     f"| {_f(r['sim_s'], '{:.0f}')} | {', '.join(r['commits'])} |")
    big = max(tables)
    succ = success_rows(big)
    if succ:
        lines += ["", f"Success in the {big}-subscene room ({big * AREA_PER_TABLE_M2:.0f} m^2), each task on its own test "
                      "rooms, run whole at one commit; \"oracle\" is the same runner and skills on the simulator's exact "
                      "poses and shapes (`--policy.world=oracle`, an upper bound), on the same rooms. The paper reports "
                      "this room only as \"successfully evaluated\", without a rate.", "",
                  "| task | runner | success | rooms | episode CPU s, median (max) | failures | commit |",
                  "|---|---|---|---|---|---|---|"]
        for r in succ:
            lines.append(f"| {r['task']} | {r['variant']} | {r['ok']}/{r['n']} | {r['seeds']} | {_f(r['cpu_s'], '{:.0f}')} "
                         f"({_f(r['cpu_max_s'], '{:.0f}')}) | {'; '.join(r['fails']) or 'none'} | {', '.join(r['commits'])} |")
    return "\n".join(lines)


def plot(tables: list[int], out_png: Path) -> Path | None:
    sc = scale_rows(tables)
    if len(sc) < 2:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = [r["n"] for r in sc]
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.4))
    ax[0].plot(n, [r["semantics_s"] for r in sc], "o-", label="semantics")
    ax[0].plot(n, [r["memory_s"] for r in sc], "s-", label="Gaussian memory")
    ax[0].set(xlabel="subscenes", ylabel="build wall s", title="scene memory build")
    ax[0].legend()
    ax[1].plot(n, [r["scan_mb"] for r in sc], "o-", label="scan MB")
    ax[1].plot(n, [r["rss_mb"] for r in sc], "s-", label="peak RSS MB")
    ax[1].set(xlabel="subscenes", ylabel="MB", title="scan and memory")
    ax[1].legend()
    ax[2].plot(n, [r["cpu_s"] for r in sc], "o-", label="episode CPU s")
    ax[2].plot(n, [1000 * r["query_s"] for r in sc], "s-", label="query ms")
    ax[2].set(xlabel="subscenes", title="episode and query")
    ax[2].legend()
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tables", nargs="+", type=int, default=[3, 6, 10])
    ap.add_argument("--tasks", nargs="+", default=None, choices=TASKS,
                    help="tasks per room size (default: pick & place, and all four in the largest room)")
    ap.add_argument("--variants", nargs="+", default=["ours", "oracle"], choices=("ours", "oracle"),
                    help="runners in the largest room (the smaller rooms run ours only)")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=10004)
    ap.add_argument("--table-only", action="store_true")
    ap.add_argument("--no-doc", action="store_true")
    ap.add_argument("--out", default=str(REPO / "runs" / "bench_tamma_scale"))
    a = ap.parse_args()
    tables = sorted(a.tables)
    if not a.table_only:
        for n in tables:
            tasks = a.tasks or (list(TASKS) if n == max(tables) else ["pick_place"])
            for v in a.variants if n == max(tables) else ["ours"]:
                todo = [t for t in tasks if len(rows_of(n, t, v)) < a.episodes]
                if todo:
                    run(n, todo, v, a)
    text = table(tables)
    print(text)
    if not a.no_doc:
        png = plot(tables, REPO / "docs" / "img" / "bench_tamma_scale.png")
        if png is not None:
            text += f"\n\n![scale](img/{png.name})"
        write_section("bench_tamma_scale", text)


if __name__ == "__main__":
    main()
