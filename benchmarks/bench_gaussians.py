"""Benchmark: the TaMMa scene memory (3D Gaussians in plain PyTorch) on a simulated scan.

Usage: python benchmarks/bench_gaussians.py [--quick] [--iters 150] [--threads 1] [--no-write]
Writes the `## Gaussian scene memory` section of docs/benchmarks.md (between the bench_gaussians
markers; the rest of the file is kept).

On ``sim_scan`` of the TaMMa room (seed 0; 3 tables x 20 views + 3 room views, 160x120), with the
simulator's segmentation as instance labels and every 5th view of table_0 held out:

1. coarse build time and Gaussian count;
2. fwd+bwd ms of one training step's render, tiled (tile 8 and 16) against the dense pixels x
   Gaussians reference in the same run (the ratio printed), and how often the K cap bites;
3. held-out PSNR and depth error of table_0 before/after ``refine`` (N iterations);
4. one row at 320x240 (table_0 only): build, tiled fwd+bwd, dense forward.

``--quick``: fewer repeats, 40 refinement iterations at half resolution, no 160x120 dense pass (about
1.5 minutes on the shared 2-core machine; the default run about 4.5, ``--dense-320`` adds 2.5).
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from docsection import write_section  # noqa: E402

from tamma_lerobot.perception.gaussians import rasterize, rasterize_dense  # noqa: E402
from tamma_lerobot.perception.gaussians.model import PARAM_NAMES  # noqa: E402
from tamma_lerobot.perception.scene_memory import SceneMemory  # noqa: E402
from tamma_lerobot.sim.tamma_room.scan import sim_scan  # noqa: E402


def machine() -> str:
    cpu = "unknown CPU"
    try:
        m = re.search(r"model name\s*:\s*(.*)", Path("/proc/cpuinfo").read_text())
        cpu = m.group(1).strip() if m else cpu
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{os.cpu_count()} cores ({cpu}), torch {torch.__version__} with {torch.get_num_threads()} intra-op "
            f"thread(s), Python {platform.python_version()}, load average {load:.1f} at the start")


def scan(width: int, height: int, subscenes=None, room_views: int = 3):
    from tamma_lerobot.sim.tamma_room import TammaRoomSim

    sim = TammaRoomSim(seed=0, width=width, height=height)
    sim.reset(0)
    views = sim_scan(sim, n_views=20, room_views=room_views, subscenes=subscenes)
    labels = []
    for v in views:
        lab = sim.view_segmentation(v)["labels"].astype(np.int64)
        lab[lab == 0] = -1
        labels.append(lab)
    names = list(sim.label_names)
    sim.close()
    held = {v.name for v in [v for v in views if v.subscene == "table_0"][2::5]}
    train = [(v, lab) for v, lab in zip(views, labels, strict=True) if v.name not in held]
    return [v for v, _ in train], [lab for _, lab in train], [v for v in views if v.name in held], names


def step_ms(model, view, fn, repeats: int, scale: float = 1.0, **kw) -> tuple[float, float, dict]:
    """Median fwd and bwd ms of rendering ``view`` (a loss on rgb + depth) with ``fn``."""
    from tamma_lerobot.perception.gaussians.trainer import prepare_targets

    t = prepare_targets([view], scale)[0]
    fw, bw, stats = [], [], {}
    for i in range(repeats + (1 if repeats > 1 else 0)):  # the first of several is a warm-up
        ps = [getattr(model, k).detach().clone().requires_grad_(True) for k in PARAM_NAMES]
        t0 = time.perf_counter()
        out = fn(*ps, t.T, t.intr, **kw)
        t1 = time.perf_counter()
        ((out["rgb"] - t.rgb).abs().mean() + (out["depth"] - t.depth).abs().mean()).backward()
        t2 = time.perf_counter()
        if i or repeats == 1:
            fw.append((t1 - t0) * 1e3)
            bw.append((t2 - t1) * 1e3)
        stats = out["stats"]
    return float(np.median(fw)), float(np.median(bw)), stats


def fwd_ms(model, view, fn, **kw) -> float:
    ps = [getattr(model, k).detach() for k in PARAM_NAMES]
    with torch.no_grad():
        t0 = time.perf_counter()
        fn(*ps, view.T_map_cam, view.intrinsics, **kw)
        return (time.perf_counter() - t0) * 1e3


def cap_table(model, views, caps=(256, 1024), tiles=(8, 16)) -> list[str]:
    rows = []
    for tile in tiles:
        for k in caps:
            capped, dropped, hit_views = [], [], 0
            for v in views:
                with torch.no_grad():
                    st = rasterize(*[getattr(model, n).detach() for n in PARAM_NAMES], v.T_map_cam, v.intrinsics,
                                   tile=tile, k_cap=k)["stats"]
                capped.append(st["n_tiles_capped"] / max(1, st["n_tiles_nonempty"]))
                dropped.append(st["n_pairs_dropped"] / max(1, st["n_pairs"]))
                hit_views += st["n_tiles_capped"] > 0
            rows.append(f"| {tile} | {k} | {hit_views}/{len(views)} | {100 * np.mean(capped):.1f} % | "
                        f"{100 * np.max(capped):.1f} % | {100 * np.mean(dropped):.2f} % |")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--iters", type=int, default=None, help="refinement iterations (default 150, quick 40)")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (1 is fastest on a shared 2-core box)")
    ap.add_argument("--no-write", action="store_true")
    ap.add_argument("--no-big", action="store_true", help="skip the 320x240 row")
    ap.add_argument("--dense-320", action="store_true", help="also time the dense forward at 320x240 (~2.5 min)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    iters = args.iters or (40 if args.quick else 150)
    reps = 2 if args.quick else 4
    t_start = time.perf_counter()
    info = machine()
    print(info)

    t0 = time.perf_counter()
    train, labels, held, names = scan(160, 120)
    t_scan = time.perf_counter() - t0
    t0 = time.perf_counter()
    mem = SceneMemory.build(train, labels, instance_names=names)
    t_build = time.perf_counter() - t0
    model = mem.model
    n_t0 = int((model.subscene == mem.subscenes.index("table_0")).sum())
    print(f"scan {len(train) + len(held)} views {t_scan:.1f} s; build {t_build:.2f} s, {len(model)} Gaussians "
          f"({n_t0} on table_0)")

    view = mem.views_of("table_0")[0]
    timing = []
    for tile in (8, 16):
        f, b, st = step_ms(model, view, rasterize, reps, tile=tile, k_cap=1024)
        timing.append((f"tiled, tile {tile}, K cap 1024", f, b, st))
        print(f"tiled tile={tile}: fwd {f:.0f} ms bwd {b:.0f} ms {st}")
    dense = None
    if not args.quick:
        f, b, _ = step_ms(model, view, rasterize_dense, 1)
        timing.append(("dense reference (pixels x Gaussians)", f, b, None))
        dense = f + b
        print(f"dense: fwd {f:.0f} ms bwd {b:.0f} ms")
    f2, b2, st2 = step_ms(model, view, rasterize, reps, 0.5, tile=8, k_cap=1024)
    timing.append(("tiled, tile 8, at 80x60 (train_scale 0.5)", f2, b2, st2))
    fd2, bd2, _ = step_ms(model, view, rasterize_dense, 1, 0.5)
    timing.append(("dense reference at 80x60", fd2, bd2, None))
    tiled8 = timing[0][1] + timing[0][2]
    ratio_lo = (fd2 + bd2) / (f2 + b2)
    print(f"dense / tiled (tile 8, fwd+bwd): 160x120 {dense / tiled8 if dense else float('nan'):.1f}x, "
          f"80x60 {ratio_lo:.1f}x")

    caps = cap_table(model, held + mem.views_of("table_1")[:4] + mem.views_of("room"))

    scale = 0.5 if args.quick else 1.0
    rep = mem.refine("table_0", iters, eval_views=held, train_scale=scale)
    print(f"refine table_0 {rep.iters} its at {rep.its_per_s:.2f} it/s: {rep.before} -> {rep.after}; "
          f"{rep.n_before} -> {rep.n_after} Gaussians; events {rep.events}")

    big = None
    if not args.no_big:
        t0 = time.perf_counter()
        train2, labels2, held2, _ = scan(320, 240, subscenes=["table_0"], room_views=0)
        mem2 = SceneMemory.build(train2, labels2)
        tb2 = time.perf_counter() - t0
        v2 = mem2.views_of("table_0")[0]
        f, b, st = step_ms(mem2.model, v2, rasterize, max(1, reps // 2), tile=8, k_cap=1024)
        dense_f = fwd_ms(mem2.model, v2, rasterize_dense) if args.dense_320 else None
        big = (len(train2) + len(held2), tb2, len(mem2.model), f, b, st, dense_f)
        print(f"320x240: scan+build {tb2:.1f} s, {len(mem2.model)} Gaussians, tiled fwd {f:.0f} bwd {b:.0f} ms, "
              f"dense fwd {dense_f}")

    total = time.perf_counter() - t_start
    events = "; ".join(f"step {e['step']}: {e['cloned']} cloned, {e['split']} split, {e['pruned']} pruned"
                       for e in rep.events) or "no densification step in this run"
    lines = [
        "## Gaussian scene memory",
        "",
        f"`python benchmarks/bench_gaussians.py{' --quick' if args.quick else ''}` ({total:.0f} s): `sim_scan` of "
        "the TaMMa room, seed 0, 3 tables x 20 views + 3 room views at 160x120, the simulator's segmentation as "
        "instance labels, every 5th view of table_0 (4 views) held out of the build and of training.",
        "",
        f"Machine: {info}. Other jobs shared the cores: compare rows within a table.",
        "",
        f"Coarse build (unproject stride 5, 1 cm voxels, kNN scales, flat where planar): **{t_build:.2f} s**, "
        f"{len(model)} Gaussians ({n_t0} in table_0); rendering the 63 views took {t_scan:.1f} s.",
        "",
        "| render of one table_0 view, loss on rgb + depth | fwd ms | bwd ms | Gaussians in view | (Gaussian, tile) pairs |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, f, b, st in timing:
        vis = st["n_visible"] if st else "-"
        pairs = st["n_pairs"] if st else "-"
        lines.append(f"| {name} | {f:.0f} | {b:.0f} | {vis} | {pairs} |")
    lines += [
        "",
        (f"Dense / tiled (tile 8), fwd + bwd at 160x120: **{dense / tiled8:.0f}x**; at 80x60: {ratio_lo:.0f}x."
         if dense else f"Dense / tiled (tile 8), fwd + bwd at 80x60: **{ratio_lo:.0f}x** (160x120 dense skipped "
         "with --quick).")
        + " Both agree to 1e-5 (tests/test_gaussians.py). The dense reference culls to Gaussians whose 3-sigma "
        "box meets the image, as the tiled path does.",
        "",
        "How often the K cap bites (held-out table_0 views, 4 table_1 views, the 3 room views; coarse memory):",
        "",
        "| tile | K cap | views with a capped tile | capped tiles (mean) | (max) | pairs dropped (mean) |",
        "|---:|---:|---:|---:|---:|---:|",
        *caps,
        "",
        f"Refinement of table_0 (`refine('table_0', {iters}, train_scale={scale})`: 3DGS densification every 100 "
        f"steps, depth L1 weight 0.5 off depth edges, the other subscenes frozen): {rep.iters} iterations at **{rep.its_per_s:.2f} it/s**, {rep.n_before} -> "
        f"{rep.n_after} Gaussians ({events}); the K cap (1024, tile 8) bit in {rep.capped_steps}/{rep.iters} steps, "
        f"dropping {100 * rep.dropped_pairs_frac:.2f} % of pairs on average.",
        "",
        "| held-out table_0 views (4) | PSNR dB | depth MAE mm | median abs depth error mm |",
        "|---|---:|---:|---:|",
        f"| coarse (initial Gaussians) | {rep.before['psnr']:.2f} | {1e3 * rep.before['depth_mae_m']:.1f} | "
        f"{1e3 * rep.before['depth_median_m']:.1f} |",
        f"| after {rep.iters} iterations | {rep.after['psnr']:.2f} | {1e3 * rep.after['depth_mae_m']:.1f} | "
        f"{1e3 * rep.after['depth_median_m']:.1f} |",
        "",
        "Depth MAE is dominated by object and table edges (splats blend foreground and background there); the "
        "median error is the surface accuracy.",
    ]
    if big:
        n_views, tb2, n2, f, b, st, dense_f = big
        lines += [
            "",
            f"320x240, table_0 only ({n_views} views, 4 held out): scan + build {tb2:.1f} s, {n2} Gaussians; tiled "
            f"(tile 8) fwd {f:.0f} ms + bwd {b:.0f} ms, {st['n_visible']} Gaussians in view, K cap bit in "
            f"{st['n_tiles_capped']} of {st['n_tiles_nonempty']} tiles"
            + (f"; dense reference forward alone {dense_f:.0f} ms ({dense_f / f:.0f}x the tiled forward)."
               if dense_f else "; dense reference not run (`--dense-320`: its forward alone took 151 s, 227x the "
               "tiled forward, in an earlier run)."),
        ]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        write_section("bench_gaussians", text)
        print("wrote docs/benchmarks.md")


if __name__ == "__main__":
    main()
