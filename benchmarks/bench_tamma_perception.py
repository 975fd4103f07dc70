"""The tamma policy's perception alone, in bench_tamma's setting: does the coarse world it builds
from the scan hold the instruction's objects, where the simulator has them?

For each task kind and seed, the same room and instruction ``lerobot-eval`` gives episode ``seed``
(``--env.type=tamma_room``, D435-like noise, 160x120 scan views), then the policy's own perception
(``Perception.load_scan`` + ``coarse_world``: segmentation, fusion, depth-hole completion, the
query). Every object the task names is compared with the simulator's ground truth: found (its
coarse centre within 5 cm in the table plane), found elsewhere (another object or > 5 cm off), or
the episode aborts with the policy's message. No arm, no base, no refinement: a minute per room
instead of five, so perception failures can be counted on many rooms.

    python benchmarks/bench_tamma_perception.py --tasks pick_place pour --seeds 100-109
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402

from bench_segmentation import parse_seeds  # noqa: E402  (seed lists such as 100-109 or 1,3,5-7)
from docsection import write_section  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results" / "bench_tamma_perception.jsonl"
ROLES = ("object", "target", "into")


def one_room(kind: str, seed: int, a, cache: Path) -> dict:
    from tamma_lerobot import rig as rigs
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv
    from tamma_lerobot.perception.query import parse_instruction
    from tamma_lerobot.policies.tamma.configuration_tamma import TammaConfig
    from tamma_lerobot.policies.tamma.perceive import Perception
    from tamma_lerobot.policies.tamma.pipeline import TaskAborted

    rig = f"bench_perception_{kind}_{seed}"
    env = TammaRoomEnv(task=kind, width=a.width, height=a.height, scan_views=a.scan_views, room_views=0,
                       noise=a.noise, rig=rig)
    try:
        _, info = env.reset(seed=seed)
        gt = {o["name"]: o for o in env.sim.ground_truth_objects()}
        # a cache folder per room and task: the same room's scan is not reused from another task, so
        # every row times segmentation, completion, fusion and the memory build
        cfg = TammaConfig(depth_completion=a.completion, cache_dir=str(cache / f"{kind}_{seed}"), rig=rig)
        row = {"task_kind": kind, "seed": seed, "task": env.task, "instruction": info["instruction"],
               "completion": a.completion, "noise": a.noise, "scan_views": a.scan_views,
               "resolution": f"{a.width}x{a.height}"}
        t = time.perf_counter()
        p = Perception(cfg)
        p.load_scan(rigs.get(rig, "scan"))
        try:
            world, task = p.coarse_world(parse_instruction(info["instruction"]), rigs.get(rig, "base_map"))
        except TaskAborted as err:
            row.update(result="abort", message=str(err))
            return row
        finally:
            row["perception_s"] = round(time.perf_counter() - t, 1)
        steps = task["steps"] if task["kind"] == "long" else [task]
        true_steps = env.task["steps"] if env.task["kind"] == "long" else [env.task]
        roles = []
        for st, true in zip(steps, true_steps, strict=True):
            for role in ROLES:
                if role not in st or role not in true:
                    continue
                truth = gt[true[role]]
                est = world.objects[st[role]]
                err = float(np.linalg.norm(np.asarray(est["centre"])[:2] - np.asarray(truth["centre"])[:2]))
                roles.append({"role": role, "true": true[role], "found": st[role], "error_m": round(err, 4),
                              "category": est["category"], "true_category": truth["category"],
                              "ok": err <= a.tolerance})
        row["roles"] = roles
        row["result"] = "found" if all(r["ok"] for r in roles) else "elsewhere"
        return row
    finally:
        env.close()


def _key(r: dict) -> tuple:
    return (r["task_kind"], r["seed"], r.get("scan_views", 12), r.get("resolution", "160x120"), r["completion"],
            r["noise"])


def _setting(r: dict) -> tuple:
    """(scan views per table, scan resolution) of a row: rows of other settings are kept side by side."""
    return r.get("scan_views", 12), r.get("resolution", "160x120")


def table(rows: list[dict], a) -> str:
    """One row per task and scan density (rows of earlier runs with other ``--scan-views`` stay)."""
    lines = ["## TaMMa perception alone, in the policy's setting (`benchmarks/bench_tamma_perception.py`)", "",
             f"`python benchmarks/bench_tamma_perception.py --tasks {' '.join(a.tasks)} --seeds {a.seeds} "
             "[--scan-views N] [--width W --height H]`: the room and instruction of lerobot-eval's episode for each "
             f"seed (bench_tamma's seeds), D435-like noise {'on' if a.noise else 'off'}, scan views of WxH pixels "
             f"(160x120 by default; N per table, 12 by default), depth_completion={a.completion}; the policy's own "
             "segmentation, fusion and query. A "
             f"task's objects are found when each coarse centre is within {a.tolerance * 100:.0f} cm of the "
             "simulator's (table plane). No arm, base or refinement runs.", "",
             "| task | scan views per table | scan resolution | rooms | all task objects found | found elsewhere | "
             "aborted | median perception s (scan -> memory -> query) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    order = list(dict.fromkeys(r["task_kind"] for r in rows))
    groups = sorted(dict.fromkeys((r["task_kind"], _setting(r)) for r in rows),
                    key=lambda g: (order.index(g[0]), g[1][0], int(g[1][1].split("x")[0])))
    for kind, setting in groups:
        rs = [r for r in rows if r["task_kind"] == kind and _setting(r) == setting]
        n = lambda res: sum(r["result"] == res for r in rs)  # noqa: E731
        secs = sorted(r["perception_s"] for r in rs)
        lines.append(f"| {kind} | {setting[0]} | {setting[1]} | {len(rs)} | {n('found')} | {n('elsewhere')} | "
                     f"{n('abort')} | {secs[len(secs) // 2]:.0f} |")
    for setting in sorted({_setting(r) for r in rows}, key=lambda s: (s[0], int(s[1].split("x")[0]))):
        rs = [r for r in rows if _setting(r) == setting]
        lines.append(f"| all | {setting[0]} | {setting[1]} | {len(rs)} | {sum(r['result'] == 'found' for r in rs)} | "
                     f"{sum(r['result'] == 'elsewhere' for r in rs)} | {sum(r['result'] == 'abort' for r in rs)} | - |")
    lines += ["", "Each failure (seed, scan views, resolution: what the task names -> what perception gave):", ""]
    for r in sorted(rows, key=lambda r: (_setting(r), r["task_kind"], r["seed"])):
        where = f"{r['task_kind']} {r['seed']} ({r.get('scan_views', 12)} views, {r.get('resolution', '160x120')})"
        if r["result"] == "abort":
            lines.append(f"- {where}: aborted: {r['message'][:160]}")
        elif r["result"] == "elsewhere":
            bad = [f"{x['role']} {x['true']} -> {x['found']} ({x['category']}, {x['error_m'] * 100:.1f} cm)"
                   for x in r["roles"] if not x["ok"]]
            lines.append(f"- {where}: {'; '.join(bad)}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", nargs="+", default=["pick_place", "stack", "pour", "tidy_up"])
    ap.add_argument("--seeds", default="100-109")
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--height", type=int, default=120)
    ap.add_argument("--scan-views", type=int, default=12)
    ap.add_argument("--completion", default="shape_prior", choices=["shape_prior", "none", "classical"])
    ap.add_argument("--clean", dest="noise", action="store_false")
    ap.add_argument("--tolerance", type=float, default=0.05)
    ap.add_argument("--cache", default=None, help="scene-memory cache (default: a fresh temporary folder)")
    ap.add_argument("--no-doc", action="store_true")
    ap.add_argument("--table-only", action="store_true", help="tabulate the committed results, run nothing")
    a = ap.parse_args()
    cache = Path(a.cache) if a.cache else Path(tempfile.mkdtemp(prefix="tamma_perception_"))
    rows = []
    for kind in a.tasks if not a.table_only else ():
        for seed in parse_seeds(a.seeds):
            r = one_room(kind, seed, a, cache)
            print(json.dumps({k: r[k] for k in ("task_kind", "seed", "result")} | {"detail": r.get("message") or [
                (x["role"], x["found"], x["error_m"]) for x in r.get("roles", []) if not x["ok"]]}), flush=True)
            rows.append(r)
    # keep the rows of other settings (another --scan-views); this run's rows replace their own
    new = {_key(r) for r in rows}
    old = [json.loads(x) for x in RESULTS.read_text().splitlines() if x.strip()] if RESULTS.exists() else []
    rows = [r for r in old if _key(r) not in new] + rows
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("".join(json.dumps(r, default=str) + "\n" for r in rows))
    text = table(rows, a)
    print(text)
    if not a.no_doc:
        write_section("bench_tamma_perception", text)


if __name__ == "__main__":
    sys.exit(main())
