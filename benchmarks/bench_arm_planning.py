"""Benchmark: Panda arm planning on a table scene (IK, RRT-Connect + shortcutting, ruckig timing).

Usage: python benchmarks/bench_arm_planning.py [--n 50] [--seed 0] [--no-write]
Writes the `bench_arm_planning` section of docs/benchmarks.md (the rest of the file is kept).

Scene (arm frame, panda_link0): the base, a 0.74 m table (its top 0.34 m above the arm mount, as in the sim room), a shelf
0.42 m above the right half of the table on two posts, a divider, a box and a can. Each problem
starts at READY_Q; its goal is the collision-free IK of a random grasp pose 4-20 cm above the table
(TCP pointing down within 25 degrees, random yaw; a pose without one is drawn again).
Baseline, measured in the same run on the same problems and seeds: the raw RRT-Connect path
without shortcutting, time-parameterised the same way.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
from docsection import write_section

from tamma_lerobot.planning.arm import PandaPlanner, PlanningFailed, UnreachablePose
from tamma_lerobot.robots.mobile_panda import assets, geometry

TABLE_Z = 0.74 - geometry.BASE_HEIGHT_M  # a 0.74 m table (the sim room's) in the arm frame


def pose(p, R=None) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    if R is not None:
        T[:3, :3] = R
    return T


def build_scene(planner: PandaPlanner) -> None:
    planner.add_box("table", (0.7, 1.2, 0.04), pose([0.65, 0.0, TABLE_Z - 0.02]))
    # a shelf over the right half of the table on two posts, a divider, a box and a can on the left
    planner.add_box("shelf", (0.34, 0.5, 0.02), pose([0.6, -0.3, TABLE_Z + 0.42]))
    for i, y in enumerate((-0.08, -0.52)):
        planner.add_box(f"post{i}", (0.03, 0.03, 0.42), pose([0.75, y, TABLE_Z + 0.21]))
    planner.add_box("divider", (0.3, 0.02, 0.25), pose([0.6, 0.0, TABLE_Z + 0.125]))
    planner.add_box("box", (0.1, 0.1, 0.2), pose([0.6, 0.25, TABLE_Z + 0.1]))
    planner.add_cylinder("can", 0.04, 0.24, pose([0.42, 0.15, TABLE_Z + 0.12]))


def random_grasp_pose(rng) -> np.ndarray:
    p = [rng.uniform(0.3, 0.65), rng.uniform(-0.45, 0.45), TABLE_Z + rng.uniform(0.04, 0.2)]
    yaw, tilt, tilt_dir = rng.uniform(-math.pi, math.pi), math.radians(rng.uniform(0, 25)), rng.uniform(0, 2 * math.pi)
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])
    axis = np.array([math.cos(tilt_dir), math.sin(tilt_dir), 0.0])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R = (np.eye(3) + math.sin(tilt) * K + (1 - math.cos(tilt)) * K @ K) @ R
    return pose(p, R)


def stats(xs):
    return (float(np.median(xs)), float(np.percentile(xs, 95))) if len(xs) else (float("nan"), float("nan"))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=10.0)
    ap.add_argument("--no-write", action="store_true")
    a = ap.parse_args()

    planner = PandaPlanner(seed=a.seed)
    build_scene(planner)
    q0 = np.array(assets.READY_Q)
    rng = np.random.default_rng(a.seed)
    rec = {k: [] for k in ("ik", "ik_fail", "rrt", "shortcut", "plan", "plan_base", "tp", "tp_base", "len_raw", "len",
                           "dur", "dur_base", "n_wp_raw")}
    n_plan_fail = n_rrt = n_free = n_free_base = 0
    fails, fail_reasons = [], {}
    for i in range(a.n):
        for _ in range(50):  # draw grasp poses until one has a collision-free IK solution
            T = random_grasp_pose(rng)
            t = time.perf_counter()
            try:
                q_goal = planner.ik(T, q_seed=q0)
                rec["ik"].append(time.perf_counter() - t)
                break
            except UnreachablePose as e:
                rec["ik_fail"].append(time.perf_counter() - t)
                fail_reasons[e.reason] = fail_reasons.get(e.reason, 0) + 1
        else:
            raise RuntimeError("50 random grasp poses in a row had no IK solution: the scene is wrong")
        try:
            path = planner.plan(q0, q_goal, timeout_s=a.timeout, seed=a.seed + i)
            base = planner.plan(q0, q_goal, timeout_s=a.timeout, seed=a.seed + i, shortcut=False)
        except PlanningFailed as e:
            n_plan_fail += 1
            fails.append(f"plan: {e}")
            continue
        n_rrt += len(path.raw_waypoints) > 2
        rec["rrt"].append(path.info["rrt_s"])
        rec["shortcut"].append(path.info["shortcut_s"])
        rec["plan"].append(path.info["planning_s"])
        rec["plan_base"].append(base.info["planning_s"])
        rec["len_raw"].append(path.raw_length())
        rec["n_wp_raw"].append(len(path.raw_waypoints))
        rec["len"].append(path.length())
        t = time.perf_counter()
        traj = planner.time_parameterize(path)
        rec["tp"].append(time.perf_counter() - t)
        t = time.perf_counter()
        traj_base = planner.time_parameterize(base)
        rec["tp_base"].append(time.perf_counter() - t)
        rec["dur"].append(traj.duration)
        rec["dur_base"].append(traj_base.duration)
        n_free += planner.check_trajectory(traj) is None
        n_free_base += planner.check_trajectory(traj_base) is None
        print(f"{i:3d} ik {rec['ik'][-1] * 1e3:6.1f} ms  plan {rec['plan'][-1] * 1e3:7.1f} ms "
              f"({path.info['iterations']} it)  len {path.raw_length():.2f} -> {path.length():.2f} rad  "
              f"dur {traj_base.duration:.2f} -> {traj.duration:.2f} s", flush=True)

    ms = {k: tuple(x * 1e3 for x in stats(rec[k])) for k in ("ik", "ik_fail", "rrt", "shortcut", "plan", "plan_base", "tp",
                                                              "tp_base")}
    n_ok = len(rec["plan"])
    len_ratio = np.array(rec["len"]) / np.array(rec["len_raw"])
    dur_ratio = np.array(rec["dur"]) / np.array(rec["dur_base"])
    rrt = np.array(rec["n_wp_raw"]) > 2
    import pinocchio
    import ruckig

    lines = [
        "## Panda arm planning (IK, RRT-Connect + shortcutting, ruckig)",
        "",
        (f"`python benchmarks/bench_arm_planning.py --n {a.n} --seed {a.seed}`. {os.cpu_count()} CPU cores "
        f"({platform.machine()}, shared with other jobs), no GPU; pinocchio {pinocchio.__version__} + coal, "
        f"ruckig {ruckig.__version__}. Table scene in the arm frame (a 0.74 m table, its top 0.34 m above the mount, a shelf "
        "over half of it on two posts, a divider, a box, a can), start READY_Q, goal = collision-free IK of a "
        "random grasp pose 4-20 cm above the table (TCP down within 25 deg). Edges checked every 0.02 rad, "
        "1 cm planning clearance, 50 random shortcuts + a greedy pass; timing with velocity scaling 0.5, "
        "acceleration/jerk scaling 0.3 and the 0.2 m/s TCP cap."),
        "",
        (f"Problems: {a.n} (grasp poses drawn until one had an IK solution: {len(rec['ik']) + len(rec['ik_fail'])} "
        f"drawn, rejected as {', '.join(f'{k} {v}' for k, v in sorted(fail_reasons.items())) or 'none'}); "
        f"planned: {n_ok} ({n_rrt} needed RRT, the rest were one direct edge); planning failures: {n_plan_fail}; "
        f"trajectories collision-free on the dense 5 ms check: {n_free}/{n_ok} shortcut, {n_free_base}/{n_ok} "
        "baseline."),
        "",
        "| stage | median ms | p95 ms |",
        "|---|---:|---:|",
        f"| IK (collision-free, multi-seed), solved | {ms['ik'][0]:.1f} | {ms['ik'][1]:.1f} |",
        f"| IK, rejected pose (all seeds tried) | {ms['ik_fail'][0]:.1f} | {ms['ik_fail'][1]:.1f} |",
        f"| RRT-Connect | {ms['rrt'][0]:.1f} | {ms['rrt'][1]:.1f} |",
        f"| shortcutting | {ms['shortcut'][0]:.1f} | {ms['shortcut'][1]:.1f} |",
        f"| planning total (ours: RRT-Connect + shortcut) | {ms['plan'][0]:.1f} | {ms['plan'][1]:.1f} |",
        f"| planning total (baseline: no shortcut) | {ms['plan_base'][0]:.1f} | {ms['plan_base'][1]:.1f} |",
        f"| time parameterisation, shortcut path | {ms['tp'][0]:.1f} | {ms['tp'][1]:.1f} |",
        f"| time parameterisation, raw path | {ms['tp_base'][0]:.1f} | {ms['tp_base'][1]:.1f} |",
        "",
        "| path | joint-space length median / p95 rad | trajectory duration median / p95 s |",
        "|---|---:|---:|",
        "| baseline: raw RRT-Connect | {:.2f} / {:.2f} | {:.2f} / {:.2f} |".format(*stats(rec["len_raw"]),
                                                                                 *stats(rec["dur_base"])),
        "| ours: shortcut | {:.2f} / {:.2f} | {:.2f} / {:.2f} |".format(*stats(rec["len"]), *stats(rec["dur"])),
        (f"| ours / baseline (median of per-problem ratios) | {np.median(len_ratio):.2f} | "
         f"{np.median(dur_ratio):.2f} |"),
        "",
        "Medians over the {} problems that needed RRT: length ratio {:.2f}, duration ratio {:.2f}, "
        "RRT-Connect {:.1f} ms, shortcutting {:.1f} ms.".format(
            int(rrt.sum()), *(float(np.median(x[rrt])) if rrt.any() else float("nan") for x in (
                len_ratio, dur_ratio, np.array(rec["rrt"]) * 1e3, np.array(rec["shortcut"]) * 1e3))),
    ]
    if fails:
        lines += ["", "Failures: " + "; ".join(sorted(set(fails)))]
    text = "\n".join(lines)
    print(text)
    if not a.no_write:
        write_section("bench_arm_planning", text)


if __name__ == "__main__":
    main()
