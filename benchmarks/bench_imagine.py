"""Benchmark: "imagine before you do it" (TaMMa's Gaussian inpainting) against render-and-compare, the
paper's Table 1 (pose deviation in cm and optimisation rate in Hz per subscene).

Usage: python benchmarks/bench_imagine.py [--quick] [--full] [--iters N] [--refine-iters N]
                                          [--train-scale S] [--threads N] [--no-write]
Writes the `bench_imagine` section of docs/benchmarks.md (the rest of the file is kept).

Subscenes 1-3 are one table each of seeds 0, 1 and 2 of the ``three_tables`` room (160x120 renders):
seed 0 ``table_0`` (plate, two cubes), seed 1 ``table_2`` (bowl, basket), seed 2 ``table_0`` (plate,
bowl). Per subscene:

1. scan: 8 views on a circle around the table (``look_around_views``, 0.6 m out, 0.45 m up), instance
   labels from the simulator's segmentation (ground truth: this isolates the imagination step from the
   segmenter); the scene memory of those views (``SceneMemory.build``) refined for ``--refine-iters``
   steps at ``--train-scale`` (as ``Perception.refine`` does before imagining);
2. the perceived world: the table height from the views' points (``tables.estimate_table``), the pose of
   each task object from the memory's rendered depth within its pixels (``pose.estimate_pose`` on the
   table plane), sizes of the category templates: nothing here reads the true poses;
3. per task (default: one; ``--full``: the second one too): ``imagine_placement`` (TaMMa: copy, move the
   object's Gaussians to the rule pose, inpaint the origin's hole, fine-tune ``--iters`` steps of 0.8 L1 +
   0.2 D-SSIM, estimate the pose from the edited memory at 3 reference views) and ``render_and_compare``
   (the object's rigid pose x, y, z, yaw optimised ``--iters`` steps through the rasteriser, every step
   rendering all 3 reference views) started from the same rule pose of the perceived world. Its target
   images are the **simulator's renders with the object teleported to the ideal pose**: the true
   "after" images, which a robot does not have before acting: the baseline's best case.

Deviation: distance (cm) between the method's pose and the *ideal* placement, the placement rule applied
to the destination's TRUE pose and size (simulator). Rate: optimisation iterations per second of the
fine-tune (inpainting) and of the pose optimisation (render-and-compare), both on 1 CPU thread at the
same resolution. Ratios are against the baseline measured in the same run.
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
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from docsection import write_section  # noqa: E402

from tamma_lerobot.perception import imagine as im  # noqa: E402
from tamma_lerobot.geometry.pointcloud import depth_to_points  # noqa: E402
from tamma_lerobot.perception.pose import estimate_pose  # noqa: E402
from tamma_lerobot.perception.scene_memory import SceneMemory  # noqa: E402
from tamma_lerobot.perception.tables import estimate_table  # noqa: E402
from tamma_lerobot.perception.views import RGBDView  # noqa: E402
from tamma_lerobot.policies.tamma.world import WorldModel, template_spec  # noqa: E402
from tamma_lerobot.sim.tamma_room import TammaRoomSim  # noqa: E402
from tamma_lerobot.sim.tamma_room.scan import look_around_views  # noqa: E402

# (seed, table, [tasks]): the first task runs by default, all with --full
SUBSCENES = [
    (0, "table_0", [("pick_place", "white_mug", "plate"), ("stack", "yellow_cube", "blue_cube")]),
    (1, "table_2", [("pick_place", "red_cup", "bowl"), ("pick_place", "duck", "basket")]),
    (2, "table_0", [("pick_place", "blue_cube", "plate"), ("pick_place", "red_cup", "bowl")]),
]
PAPER = {1: (1.26, 10.8, 0.72, 18.2), 2: (1.55, 11.2, 0.80, 17.7), 3: (1.47, 10.9, 0.68, 18.1)}


def scan(sim, table: dict, names: list[str], n: int = 8):
    views = look_around_views(sim, (*table["centre"], table["height"]), radius_m=0.6, height_m=0.45, n=n,
                              subscene=table["name"])
    labels = []
    for v in views:
        lab = sim.view_segmentation(v)["labels"].astype(np.int64)
        lab[lab == 0] = -1
        labels.append(lab)
    return views, labels


def instance_cloud(mem: SceneMemory, iid: int, subscene: str) -> np.ndarray:
    pts = []
    for v in mem.views_of(subscene):
        r = mem.render(v.T_map_cam, v.intrinsics)
        m = (r["instance"] == iid) & (r["depth_median"] > 0)
        if m.sum() < 10:
            continue
        p, ok = depth_to_points(np.where(m, r["depth_median"], 0).astype(np.float32), v.intrinsics, depth_unit="m",
                                T_base_cam=v.T_map_cam)
        pts.append(np.asarray(p)[np.asarray(ok)])
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def perceived_world(mem: SceneMemory, views, subscene: str, names: list[str], objects: list[str]) -> tuple:
    pts = []
    for v in views:
        p, ok = depth_to_points(v.depth, v.intrinsics, depth_unit="m", T_base_cam=v.T_map_cam)
        pts.append(np.asarray(p)[np.asarray(ok)])
    table = estimate_table(np.concatenate(pts), subscene)
    world = WorldModel(tables={subscene: table})
    for n in objects:
        iid = names.index(n)
        cat = _category(n)
        P = instance_cloud(mem, iid, subscene)
        est = estimate_pose(P, cat, plane=np.array([0.0, 0.0, 1.0, -table["height"]]))
        spec = template_spec(cat, est.size)
        T = np.asarray(est.T_map_obj, float)
        world.objects[n] = {"name": n, "instance": iid, "category": cat, "size": tuple(spec.size), "T_map_obj": T,
                            "centre": (T @ np.r_[0, 0, spec.size[2] / 2, 1])[:3], "table": subscene}
    return world, table


_CATS: dict = {}


def _category(name: str) -> str:
    return _CATS[name]


def after_images(sim, name: str, T_ideal: np.ndarray, ref_views) -> list[RGBDView]:
    T0 = next(o["T_map_obj"] for o in sim.ground_truth_objects() if o["name"] == name).copy()
    sim.teleport_object(name, T_ideal)
    out = []
    for v in ref_views:
        f = sim.render_view(v.T_map_cam)
        out.append(RGBDView(f["rgb"], f["depth"].astype(np.float32), np.asarray(v.T_map_cam, float), v.intrinsics,
                            v.subscene, {"name": v.name + "/after"}))
    sim.teleport_object(name, T0)
    return out


def run_subscene(k: int, seed: int, table_name: str, tasks, args) -> list[dict]:
    sim = TammaRoomSim(layout="three_tables", seed=seed, width=160, height=120)
    sim.reset(seed)
    names = list(sim.label_names)
    gt = {o["name"]: o for o in sim.ground_truth_objects()}
    for n, o in gt.items():
        _CATS[n] = o["category"]
    table = {t["name"]: t for t in sim.ground_truth_tables()}[table_name]
    t0 = time.perf_counter()
    views, labels = scan(sim, table, names)
    mem = SceneMemory.build(views, labels, instance_names=names)
    if args.refine_iters:
        mem.refine(table_name, args.refine_iters, train_scale=args.train_scale)
    t_mem = time.perf_counter() - t0
    objs = sorted({n for _, a, b in tasks for n in (a, b)})
    world, _ = perceived_world(mem, views, table_name, names, objs)
    rows = []
    for kind, a, b in tasks:
        task = {"kind": kind, "object": a, "target": b}
        gt_obj = {**gt[a], "instance": names.index(a)}
        gt_dest = {**gt[b], "instance": names.index(b)}
        T_ideal = im.placement_rule(kind, gt_obj, gt_dest, sim.object_specs[a], sim.object_specs[b])
        dest_err = im.pose_deviation(world.objects[b]["T_map_obj"], gt[b]["T_map_obj"])
        try:
            ip = im.imagine_placement(mem, world, task, iters=args.iters, n_views=3, train_scale=args.train_scale)
            ipw = im.imagine_placement(mem, world, task, iters=args.iters, n_views=3,
                                       train_scale=args.train_scale, window=im.WINDOW_MARGIN)
        except im.ImaginationError as err:
            print(f"  subscene {k} {a}->{b}: imagination failed: {err}")
            continue
        refs = im.reference_views(mem, table_name, 3)
        targets = after_images(sim, a, T_ideal, refs)
        rc = im.render_and_compare(mem, world, task, targets, iters=args.iters, init="rule",
                                   train_scale=args.train_scale)
        d_ip = im.pose_deviation(ip["T_rest"], T_ideal, gt[a]["category"])
        d_ipw = im.pose_deviation(ipw["T_rest"], T_ideal, gt[a]["category"])
        px_full = sum(v.intrinsics.width * v.intrinsics.height for v in refs)
        px_win = sum((b[2] - b[0]) * (b[3] - b[1]) for bs in ipw["finetune_windows"].values() for b in bs)
        d_rc = im.pose_deviation(rc["T_map_obj"], T_ideal, gt[a]["category"])
        d_init = im.pose_deviation(rc["T_init"], T_ideal, gt[a]["category"])
        d_opt = im.pose_deviation(rc["T_opt"], T_ideal, gt[a]["category"])
        # where the edits put the object's real geometry: (the applied rigid motion) @ its true pose
        D_ip = ip["T_rule"] @ np.linalg.inv(world.objects[a]["T_map_obj"]) @ gt[a]["T_map_obj"]
        D_rc = rc["T_opt"] @ np.linalg.inv(world.objects[a]["T_map_obj"]) @ gt[a]["T_map_obj"]
        g_ip = im.pose_deviation(D_ip, T_ideal, gt[a]["category"])
        g_rc = im.pose_deviation(D_rc, T_ideal, gt[a]["category"])
        src_err = im.pose_deviation(world.objects[a]["T_map_obj"], gt[a]["T_map_obj"], gt[a]["category"])
        row = {"subscene": k, "seed": seed, "table": table_name, "task": f"{kind} {a} -> {b}",
               "dest_err_cm": 100 * dest_err["translation_m"], "ip_dev_cm": 100 * d_ip["translation_m"],
               "ip_yaw_deg": math.degrees(d_ip["yaw_rad"]), "ip_hz": ip["its_per_s"], "ip_s": ip["timings"]["total"],
               "rc_init_cm": 100 * d_init["translation_m"], "rc_dev_cm": 100 * d_rc["translation_m"],
               "rc_yaw_deg": math.degrees(d_rc["yaw_rad"]), "rc_hz": rc["its_per_s"], "rc_s": rc["total_s"],
               "rc_opt_cm": 100 * d_opt["translation_m"], "obj_err_cm": 100 * src_err["translation_m"],
               "geo_ip_cm": 100 * g_ip["translation_m"], "geo_rc_cm": 100 * g_rc["translation_m"],
               "ipw_dev_cm": 100 * d_ipw["translation_m"], "ipw_yaw_deg": math.degrees(d_ipw["yaw_rad"]),
               "ipw_hz": ipw["its_per_s"], "ipw_s": ipw["timings"]["total"], "ipw_px_frac": px_win / px_full,
               "mem_s": t_mem, "n_gauss": mem.n_gaussians}
        rows.append(row)
        print(f"  subscene {k} (seed {seed} {table_name}) {row['task']}: perceived err obj {row['obj_err_cm']:.2f} / "
              f"dest {row['dest_err_cm']:.2f} cm | inpaint {row['ip_dev_cm']:.2f} cm @ {row['ip_hz']:.2f} Hz "
              f"({row['ip_s']:.0f} s), window {row['ipw_dev_cm']:.2f} cm @ {row['ipw_hz']:.2f} Hz "
              f"({row['ipw_s']:.0f} s, {100 * row['ipw_px_frac']:.0f} % of the pixels) | "
              f"r&c {row['rc_init_cm']:.2f} -> {row['rc_opt_cm']:.2f} -> {row['rc_dev_cm']:.2f} cm @ "
              f"{row['rc_hz']:.2f} Hz ({row['rc_s']:.0f} s) | geometry "
              f"{row['geo_ip_cm']:.2f} / {row['geo_rc_cm']:.2f} cm", flush=True)
    sim.close()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="subscene 1 only")
    ap.add_argument("--full", action="store_true", help="two tasks per subscene (default: one)")
    ap.add_argument("--iters", type=int, default=40, help="optimisation steps of both methods (paper: 150)")
    ap.add_argument("--refine-iters", type=int, default=80, help="refinement of the memory before imagining")
    ap.add_argument("--train-scale", type=float, default=0.5, help="optimisation resolution (x 160x120)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    t_all = time.perf_counter()
    subs = SUBSCENES[:1] if args.quick else SUBSCENES
    rows = []
    for k, (seed, table, tasks) in enumerate(subs, start=1):
        rows += run_subscene(k, seed, table, tasks if args.full else tasks[:1], args)
    wall = time.perf_counter() - t_all
    text = report(rows, args, wall)
    print(text)
    if not args.no_write and not args.quick:
        write_section("bench_imagine", text)


def report(rows: list[dict], args, wall: float) -> str:
    res = (round(160 * args.train_scale), round(120 * args.train_scale))
    L = ["## Imagination: Gaussian inpainting vs render-and-compare (paper Table 1)", "",
         f"`python benchmarks/bench_imagine.py{' --full' if args.full else ''}` ({platform.machine()}, torch "
         f"{torch.__version__}, {args.threads} CPU thread(s) on a shared 2-core machine, wall {wall:.0f} s). "
         f"Renders 160x120, optimisation at {res[0]}x{res[1]}; {args.iters} optimisation steps per method "
         f"(paper: 150), memory refined {args.refine_iters} steps first; 3 reference views per subscene. "
         "Deviation: cm from the ideal placement (the placement rule on the destination's TRUE pose and size); "
         "rate: optimisation steps per second (Hz). Render-and-compare is given the simulator's true \"after\" "
         "images as targets (its best case) and starts from the same rule pose of the perceived world that "
         "the inpainting inserts the object at. *Inpainting*: the fine-tune on whole reference views (the "
         "paper); *edit window*: on the window around the edited pixels of each view (the origin's hole and "
         f"the object where it now shows, grown by {im.WINDOW_MARGIN:g} x the width: "
         "`imagine_placement(..., window=WINDOW_MARGIN)`, the `tamma` policy's default).", "",
         "| View (subscene) | R&C deviation (cm) | R&C speed (Hz) | Inpainting deviation (cm) | Inpainting speed (Hz) "
         "| edit window: deviation (cm) / speed (Hz) | paper R&C cm / Hz | paper inpainting cm / Hz |",
         "|---|---|---|---|---|---|---|---|"]
    for k in sorted({r["subscene"] for r in rows}):
        rs = [r for r in rows if r["subscene"] == k]
        m = lambda key: float(np.mean([r[key] for r in rs]))  # noqa: E731
        p = PAPER.get(k, ("-",) * 4)
        L.append(f"| View {k} (seed {rs[0]['seed']} {rs[0]['table']}, {len(rs)} task{'s' if len(rs) > 1 else ''}) | "
                 f"{m('rc_dev_cm'):.2f} | {m('rc_hz'):.2f} | {m('ip_dev_cm'):.2f} | {m('ip_hz'):.2f} | "
                 f"{m('ipw_dev_cm'):.2f} / {m('ipw_hz'):.2f} | {p[0]} / {p[1]} | {p[2]} / {p[3]} |")
    if rows:
        mr = lambda key: float(np.mean([r[key] for r in rows]))  # noqa: E731
        L += ["", f"Mean over {len(rows)} task(s): inpainting / R&C deviation = {mr('ip_dev_cm'):.2f} / "
              f"{mr('rc_dev_cm'):.2f} cm (ratio {mr('ip_dev_cm') / max(mr('rc_dev_cm'), 1e-9):.2f}; paper 0.52); "
              f"speed ratio inpainting / R&C = {mr('ip_hz') / max(mr('rc_hz'), 1e-9):.2f} (paper 1.65). End-to-end "
              f"per task: inpainting {mr('ip_s'):.0f} s (copy, move, inpaint, fine-tune, estimate), R&C "
              f"{mr('rc_s'):.0f} s. Edit window vs whole views: {mr('ipw_hz') / max(mr('ip_hz'), 1e-9):.2f}x "
              f"the fine-tune rate ({100 * mr('ipw_px_frac'):.0f} % of the pixels), deviation "
              f"{mr('ipw_dev_cm'):.2f} vs {mr('ip_dev_cm'):.2f} cm, end-to-end {mr('ipw_s'):.0f} vs "
              f"{mr('ip_s'):.0f} s.", "",
              "| Subscene | Task | perceived pose error: object / destination (cm) | inpainting (cm, yaw deg) "
              "| R&C start -> optimised frame -> read out (cm; yaw deg) | edited geometry: inpainting / R&C (cm) |",
              "|---|---|---|---|---|---|"]
        for r in rows:
            L.append(f"| {r['subscene']} | {r['task']} | {r['obj_err_cm']:.2f} / {r['dest_err_cm']:.2f} | "
                     f"{r['ip_dev_cm']:.2f}, {r['ip_yaw_deg']:.1f} | {r['rc_init_cm']:.2f} -> {r['rc_opt_cm']:.2f} -> "
                     f"{r['rc_dev_cm']:.2f}; {r['rc_yaw_deg']:.1f} | {r['geo_ip_cm']:.2f} / {r['geo_rc_cm']:.2f} |")
    L += ["", "Reading it. Both methods' deviations are read out the same way: `estimate_pose` on the object's "
          "pixels in the edited memory rendered at the 3 reference views (for R&C: the memory with the object's "
          "Gaussians at the optimised pose; its optimised *believed* frame is the middle number, off by the "
          "object's own perception error since the Gaussians sit where the object really was relative to "
          "that belief). \"Edited geometry\" is where each edit put the object's real surface: the rigid motion "
          "applied to its Gaussians times its true pose, vs the ideal (ground truth, no read-out noise). The "
          "inpainting's pose follows the perceived destination and object poses through the rule; "
          "render-and-compare can correct them only as far as its renders of the memory match the true "
          "after-images (with RGB alone its z is weakly held). Its rate counts one step as "
          "renders of all 3 target views (a 4-DoF pose is poorly constrained by one view); the fine-tune "
          "renders one view per step (3DGS). Stand-ins: colour inpainting by `cv2.inpaint` (Telea) for the "
          "paper's SDXL, the origin's depth by a ray cast onto the support plane for its diffusion depth "
          "completion, the object inserted as its own Gaussians moved rigidly instead of being inpainted in 2-D "
          "and unprojected; origin and destination share the subscene in these tasks."]
    return "\n".join(L)


if __name__ == "__main__":
    main()
