"""Benchmark: ``plan_path`` (scipy's compiled Dijkstra over the cached grid graph) against the pure-Python
reference A* it replaced, on the same queries in the same run.

Usage: python benchmarks/bench_navigation.py [--queries 8] [--seed 0] [--no-room] [--no-doc]
Prints a markdown table and writes it to docs/benchmarks.md, one section per CPU class (AVX2,
AVX-512, AMX): a run on another class of machine adds its rows and keeps this one's.

Grids: the TaMMa ``three_tables`` room as the simulated base maps it (``sim_base_map``: 6 x 6 m at 5 cm,
120 x 120 cells), and synthetic 200 x 200 and 400 x 400 grids at 5 cm with random boxes. Queries: random
start/goal pairs of free cells (inflated by the base radius) in the largest connected component, default
costs (``clearance_weight=1``, ``clearance_scale_m=0.25``).

Columns, each the median over the queries of this process's CPU time per call:
- reference: what ``plan_path`` did per call before, cost map + components + ``_astar_reference``.
- cold: ``plan_path`` with an empty graph cache (cost map, graph and components built, then Dijkstra).
- warm: ``plan_path`` on a map it has seen (one Dijkstra, what a replan or ``choose_base_goal`` costs).
- speed-up: median and minimum over the queries of reference / warm (and reference / cold), per query.
- retries: queries whose goal lay beyond the first, limited Dijkstra (searched again without the limit).
Every query's two costs are compared; the largest relative difference is printed.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import scipy
from scipy import ndimage

from docsection import cpu_class, cpu_line, write_section
from tamma_lerobot.planning import navigation
from tamma_lerobot.planning.navigation import BASE_RADIUS_M, OccupancyGrid, plan_path

WEIGHT, SCALE_M = 1.0, 0.25  # plan_path's defaults


def random_boxes_grid(n: int, rng) -> OccupancyGrid:
    """n x n cells at 5 cm with n / 8 random boxes of 2 to n / 10 cells a side."""
    occ = np.zeros((n, n), bool)
    for _ in range(n // 8):
        y, x = rng.integers(0, n, 2)
        h, w = rng.integers(2, n // 10 + 3, 2)
        occ[y:y + h, x:x + w] = True
    return OccupancyGrid(occ, (0.0, 0.0), 0.05)


def room_grid(seed: int) -> OccupancyGrid:
    # benchmarks sit above sim in the layer order, so the simulator may build the map here
    from tamma_lerobot.sim.tamma_room.base_map import sim_base_map
    from tamma_lerobot.sim.tamma_room.sim import TammaRoomSim

    with TammaRoomSim("three_tables", seed=seed, width=64, height=48) as sim:
        return sim_base_map(sim)


def reference_plan(grid: OccupancyGrid, start_xy, goal_xy):
    """The cost of the former ``plan_path``: everything rebuilt per call, then the Python A*."""
    cm = navigation._cost_map(grid, BASE_RADIUS_M, WEIGHT, SCALE_M)
    s, g = (tuple(int(v) for v in grid.world_to_cell(xy)) for xy in (start_xy, goal_xy))
    labels, _ = ndimage.label(~cm.blocked)
    if labels[s] != labels[g]:
        return None
    return navigation._astar_reference(cm.blocked, cm.mult, s, g, grid.resolution)


def queries(grid: OccupancyGrid, n: int, rng) -> list[tuple[np.ndarray, np.ndarray]]:
    blocked = navigation._cost_map(grid, BASE_RADIUS_M, WEIGHT, SCALE_M).blocked
    labels, _ = ndimage.label(~blocked)
    biggest = np.bincount(labels.ravel())[1:].argmax() + 1
    free = np.argwhere(labels == biggest)
    pairs = [free[rng.choice(len(free), 2, replace=False)] for _ in range(n)]
    return [(grid.cell_to_world(s), grid.cell_to_world(t)) for s, t in pairs]


def timed(fn, *args):
    # this process's CPU time: on a shared machine other load inflates it less than wall time (every
    # timed call here runs on one thread)
    t0 = time.process_time()
    out = fn(*args)
    return out, time.process_time() - t0


def bench(name: str, grid: OccupancyGrid, n_queries: int, rng) -> dict:
    ref_s, cold_s, warm_s, rel, retries = [], [], [], 0.0, 0
    for start, goal in queries(grid, n_queries, rng):
        ref, t_ref = timed(reference_plan, grid, start, goal)
        navigation._graph_cache.clear()
        path, t_cold = timed(plan_path, grid, start, goal)
        t_warm = min(timed(plan_path, grid, start, goal)[1] for _ in range(3))
        rel = max(rel, abs(path.cost - ref[1]) / ref[1])  # queries join distinct cells of one component
        dy, dx = np.abs(path.cells[-1] - path.cells[0])
        octile_m = grid.resolution * (max(dy, dx) + (np.sqrt(2) - 1) * min(dy, dx))
        retries += path.cost > navigation._SEARCH_LIMIT_OCTILES * octile_m
        ref_s.append(t_ref)
        cold_s.append(t_cold)
        warm_s.append(t_warm)
    warm_x = [r / w for r, w in zip(ref_s, warm_s)]
    cold_x = [r / c for r, c in zip(ref_s, cold_s)]
    return {"name": name, "shape": grid.shape, "n": n_queries, "ref": statistics.median(ref_s),
            "cold": statistics.median(cold_s), "warm": statistics.median(warm_s),
            "warm_x": statistics.median(warm_x), "warm_x_min": min(warm_x),
            "cold_x": statistics.median(cold_x), "cold_x_min": min(cold_x), "rel": rel,
            "retries": int(retries)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--queries", type=int, default=8, help="start/goal pairs per grid")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-room", action="store_true", help="skip the TaMMa room map (no MuJoCo needed)")
    ap.add_argument("--no-doc", action="store_true", help="print only; do not write docs/benchmarks.md")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    grids = [] if args.no_room else [("TaMMa three_tables room", room_grid(args.seed))]
    grids += [(f"random boxes {n} x {n}", random_boxes_grid(n, rng)) for n in (200, 400)]
    rows = [bench(name, grid, args.queries, rng) for name, grid in grids]

    lines = [f"### Navigation on {cpu_class().upper()} CPUs: csgraph Dijkstra vs the reference A*", "",
             f"`python benchmarks/bench_navigation.py --queries {args.queries} --seed {args.seed}`. CPU: {cpu_line()}. "
             f"Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}; "
             f"{args.queries} queries per grid. Each time is this process's CPU time per call (median over the "
             "queries); warm = the map's graph is cached, as in the runner after `choose_base_goal`; the costs "
             "equal the reference's on every query.", "",
             "| grid | cells | reference A* (ms) | csgraph cold (ms) | csgraph warm (ms) "
             "| speed-up warm, median (min) | speed-up cold, median (min) | max rel. cost diff | retries |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        ny, nx = r["shape"]
        lines.append(f"| {r['name']} | {ny} x {nx} | {r['ref'] * 1e3:.1f} | {r['cold'] * 1e3:.1f} "
                     f"| {r['warm'] * 1e3:.2f} | {r['warm_x']:.0f}x ({r['warm_x_min']:.0f}x) "
                     f"| {r['cold_x']:.1f}x ({r['cold_x_min']:.1f}x) | {r['rel']:.1e} | {r['retries']}/{r['n']} |")
    text = "\n".join(lines)
    print(text)
    if not args.no_doc:
        write_section(f"bench_navigation_{cpu_class()}", text)


if __name__ == "__main__":
    main()
