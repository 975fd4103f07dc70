"""Training data of the U-Net segmenter (``perception.segmentation.unet``), rendered from the simulated
room: planned scans (``scan.sim_scan``) with the simulator's segmentation buffer as labels (one class
per pixel from :data:`unet.CLASSES`, and the instance boundaries), and the training command::

    python -m tamma_lerobot.sim.tamma_room.segmentation_data train --out runs/unet [--seeds 1000-1029]
        [--epochs 8] [--layouts three_tables,four_subscenes]

which writes ``<out>/unet_tamma.pt`` and ``<out>/train_log.json``. The network, its targets and its
training loop stay in perception; only what reads the simulator's ground truth is here.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from tamma_lerobot.perception.segmentation.classical import lift_view
from tamma_lerobot.perception.segmentation.unet import (
    CLASSES,
    IGNORE,
    boundary_target,
    load_weights,
    make_input,
    save_weights,
    train,
)
from tamma_lerobot.planning.arm import PandaPlanner
from tamma_lerobot.sim.tamma_room.scan import sim_scan
from tamma_lerobot.sim.tamma_room.sim import TammaRoomSim


def label_map(sim) -> tuple[np.ndarray, np.ndarray]:
    """Per simulator label index: the class id (:data:`CLASSES`, 255 = ignore) and an object id (-1 for
    anything that is not an object) for the boundary target."""
    cls = np.zeros(len(sim.label_names), np.uint8)
    obj = np.full(len(sim.label_names), -1, np.int64)
    subs = set(getattr(sim, "_sub_specs", {}))
    for i, name in enumerate(sim.label_names):
        if name in sim.object_specs:
            spec = sim.object_specs[name]
            c = spec.category
            if c == "toy":
                c = "duck" if spec.params.get("kind") == "duck" else "car"
            cls[i] = CLASSES.index(c)
            obj[i] = i
        elif name == "liquid":
            cls[i] = IGNORE
        elif name in subs:
            cls[i] = CLASSES.index("support")
    return cls, obj


def render_dataset(
    seeds,
    layouts=("three_tables", "four_subscenes"),
    width: int = 320,
    height: int = 240,
    size: tuple[int, int] = (160, 120),
    n_views: int = 20,
    room_views: int = 3,
    log=print,
) -> dict[str, np.ndarray]:
    """Scan renders of the simulated room (``sim_scan``) with ground-truth classes and boundaries:
    ``x`` (N, 5, h, w) float16, ``y`` (N, h, w) uint8, ``b`` (N, h, w) uint8."""
    planner = PandaPlanner()
    sims = {}
    xs, ys, bs = [], [], []
    for k, seed in enumerate(seeds):
        layout = layouts[k % len(layouts)]
        if layout not in sims:
            sims[layout] = TammaRoomSim(layout=layout, seed=int(seed), width=width, height=height)
        sim = sims[layout]
        sim.reset(int(seed))
        t0 = time.perf_counter()
        views = sim_scan(sim, n_views=n_views, room_views=room_views, planner=planner)
        d = dataset_from_views(sim, views, size)
        xs.append(d["x"])
        ys.append(d["y"])
        bs.append(d["b"])
        log(f"seed {seed} ({layout}): {len(views)} views in {time.perf_counter() - t0:.1f}s")
    for s in sims.values():
        s.close()
    return {"x": np.concatenate(xs), "y": np.concatenate(ys), "b": np.concatenate(bs)}


def dataset_from_views(sim, views, size: tuple[int, int] = (160, 120)) -> dict[str, np.ndarray]:
    """Network inputs and targets for views rendered from ``sim`` in its current state."""
    cls_of, obj_of = label_map(sim)
    w, h = size
    xs, ys, bs = [], [], []
    for v in views:
        lab = sim.view_segmentation(v)["labels"]
        P, _ = lift_view(v)
        xs.append(make_input(v.rgb, v.depth, P[..., 2], size).astype(np.float16))
        ys.append(cv2.resize(cls_of[lab], (w, h), interpolation=cv2.INTER_NEAREST))
        bs.append(cv2.resize(boundary_target(obj_of[lab]), (w, h), interpolation=cv2.INTER_NEAREST))
    return {"x": np.stack(xs), "y": np.stack(ys), "b": np.stack(bs)}


def _parse_seeds(s: str) -> list[int]:
    out: list[int] = []
    for part in s.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m tamma_lerobot.sim.tamma_room.segmentation_data",
        description="Train the TaMMa U-Net on simulator renders",
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="render scans of the simulated room and train")
    t.add_argument("--out", required=True, help="output directory (unet_tamma.pt, train_log.json)")
    t.add_argument(
        "--seeds",
        default="1000-1029",
        help="scene seeds to render, e.g. 1000-1029 (not 0-99: the benchmarks use those)",
    )
    t.add_argument("--layouts", default="three_tables,four_subscenes")
    t.add_argument("--epochs", type=int, default=8)
    t.add_argument("--batch", type=int, default=8)
    t.add_argument("--lr", type=float, default=3e-3)
    t.add_argument("--size", default="160x120", help="network input size WxH")
    t.add_argument("--threads", type=int, default=0, help="torch threads (0: leave as is)")
    t.add_argument("--init", default=None, help="weights to go on training from (unet_tamma.pt)")
    t.add_argument(
        "--cache", default=None, help="an .npz of rendered data: loaded if it exists, else written"
    )
    a = ap.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    size = tuple(int(v) for v in a.size.lower().split("x"))
    seeds = _parse_seeds(a.seeds)
    t0 = time.perf_counter()
    if a.cache and Path(a.cache).is_file():
        with np.load(a.cache) as z:
            data = {k: z[k] for k in ("x", "y", "b")}
    else:
        data = render_dataset(seeds, tuple(a.layouts.split(",")), size=size)
        if a.cache:
            np.savez(a.cache, **data)
    t_render = time.perf_counter() - t0
    print(f"rendered {len(data['x'])} views in {t_render:.0f}s")
    init, init_cfg = load_weights(a.init) if a.init else (None, {})
    model, losses = train(data, epochs=a.epochs, batch=a.batch, lr=a.lr, init=init)
    cfg = {
        "base": 16,
        "input_size": list(size),
        "seeds": [seeds[0], seeds[-1]],
        "n_images": int(len(data["x"])),
        "epochs": a.epochs + int(init_cfg.get("epochs", 0)),
        "layouts": a.layouts,
    }
    path = save_weights(model, out / "unet_tamma.pt", cfg)
    (out / "train_log.json").write_text(
        json.dumps(
            {
                "config": cfg,
                "render_s": t_render,
                "train_s": time.perf_counter() - t0 - t_render,
                "loss_first": losses[:20],
                "loss_last": losses[-20:],
            },
            indent=1,
        )
    )
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
