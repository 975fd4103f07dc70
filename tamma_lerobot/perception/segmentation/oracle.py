"""ORACLE segmenter: masks from the simulator's segmentation buffer (ground truth).

``SimOracleSegmenter(sim)`` renders ``sim.view_segmentation(view)`` for each view and returns
one mask per object label in it. With ``labels="gt"`` (default) the category, kind and colour are the
catalogue's and the support height is the object's true bottom: everything is ground truth, an upper
bound for the fusion and query stages, never a perception result and never the default backend.
With ``labels="estimated"`` only the masks are ground truth: colour from HSV and category from shape,
as the classical backend does, which isolates the cost of segmenting.

The simulator must be in the state the views were rendered in (``sim_scan`` does not step it).
"""

from __future__ import annotations

import time

import numpy as np

from tamma_lerobot.perception.segmentation.base import (
    CATEGORIES,
    PALETTE,
    InstanceMask,
    Segmenter,
    ViewSegmentation,
    argmax_key,
    one_hot,
)
from tamma_lerobot.perception.segmentation.classical import (
    category_scores,
    colour_name,
    colour_scores,
    lift_view,
    shape_features,
)


class SimOracleSegmenter(Segmenter):
    """Ground-truth masks from a ``TammaRoomSim`` (module docstring). ``min_pixels``: smaller masks
    are dropped (scaled to a 320 x 240 image)."""

    name = "oracle"

    def __init__(self, sim, labels: str = "gt", min_pixels: int = 20):
        if labels not in ("gt", "estimated"):
            raise ValueError(f"labels must be 'gt' or 'estimated', got {labels!r}")
        self.sim = sim
        self.labels = labels
        self.min_pixels = min_pixels
        self.shape_category = labels == "estimated"

    def segment(self, view) -> ViewSegmentation:
        t0 = time.perf_counter()
        seg = self.sim.view_segmentation(view)
        lab, names = seg["labels"], seg["label_names"]
        H, W = lab.shape
        min_px = max(5, int(self.min_pixels * H * W / 76800))
        specs = self.sim.object_specs
        gt = {g["name"]: g for g in self.sim.ground_truth_objects()}
        counts = np.bincount(lab.ravel(), minlength=len(names))
        masks = []
        P = valid = None
        rgb = np.asarray(view.rgb).reshape(-1, 3)
        for k in np.flatnonzero(counts >= min_px):
            name = names[k]
            if name not in specs:
                continue
            mask = lab == k
            spec = specs[name]
            bottom = float(gt[name]["T_map_obj"][2, 3]) if name in gt else None
            rows, cols = np.nonzero(mask)
            border = bool(rows.min() <= 1 or cols.min() <= 1 or rows.max() >= H - 2 or cols.max() >= W - 2)
            if self.labels == "gt":
                kind = spec.params.get("kind") if spec.category == "toy" else None
                masks.append(
                    InstanceMask(
                        mask,
                        spec.colour,
                        one_hot(spec.colour, PALETTE),
                        spec.category,
                        one_hot(spec.category, CATEGORIES),
                        1.0,
                        kind,
                        bottom,
                        {"backend": self.name, "name": name, "border": border},
                    )
                )
            else:
                if P is None:
                    P, valid = lift_view(view)
                sel = mask & valid
                cs = colour_scores(rgb[mask.ravel()])
                cats, kind = category_scores(shape_features(P[sel], bottom, rgb[sel.ravel()]))
                masks.append(
                    InstanceMask(
                        mask,
                        colour_name(cs),
                        cs,
                        argmax_key(cats),
                        cats,
                        1.0,
                        kind,
                        bottom,
                        {"backend": self.name, "name": name, "border": border},
                    )
                )
        return ViewSegmentation(masks, [], self.name, self.shape_category, time.perf_counter() - t0)
