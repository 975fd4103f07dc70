"""Classical segmenter (the default): support planes from depth and pose, 3-D clusters on them, colour
names from HSV, category from shape. No weights, no network, a few tens of ms per 320x240 view.

Per view:

1. Lift the depth image to map-frame points with the view's pose (``depth_to_points``).
2. **Support planes**: pixels whose surface normal (from the point image's gradients) points up are
   binned by height; each strong peak above ``min_support_z`` (the floor is not a support) is a
   gravity-aligned plane hypothesis, refined by a least-squares fit ``z = a x + b y + c`` of its
   inliers (a RANSAC without the random part, since the map's z is known to be up). The inliers are
   split into connected regions in map xy (tables 1 m apart are separate supports) and each region's
   convex hull is that support's footprint.
3. **Objects**: points more than ``min_height_m`` above a plane, at most ``max_height_m``, whose xy
   lies inside that plane's footprint and that are not themselves plane inliers. They are voxelised
   and clustered by 3-D proximity (connected components of the radius graph: DBSCAN with
   ``min_points = 1``, ``eps`` adapted to the pixel spacing at that depth); gaps of 2 cm split
   objects.
4. Per cluster: the mask, its **colour** (:func:`colour_scores`: chromatic pixels vote their hue
   class; achromatic ones are white, grey or black by their bright percentile, since shading darkens
   a white mug's far side to mid-grey) and a **category** guess from the shape of its points
   (:func:`shape_features`, :func:`category_scores`: footprint length and width, height, fill of the
   bounding rectangle, hollowness, a handle, how much of the footprint a flat top covers, and the
   top layer's colour against the body's). One view sees an object partly, so fusion re-classifies
   on the points fused over all views (``shape_category = True``).

Approximations: objects that touch (gap < ~1.5 cm) come out as one cluster; the category prototypes
are the train family's mean sizes (``objects.family_templates``) with shape features measured on
dev rooms, not learned by a network.
5. Objects without depth returns (glass, polished metal): blobs of missing depth standing on a
   support plane (:func:`depth_hole_objects`); their masks carry no depth until a depth completer
   fills them (``build_semantics(completer=...)``).
"""

from __future__ import annotations

import functools
import math
import time

import cv2
import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from tamma_lerobot.perception.segmentation.base import (
    CATEGORIES,
    PALETTE,
    InstanceMask,
    Segmenter,
    SupportPlane,
    ViewSegmentation,
    argmax_key,
    normalise_scores,
)

# ---- colour --------------------------------------------------------------------------------------

#: Hue classes (degrees, [lo, hi)) of saturated pixels; red wraps around 0.
_HUE_CLASSES = (
    ("red", 345.0, 360.0),
    ("red", 0.0, 12.0),
    ("orange", 12.0, 42.0),
    ("yellow", 42.0, 70.0),
    ("green", 70.0, 170.0),
    ("blue", 170.0, 255.0),
    ("purple", 255.0, 290.0),
    ("pink", 290.0, 345.0),
)
ACHROMATIC = ("white", "grey", "black")
CHROMA_MIN_S = 0.25  # saturation below which a pixel counts as achromatic
CHROMA_MIN_V = 0.15  # value below which a pixel counts as black whatever its hue
# Achromatic names without surface orientations (glass blobs, backends that give none): the 90th
# percentile of the value, white above WHITE_MIN_V, black below BLACK_MAX_V, grey between (a white mug
# seen mostly from its shaded side is ~0.64, the grey pot ~0.40).
WHITE_MIN_V = 0.55
BLACK_MAX_V = 0.18
# With orientations (``n_z``: the z of each pixel's surface normal in the map, turned towards the
# camera): a surface's brightness is its reflectance times its lighting, and the lighting depends on
# which way it faces. Measured on a colour chart under the simulated room's lights (train-split shapes
# recoloured white, grey and black, dev rooms 200-202, 36 scan views each): a side face is 0.58 x as
# bright as a top face of the same colour (grey 0.37 / 0.64, black 0.085 / 0.15, in the 90th
# percentiles of the value), so a pixel's value divided by SIDE_SHADE + (1 - SIDE_SHADE) n_z (at least
# AMBIENT_SHADE, a face turned down) is its colour's brightness, wherever it faces. Its median over an
# object's achromatic pixels (a black car's white cabin is the minority; a shaded white mug is still
# white) was 0.98 / 0.62 / 0.14 for white / grey / black over the chart's views; the names split at the
# geometric means of neighbouring medians.
SIDE_SHADE = 0.58
AMBIENT_SHADE = 0.3  # the room's ambient light: a face turned away from every lamp
WHITE_MIN_B = 0.78  # sqrt(0.98 * 0.62)
BLACK_MAX_B = 0.29  # sqrt(0.62 * 0.14)
MIN_ORIENTED = 0.3  # the fraction of achromatic pixels with an orientation that the rule needs
SIDE_NZ = 0.5  # a pixel on an object's side: its surface normal within 30 deg of horizontal
MIN_SIDE_PIXELS = 20  # the side pixels a hue split needs (a few rows of a 320x240 view)
CHROMATIC_WINS = 0.3  # a mask with at least this fraction of coloured pixels takes a chromatic name


def pixel_colour_classes(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel of ``rgb`` (N, 3) uint8: a palette index for chromatic pixels (-1 for achromatic) and
    the HSV value in [0, 1]."""
    px = np.asarray(rgb, np.uint8).reshape(-1, 1, 3)
    hsv = cv2.cvtColor(px, cv2.COLOR_RGB2HSV_FULL).reshape(-1, 3).astype(np.float32)
    h = hsv[:, 0] * (360.0 / 256.0)
    s = hsv[:, 1] / 255.0
    v = hsv[:, 2] / 255.0
    cls = np.full(len(h), -1, np.int64)
    chrom = (s >= CHROMA_MIN_S) & (v >= CHROMA_MIN_V)
    idx = {c: i for i, c in enumerate(PALETTE)}
    for name, lo, hi in _HUE_CLASSES:
        cls[chrom & (h >= lo) & (h < hi)] = idx[name]
    # brown: dark, moderately saturated orange/red-orange; pink: pale red
    brown = chrom & (h >= 8.0) & (h < 45.0) & ((s < 0.75) | (v < 0.45)) & (v < 0.8)
    cls[brown] = idx["brown"]
    pink = chrom & ((h >= 345.0) | (h < 12.0)) & (s < 0.55) & (v > 0.6)
    cls[pink] = idx["pink"]
    return cls, v


def achromatic_name(v: np.ndarray, n_z: np.ndarray | None = None) -> str:
    """White, grey or black for achromatic pixels of value ``v`` (N,) in [0, 1], with ``n_z`` (N,) the
    map z of their surface normals turned towards the camera (NaN where unknown): the median
    shading-corrected brightness where at least :data:`MIN_ORIENTED` of them have an orientation, else
    the 90th percentile of the value."""
    v = np.asarray(v, float).ravel()
    if n_z is not None:
        nz = np.asarray(n_z, float).ravel()
        ok = np.isfinite(nz)
        if ok.sum() >= max(3, MIN_ORIENTED * len(v)):
            shade = np.clip(SIDE_SHADE + (1.0 - SIDE_SHADE) * nz[ok], AMBIENT_SHADE, 1.0)
            b = float(np.median(v[ok] / shade))
            return "white" if b >= WHITE_MIN_B else ("black" if b < BLACK_MAX_B else "grey")
    v90 = float(np.percentile(v, 90))
    return "white" if v90 >= WHITE_MIN_V else ("black" if v90 < BLACK_MAX_V else "grey")


def colour_scores(rgb: np.ndarray, n_z: np.ndarray | None = None) -> dict[str, float]:
    """Fractions over :data:`PALETTE` of the pixels ``rgb`` (N, 3) uint8 of one object. Chromatic
    pixels vote their hue class; the achromatic ones all go to white, grey or black
    (:func:`achromatic_name`). With ``n_z`` (N,: each pixel's surface normal's map z, turned towards
    the camera, NaN where unknown: :func:`view_normal_z`), the hues are split as the object's sides
    have them where its sides show (:data:`SIDE_NZ`): an object's body is its colour, its top may
    carry another (a sponge's green scourer fills most of a view from above)."""
    cls, v = pixel_colour_classes(rgb)
    n = max(1, len(cls))
    nz = None if n_z is None else np.asarray(n_z, float).ravel()
    chrom = cls >= 0
    counts = np.bincount(cls[chrom], minlength=len(PALETTE)).astype(float)
    if nz is not None and chrom.any():
        side = chrom & (np.abs(np.nan_to_num(nz, nan=1.0)) < SIDE_NZ)
        if side.sum() >= MIN_SIDE_PIXELS:
            side_counts = np.bincount(cls[side], minlength=len(PALETTE)).astype(float)
            counts = side_counts * (chrom.sum() / side.sum())
    ach = ~chrom
    if ach.any():
        name = achromatic_name(v[ach], None if nz is None else nz[ach])
        counts[PALETTE.index(name)] += float(ach.sum())
    return {c: float(x) / n for c, x in zip(PALETTE, counts, strict=True)}


def view_normal_z(P: np.ndarray, normals: np.ndarray, ok: np.ndarray, cam_xyz) -> np.ndarray:
    """The map z (H, W) of each pixel's surface normal turned towards the camera at ``cam_xyz``
    (``P``, ``normals``: map-frame point and normal images; NaN where ``ok`` is False)."""
    towards = np.einsum("hwk,hwk->hw", normals, np.asarray(cam_xyz, float) - P) >= 0
    return np.where(ok, np.where(towards, normals[..., 2], -normals[..., 2]), np.nan)


def colour_name(scores: dict[str, float]) -> str:
    """The object's colour: its main chromatic colour when at least :data:`CHROMATIC_WINS` of it is
    coloured (a red toy car with a white cabin and black wheels is red), else its achromatic name."""
    chrom = {c: scores.get(c, 0.0) for c in PALETTE if c not in ACHROMATIC}
    if sum(chrom.values()) >= CHROMATIC_WINS:
        return argmax_key(chrom)
    return argmax_key({c: scores.get(c, 0.0) for c in ACHROMATIC})


# ---- shape ---------------------------------------------------------------------------------------

#: Category prototypes: footprint length, width, height (m), fill of the bounding rectangle by the
#: footprint (circle ~0.79, rectangle 1.0), hollow (1: open container), handle (1: a side handle).
#: The sizes are the train split's typical instances (``objects.family_templates.fit_template``, the
#: shipped train-family means: no test instance, no simulator catalogue); ``toy`` has one prototype per
#: toy kind of the families (duck, car, robot). Fill, hollow and handle are the category's shape.
_PROTOTYPE_SHAPE = {  # category (or toy kind) -> (fill, hollow, handle)
    "cup": (0.79, 1.0, 0.0), "mug": (0.70, 1.0, 1.0), "bottle": (0.79, 0.0, 0.0), "plate": (0.79, 1.0, 0.0),
    "bowl": (0.79, 1.0, 0.0), "basket": (1.00, 1.0, 0.0), "pot": (0.70, 1.0, 1.0), "cube": (1.00, 0.0, 0.0),
    "sponge": (1.00, 0.0, 0.0), "duck": (0.80, 0.0, 0.0), "car": (0.95, 0.0, 0.0), "robot": (0.85, 0.0, 0.0),
}
#: How much of a category's footprint its top covers (``shape_features``' ``top_fill``: the share of
#: the top-down map's cells whose highest point is within the top fifth of the height): a block's or a
#: sponge's flat top covers it all, a toy car's cabin, a duck's head or a robot's shoulders and head
#: about 0.4 of it. The medians over every instance fused on the dev rooms 300-339 (train objects,
#: D435 noise, 12 scan views per table; 26-115 per category), rounded; TOP_FILL_SIGMA is the spread
#: that keeps each category's 10th-90th percentiles within about one sigma of its median (cube
#: 0.72-0.97, car 0.29-0.46, bowl 0.45-0.64). Scale-free, so a 3 or 7 cm block of the test split is
#: as flat as the train's 4-6 cm ones, where its size alone is nearer a toy car's.
_PROTOTYPE_TOP_FILL = {
    "cup": 0.86, "mug": 0.90, "bottle": 0.36, "plate": 0.45, "bowl": 0.54, "basket": 0.79, "pot": 0.73,
    "cube": 0.93, "sponge": 0.96, "duck": 0.38, "car": 0.40, "robot": 0.46,
}
TOP_FILL_SIGMA = 0.15
#: The colour of a category's top where it is not its body's: a sponge's scourer (green on every train
#: sponge, whatever the sponge's colour), a toy car's cabin and a toy robot's head (white). Every other
#: category's top is its body's colour (a block, a cup's rim, a bottle's cap). On the dev rooms 300-339
#: this held for 573 of the 575 fused instances whose top and body both showed (a red car's cabin and a
#: blue robot's head were read in their body's colour); TOP_MISMATCH, the likelihood of a top that
#: breaks its category's rule, is set well above that rate (0.3 %) so one misread top cannot decide.
_PROTOTYPE_TOP = {"sponge": "green", "car": "white", "robot": "white"}
TOP_MISMATCH = 0.05
TOP_LAYER_M = 0.005  # the top layer: points within this of the object's height (a sponge's scourer is 7 mm)
MIN_LAYER_POINTS = 8  # the points a layer's colour needs
#: colour names that shading moves into each other (a shaded orange side is brown, a shaded pink red,
#: a shaded white grey): a top and a body named so are one colour
_SHADE_PAIRS = ({"orange", "brown"}, {"red", "brown"}, {"pink", "red"})


def top_colours(category: str) -> set[str]:
    """The colours other than its body's that an object of ``category`` shows on top (a sponge's
    scourer; a toy's cabin or head): what a view from above may see of it."""
    kinds = {k for c, k, *_ in PROTOTYPES if c == category and k}
    return {_PROTOTYPE_TOP[k] for k in {category, *kinds} if k in _PROTOTYPE_TOP}


def same_colour(a: str, b: str) -> bool:
    """Whether colour names ``a`` and ``b`` can be one surface colour under the room's shading."""
    return a == b or (a in ACHROMATIC and b in ACHROMATIC) or {a, b} in _SHADE_PAIRS


def layer_colour(rgb: np.ndarray) -> str | None:
    """The colour name of one layer's points' colours ``rgb`` (N, 3) uint8: its main hue where at least
    half of them are coloured, else white, grey or black; None with fewer than
    :data:`MIN_LAYER_POINTS` points."""
    if len(rgb) < MIN_LAYER_POINTS:
        return None
    cls, v = pixel_colour_classes(rgb)
    chrom = cls >= 0
    if chrom.mean() >= 0.5:
        return PALETTE[int(np.bincount(cls[chrom], minlength=len(PALETTE)).argmax())]
    return achromatic_name(v[~chrom])


def _prototypes() -> tuple[tuple[str, str | None, tuple[float, float, float], float, float, float, float], ...]:
    from tamma_lerobot.objects.family_templates import TOYS, fit_template

    out = []
    for cat in ("cup", "mug", "bottle", "plate", "bowl", "basket", "pot", "cube", "sponge", "toy"):
        for kind in (TOYS if cat == "toy" else (None,)):
            sx, sy, sz = fit_template(cat, kind=kind).size
            out.append((cat, kind, (round(max(sx, sy), 4), round(min(sx, sy), 4), round(sz, 4)),
                        *_PROTOTYPE_SHAPE[kind or cat], _PROTOTYPE_TOP_FILL[kind or cat]))
    return tuple(out)


PROTOTYPES = _prototypes()
SIZE_SIGMA = 0.22  # log tolerance of a prototype's proportions (length : width : height, ~ +-25 %)
# ... and of its overall scale, looser: a test split draws sizes outside the train family's ranges on
# purpose (a 7 cm cube against the train's 4-6 cm is nearer a toy car's size than the 5 cm cube's),
# and the proportions tell a cube from a car where the size does not. Chosen on the dev rooms 200-209
# (train objects): categories right 135/145 at 0.22 (one tolerance for both), 136 at 0.28, 134 at
# 0.35 (a pot seen without its handles is a large bowl)
SCALE_SIGMA = 0.28
#: A footprint's middle whose seen cells nearly all carry the object's top is solid, its unseen cells
#: gaps between samples, not a hidden inside. On the dev rooms 300-339 (fused instances, geometry
#: alone) a share of 0.7-0.9 gave the same count (557 of 603 right, 556 without the rule): cubes named
#: cups or bowls 3 -> 1, a car named a bowl 1 -> 0, but cups named ducks 0 -> 2; the cubes'
#: hollowness, 90th percentile, 0.46 -> 0.06
SOLID_TOP_SHARE = 0.8
H_WEIGHT = 1.5  # the height's weight against length and width (1 each): the most telling of the three
ROUND = ("cup", "mug", "bottle", "plate", "bowl", "pot")  # round bodies: scored on a fitted circle when one fits


def shape_features(points: np.ndarray, support_z: float | None = None,
                   colours: np.ndarray | None = None) -> dict[str, float]:
    """Shape of an object from its map-frame points (M, 3) (z up): footprint ``length`` >= ``width``
    and ``yaw`` (minimum-area rectangle of the xy points), ``height`` above ``support_z`` (the lowest
    point when None), ``fill`` (convex footprint area / rectangle area), ``hollow`` (how much lower the
    middle of the footprint is than its rim, or empty: an open container), ``handle`` (a bump sticking
    out of an otherwise round body), ``diameter`` and centre ``circle_x``, ``circle_y`` of a circle
    fitted to a round body (0 and the rectangle's centre when none fits; the fit is geometric and its
    radius may change with height, so a noisy arc and a bowl's sloping wall are round; the diameter
    is the widest section's), ``hollow_circle`` (the hollowness inside that circle: an arc seen
    from one side is hollow there, while its rectangle's middle is its own wall), ``top_fill`` (the
    share of the footprint's cells whose top is within the top fifth of the height: a flat top
    covers it all), and the rectangle's centre ``cx``, ``cy``. With the points' ``colours`` (M, 3)
    uint8: ``top_colour`` and ``body_colour``, the colour names of the top layer
    (:data:`TOP_LAYER_M`) and of the lower half of the sides (None where too few points show)."""
    p = np.asarray(points, np.float64)
    if len(p) < 5:
        return {
            "length": 0.0,
            "width": 0.0,
            "height": 0.0,
            "fill": 1.0,
            "hollow": 0.0,
            "handle": 0.0,
            "cx": float(p[:, 0].mean()) if len(p) else 0.0,
            "cy": float(p[:, 1].mean()) if len(p) else 0.0,
            "yaw": 0.0,
            "n": float(len(p)),
            "top_fill": 1.0,
            "top_colour": None,
            "body_colour": None,
        }
    z0 = float(np.percentile(p[:, 2], 0.5)) if support_z is None else float(support_z)
    hz = p[:, 2] - z0
    height = float(np.percentile(hz, 99.5))
    xy = p[:, :2].astype(np.float32)
    (cx, cy), (sw, sh), ang = cv2.minAreaRect(xy)
    length, width = (max(sw, sh), min(sw, sh))
    yaw = math.radians(ang if sw >= sh else ang + 90.0)
    fill = footprint_fill(xy, (sw, sh))
    # hollowness: a top-down height map; the middle of an open container is low (its inner bottom) or
    # unseen (its walls hide it), the middle of a solid thing carries its top
    cell = max(0.004, min(length, width) / 12.0)
    ij = np.floor((p[:, :2] - [cx, cy]) / cell).astype(np.int64) + 4096
    key = ij[:, 0] * 8192 + ij[:, 1]
    order = np.argsort(key, kind="stable")
    uk, start = np.unique(key[order], return_index=True)
    top = np.maximum.reduceat(hz[order], start)
    cells = np.stack([uk // 8192, uk % 8192], 1).astype(float) - 4096
    cxy = (cells + 0.5) * cell  # cell centres relative to the rectangle's centre
    c, s = math.cos(yaw), math.sin(yaw)
    u = np.abs(cxy[:, 0] * c + cxy[:, 1] * s) / max(1e-6, length / 2)
    v = np.abs(-cxy[:, 0] * s + cxy[:, 1] * c) / max(1e-6, width / 2)
    inner = (u < 0.5) & (v < 0.5)  # the middle quarter of the rectangle
    high = top >= 0.8 * height  # cells whose top is within the top fifth of the height
    top_fill = float(high.mean()) if height > 0 else 1.0
    top_colour = body_colour = None
    if colours is not None:
        rgb = np.asarray(colours, np.uint8).reshape(-1, 3)
        top_colour = layer_colour(rgb[hz > height - TOP_LAYER_M])
        body_colour = layer_colour(rgb[(hz > 0.1 * height) & (hz < 0.5 * height)])

    def hollowness(middle: np.ndarray, n_expected: float) -> float:
        """How much of a middle region's cells (``n_expected`` of them) are low or unseen."""
        if height < 0.012:
            return 0.0
        n_expected = max(1.0, n_expected)
        seen = float(middle.sum())
        low = float((top[middle] < 0.6 * height).sum())
        empty = max(0.0, n_expected - seen)
        # unseen cells are a container's hidden inside, or the gaps between a solid top's sparse samples
        # (a small block seen in few views): the seen ones say which. Where nearly all of them carry a
        # top (SOLID_TOP_SHARE within the top fifth of the height), the unseen ones are gaps
        if seen >= max(3.0, 0.1 * n_expected) and high[middle].sum() >= SOLID_TOP_SHARE * seen:
            empty = 0.0
        return float(np.clip((low + empty) / n_expected, 0.0, 1.0))

    hollow = hollowness(inner, (0.5 * length / cell) * (0.5 * width / cell))
    # handle: points far outside a circle fitted (robustly) to the body, at mid height
    band = (hz > 0.15 * height) & (hz < 0.85 * height)
    q = p[band, :2] if band.sum() >= 10 else p[:, :2]
    # a round body (most points on the circle) gives its diameter even when only an arc of it was
    # seen; a handle only counts on a round body (a box's corners stick out of any circle)
    handle, diameter, circle_xy = 0.0, 0.0, (float(cx), float(cy))
    circ = _fit_circle(q)
    if circ is not None:
        qz = hz[band] if band.sum() >= 10 else hz
        (ox, oy), r_mid, k = _refine_circle(q, *circ, z=qz)
        r_at = r_mid + k * (qz - qz.mean())  # the wall's radius at each point's height
        r_fit = float(r_at.max())  # the widest section: the footprint's diameter
        dist = np.hypot(q[:, 0] - ox, q[:, 1] - oy)
        on_circle = float((np.abs(dist - r_at) < max(0.003, 0.04 * r_mid)).mean())
        # a circle is trusted where the points span at least a 60 deg arc of it (chord >= radius): on
        # a shorter arc the fit runs off to flat, large circles (dev pour room 405: a mug's 7 cm piece
        # spanning 35 deg of a 22 cm circle, so the mug was named a pot twice its size)
        if on_circle >= 0.6 and 0.01 <= r_mid and r_fit <= 0.2 and length >= r_fit:
            diameter, circle_xy = 2.0 * r_fit, (float(ox), float(oy))
            # a handle sticks out of the wall anywhere above the foot: a mug's at mid height, a
            # pot's at its rim, above the band (the wall's radius there: the band's top one)
            up = hz > 0.15 * height
            zc = np.clip(hz[up], qz.min(), qz.max()) - qz.mean()
            out = np.hypot(p[up, 0] - ox, p[up, 1] - oy) > r_mid + k * zc + 0.01
            handle = float(np.clip(out.mean() / 0.04, 0.0, 1.0))
    # hollowness inside the fitted circle: a round body seen from one side is an arc whose
    # rectangle's middle is its own noisy wall, not the body's inside; the circle's middle is
    hollow_circle = hollow
    if diameter > 0:
        r_in_m = 0.5 * (diameter / 2.0)
        inside = np.hypot(cxy[:, 0] + cx - circle_xy[0], cxy[:, 1] + cy - circle_xy[1]) < r_in_m
        hollow_circle = hollowness(inside, math.pi * (r_in_m / cell) ** 2)
    return {
        "length": float(length),
        "width": float(width),
        "height": height,
        "fill": fill,
        "hollow": hollow,
        "handle": handle,
        "hollow_circle": hollow_circle,  # the hollowness inside the fitted circle (``hollow`` when none)
        "diameter": diameter,
        "circle_x": circle_xy[0],  # the fitted circle's centre (the rectangle's when no circle fits)
        "circle_y": circle_xy[1],
        "cx": float(cx),
        "cy": float(cy),
        "yaw": float(yaw),
        "n": float(len(p)),
        "top_fill": top_fill,
        "top_colour": top_colour,
        "body_colour": body_colour,
    }


def footprint_fill(xy: np.ndarray, rect_size: tuple[float, float] | None = None) -> float:
    """Convex-hull area of (N, 2) float32 points over the area of their minimum-area rectangle
    (``rect_size``: its (w, h) when already known): ~0.79 for a disc, 1 for a box, low for a wall."""
    w, h = rect_size if rect_size is not None else cv2.minAreaRect(xy)[1]
    return float(cv2.contourArea(cv2.convexHull(xy))) / max(1e-9, float(w) * float(h))


def _fit_circle(xy: np.ndarray, iters: int = 3) -> tuple[tuple[float, float], float] | None:
    """Least-squares circle (centre, radius) through 2-D points, refitted on the points within
    ``max(4 mm, 2 x median residual)`` of the previous fit (a mug's handle is left out)."""
    q = np.asarray(xy, np.float64)
    for _ in range(iters + 1):
        if len(q) < 6:
            return None
        A = np.c_[2 * q[:, 0], 2 * q[:, 1], np.ones(len(q))]
        sol, *_ = np.linalg.lstsq(A, (q**2).sum(1), rcond=None)
        c = sol[:2]
        r2 = sol[2] + c @ c
        if not r2 > 0:
            return None
        r = math.sqrt(r2)
        res = np.abs(np.hypot(q[:, 0] - c[0], q[:, 1] - c[1]) - r)
        keep = res < max(0.004, 2.0 * float(np.median(res)))
        if keep.all():
            break
        q = q[keep]
    return (float(c[0]), float(c[1])), float(r)


def _refine_circle(xy: np.ndarray, centre: tuple[float, float], radius: float, z: np.ndarray | None = None,
                   scale_m: float = 0.003, iters: int = 12) -> tuple[tuple[float, float], float, float]:
    """The circle nearest to the 2-D points ``xy`` in distance, from the algebraic fit ``centre``,
    ``radius``: Gauss-Newton on ``|p - c| - r``, reweighted with a soft-L1 loss of scale ``scale_m``
    so a handle's points barely pull. With the points' heights ``z`` the radius may change linearly
    with height, ``r + k (z - mean z)`` (a bowl's or a tapered cup's sloping wall, which no one circle
    fits within the noise). Returns the centre, ``r`` (at the mean height) and ``k``.

    The algebraic fit shrinks the circle of a short noisy arc (a cup seen from one side under D435
    noise: 23 mm for a 32 mm wall); this one does not. Falls back to its start (k = 0) where it would
    not converge to a positive radius."""
    q = np.asarray(xy, np.float64)
    dz = None if z is None else np.asarray(z, np.float64) - float(np.mean(z))
    x = np.array([centre[0], centre[1], radius, 0.0], np.float64)
    n = 3 if dz is None else 4
    for _ in range(iters):
        dx, dy = q[:, 0] - x[0], q[:, 1] - x[1]
        d = np.hypot(dx, dy) + 1e-12
        res = d - x[2] - (0.0 if dz is None else x[3] * dz)
        w = 1.0 / np.sqrt(1.0 + (res / scale_m) ** 2)
        cols = [-dx / d, -dy / d, -np.ones_like(d)] + ([] if dz is None else [-dz])
        J = np.stack(cols, 1)
        JW = J * w[:, None]
        try:
            step = np.linalg.solve(JW.T @ J + 1e-12 * np.eye(n), -(JW.T @ res))
        except np.linalg.LinAlgError:
            break
        x[:n] += step
        if not (np.isfinite(x).all() and x[2] > 0):
            return (float(centre[0]), float(centre[1])), float(radius), 0.0
        if np.abs(step[:3]).max() < 1e-5:
            break
    return (float(x[0]), float(x[1])), float(x[2]), float(x[3])


def category_scores(feat: dict[str, float]) -> tuple[dict[str, float], str | None]:
    """Scores over :data:`CATEGORIES` from :func:`shape_features` (prototype likelihoods: log-size
    distance, fill, hollowness, handle), and the best kind of the best category (``duck``/``car``)."""
    L0, W0, H = (max(1e-3, feat[k]) for k in ("length", "width", "height"))
    dia = float(feat.get("diameter", 0.0))
    best_kind: dict[str, tuple[float, str | None]] = {}
    for cat, kind, (pl, pw, ph), pfill, phollow, phandle, ptop in PROTOTYPES:
        L, W, fill, hollow = L0, W0, feat["fill"], feat["hollow"]
        if cat in ROUND and dia > 0 and dia > W0:  # a partly seen round body: its fitted circle
            L, W, fill = max(L0, dia) if phandle else dia, dia, pfill  # handles lengthen a mug or pot
            hollow = feat.get("hollow_circle", hollow)
        Hc = max(H, ph) if feat.get("height_lower_bound") else H  # a cut-off object: at least H tall
        # log-size differences split into a common scale and the shape left over (orthogonal under
        # the weights): the shape is the category's, the scale varies more than any one family shows
        dl, dw, dh = math.log(L / pl), math.log(W / pw), math.log(Hc / ph)
        scale = (dl + dw + H_WEIGHT * dh) / (2.0 + H_WEIGHT)
        shape = (dl - scale) ** 2 + (dw - scale) ** 2 + H_WEIGHT * (dh - scale) ** 2
        d2 = shape / SIZE_SIGMA**2 + (2.0 + H_WEIGHT) * scale**2 / SCALE_SIGMA**2
        d2 += ((fill - pfill) / 0.12) ** 2
        d2 += ((hollow - phollow) / 0.45) ** 2
        d2 += ((feat["handle"] - phandle) / 0.5) ** 2
        d2 += ((feat.get("top_fill", ptop) - ptop) / TOP_FILL_SIGMA) ** 2
        lik = math.exp(-0.5 * d2)
        top, body = feat.get("top_colour"), feat.get("body_colour")
        if top is not None and body is not None:  # a top of the category's colour (its own, or its body's)
            lik *= 1.0 if same_colour(top, _PROTOTYPE_TOP.get(kind or cat, body)) else TOP_MISMATCH
        if cat not in best_kind or lik > best_kind[cat][0]:
            best_kind[cat] = (lik, kind)
    scores = normalise_scores({c: best_kind[c][0] + 1e-12 for c in best_kind}, CATEGORIES)
    top = argmax_key(scores)
    return scores, best_kind[top][1]


# ---- support planes and clusters -----------------------------------------------------------------


def point_image_normals(
    P: np.ndarray,
    valid: np.ndarray,
    depth: np.ndarray | None = None,
    max_jump: float = 0.02,
    jump_per_m: float = 0.02,
) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (H, W, 3) of a point image (H, W, 3) from central differences, and where they are
    defined (all four neighbours valid, no step between them longer than ``max_jump`` m plus
    ``jump_per_m`` per metre of ``depth``: far surfaces seen at a grazing angle have long steps)."""
    H, W, _ = P.shape
    n = np.zeros_like(P)
    ok = np.zeros((H, W), bool)
    du = P[1:-1, 2:] - P[1:-1, :-2]
    dv = P[2:, 1:-1] - P[:-2, 1:-1]
    c = np.cross(du, dv)
    norm = np.linalg.norm(c, axis=-1)
    lim = max_jump if depth is None else max_jump + jump_per_m * depth[1:-1, 1:-1]
    good = (
        valid[1:-1, 2:]
        & valid[1:-1, :-2]
        & valid[2:, 1:-1]
        & valid[:-2, 1:-1]
        & (norm > 1e-12)
        & (np.linalg.norm(du, axis=-1) < lim)
        & (np.linalg.norm(dv, axis=-1) < lim)
    )
    n[1:-1, 1:-1] = c / np.maximum(norm, 1e-12)[..., None]
    ok[1:-1, 1:-1] = good
    return n, ok


def _polygon_raster(poly_cells: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    img = np.zeros(shape, np.uint8)
    cv2.fillConvexPoly(img, poly_cells.astype(np.int32).reshape(-1, 1, 2), 1)
    return img.astype(bool)


def find_support_planes(
    P: np.ndarray,
    valid: np.ndarray,
    normals: np.ndarray,
    nok: np.ndarray,
    *,
    min_support_z: float = 0.2,
    max_support_z: float = 2.0,
    bin_m: float = 0.005,
    inlier_m: float = 0.006,
    min_pixels: int = 600,
    max_planes: int = 5,
    grid_m: float = 0.02,
    min_area_m2: float = 0.03,
    margin_m: float = 0.06,
) -> tuple[list[SupportPlane], list[np.ndarray]]:
    """Horizontal planes (see the module docstring) and, per plane, its inlier mask (H, W).

    A region smaller than ``min_area_m2`` is an object's top (a cube, a sponge), not a support. Each
    footprint is the convex hull of the inliers grown by ``margin_m``: an object at the image border
    stands on table that the view does not show."""
    up = nok & (normals[..., 2] ** 2 > 0.97**2) & valid
    z = P[..., 2]
    zu = z[up]
    zu = zu[(zu > min_support_z) & (zu < max_support_z)]
    planes: list[SupportPlane] = []
    inlier_masks: list[np.ndarray] = []
    if len(zu) < min_pixels:
        return planes, inlier_masks
    nb = int(math.ceil((max_support_z - min_support_z) / bin_m))
    hist, edges = np.histogram(zu, bins=nb, range=(min_support_z, max_support_z))
    hist = hist + np.concatenate([hist[1:], [0]])  # a plane straddling two bins
    used = np.zeros(nb, bool)
    for _ in range(max_planes):
        h = np.where(used, 0, hist)
        k = int(np.argmax(h))
        if h[k] < min_pixels:
            break
        used[max(0, k - 6) : k + 7] = True  # planes closer than ~3 cm are one
        z_guess = float(edges[k] + bin_m)
        sel = up & (np.abs(z - z_guess) < 2 * inlier_m)
        if sel.sum() < min_pixels:
            continue
        X = P[sel]
        a = b = 0.0
        c = float(np.median(X[:, 2]))
        for _it in range(2):  # least squares z = a x + b y + c, then on the points close to it
            A = np.c_[X[:, 0], X[:, 1], np.ones(len(X))]
            sol, *_ = np.linalg.lstsq(A, X[:, 2], rcond=None)
            if abs(sol[0]) > 0.05 or abs(sol[1]) > 0.05:  # > ~3 deg: keep it level
                sol = np.array([0.0, 0.0, float(np.median(X[:, 2]))])
            a, b, c = (float(x) for x in sol)
            res = X[:, 2] - (a * X[:, 0] + b * X[:, 1] + c)
            X = X[np.abs(res) < inlier_m]
            if len(X) < 10:
                break
        dz = z - (a * P[..., 0] + b * P[..., 1] + c)
        inl = valid & (np.abs(dz) < inlier_m) & (~nok | (normals[..., 2] ** 2 > 0.8**2))
        if inl.sum() < min_pixels:
            continue
        # split into connected regions of map xy (separate tables at the same height)
        xy = P[inl][:, :2]
        lo = xy.min(0) - 3 * grid_m
        ij = np.floor((xy - lo) / grid_m).astype(np.int64)
        shape = tuple(ij.max(0) + 4)
        occ = np.zeros(shape, bool)
        occ[ij[:, 0], ij[:, 1]] = True
        lab, nlab = ndimage.label(ndimage.binary_dilation(occ, iterations=2))
        pix_lab = lab[ij[:, 0], ij[:, 1]]
        inl_idx = np.flatnonzero(inl.ravel())
        for region in range(1, nlab + 1):
            m = pix_lab == region
            if m.sum() < min_pixels // 2:
                continue
            cells = ij[m]
            hull = cv2.convexHull(cells[:, ::-1].astype(np.int32))[:, 0, ::-1]  # (i, j) cells
            hull_xy = (hull + 0.5) * grid_m + lo
            if cv2.contourArea(hull_xy.astype(np.float32)) < min_area_m2:
                continue
            hull_xy = _grow_polygon(hull_xy, margin_m)
            mask = np.zeros(valid.shape, bool)
            mask.ravel()[inl_idx[m]] = True
            zc = float(np.median(P[mask][:, 2]))
            planes.append(SupportPlane(zc, (a, b, c), hull_xy, int(m.sum())))
            inlier_masks.append(mask)
    return planes, inlier_masks


@functools.lru_cache(maxsize=1)
def largest_footprint_m() -> float:
    """The longest footprint of the category templates (``objects.family_templates``: the basket's
    0.30 m): as much table as one object can hide beneath itself."""
    from tamma_lerobot.objects.family_templates import TRAIN_MEANS, fit_template

    return float(max(max(fit_template(c).size[:2]) for c in TRAIN_MEANS))


def support_hidden(view, depth: np.ndarray, pts: np.ndarray, plane, occluded_m: float = 0.02) -> np.ndarray:
    """Whether the support plane beneath each map-frame point (N, 3) is hidden from ``view``: the
    point's foot on the plane projects outside the image, or onto a pixel whose depth is at least
    ``occluded_m`` nearer than the foot (something in front of it). An object at the near edge of
    what a view shows of its table (the image's lower edge cuts the table in front of it, and the
    object itself hides the table behind it) stands on table that the view does not see: dev
    tidy-up room 503, a basket 0.24 m from the camera with 0.5 % of its points over the table the
    view saw. Where the view sees past the point to something else at the foot (the floor beside a
    table, a chair's back standing at it), the foot is visible and the point is not on the table."""
    intr = view.intrinsics
    H, W = int(intr.height), int(intr.width)
    foot_map = np.c_[pts[:, :2], plane.height_at(pts[:, :2])]
    T_cam_map = np.linalg.inv(np.asarray(view.T_map_cam, np.float64))
    foot_cam = foot_map @ T_cam_map[:3, :3].T + T_cam_map[:3, 3]
    z = foot_cam[:, 2]  # the foot's depth along the optical axis (m)
    hidden = np.zeros(len(pts), bool)
    front = z > 1e-6
    u = np.full(len(pts), -1.0)
    v = np.full(len(pts), -1.0)
    u[front] = intr.fx * foot_cam[front, 0] / z[front] + intr.cx
    v[front] = intr.fy * foot_cam[front, 1] / z[front] + intr.cy
    inside = front & (u >= 0) & (u <= W - 1) & (v >= 0) & (v <= H - 1)
    hidden[front & ~inside] = True
    iu, iv = np.round(u[inside]).astype(np.int64), np.round(v[inside]).astype(np.int64)
    d = depth[iv, iu]
    hidden[np.flatnonzero(inside)] = (d > 0) & (d < z[inside] - occluded_m)
    return hidden


def _grow_polygon(poly: np.ndarray, d: float) -> np.ndarray:
    """A convex polygon (K, 2) grown outwards by ``d`` (its vertices pushed away from the centroid)."""
    c = poly.mean(0)
    v = poly - c
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return c + v * (1.0 + d / np.maximum(n, 1e-9))


def cluster_points(points: np.ndarray, eps: float, voxel: float) -> np.ndarray:
    """Labels (N,) of 3-D clusters: points voxelised at ``voxel`` m, voxels joined when closer than
    ``eps`` (connected components of the radius graph)."""
    if len(points) == 0:
        return np.zeros(0, np.int64)
    ijk = np.floor(points / voxel).astype(np.int64) + (1 << 20)  # 21 bits per axis: +-4 km at 4 mm
    key = (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]
    uk, first, inv = np.unique(key, return_index=True, return_inverse=True)
    centres = (ijk[first] - (1 << 20) + 0.5) * voxel
    pairs = cKDTree(centres).query_pairs(eps, output_type="ndarray")
    n = len(centres)
    g = (
        coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        if len(pairs)
        else coo_matrix((n, n))
    )
    _, lab = connected_components(g, directed=False)
    return lab[inv.ravel()]


class ClassicalSegmenter(Segmenter):
    """Support planes + 3-D clusters + HSV colour names + shape categories (module docstring).

    Parameters (metres): ``min_height_m`` above the plane for object points (3 mm: the simulator's
    depth has no noise; use ~1 cm for a real D435), ``max_height_m`` (taller is not an object),
    ``min_support_z`` (lower horizontal planes, such as the floor, support nothing), ``eps_m`` /
    ``eps_px`` (cluster joining distance: at least ``eps_m``, or ``eps_px`` pixel spacings at that
    depth), ``min_pixels`` (smaller clusters are dropped; scaled to the image area of 320 x 240),
    ``max_extent_m`` (wider clusters are furniture, not objects). ``depth_holes``: also return
    objects that the depth camera does not see (glass, polished metal: :func:`depth_hole_objects`),
    their masks flagged ``meta["depth_hole"]`` and without depth until a completer fills them.
    ``hidden_support_m``: how far beyond the table the view shows a point above it may stand on it
    where the table beneath it is hidden from the view (:func:`support_hidden`; default
    :func:`largest_footprint_m`, 0 turns it off)."""

    name = "classical"
    shape_category = True

    def __init__(
        self,
        min_height_m: float = 0.003,
        max_height_m: float = 0.40,
        min_support_z: float = 0.2,
        eps_m: float = 0.011,
        eps_px: float = 2.5,
        voxel_m: float = 0.004,
        min_pixels: int = 40,
        max_extent_m: float = 0.5,
        plane_inlier_m: float = 0.006,
        min_plane_pixels: int = 500,
        depth_holes: bool = True,
        hidden_support_m: float | None = None,
    ):
        self.min_height_m = min_height_m
        self.max_height_m = max_height_m
        self.min_support_z = min_support_z
        self.eps_m = eps_m
        self.eps_px = eps_px
        self.voxel_m = voxel_m
        self.min_pixels = min_pixels
        self.max_extent_m = max_extent_m
        self.plane_inlier_m = plane_inlier_m
        self.min_plane_pixels = min_plane_pixels
        self.depth_holes = depth_holes
        self.hidden_support_m = largest_footprint_m() if hidden_support_m is None else float(hidden_support_m)

    def segment(self, view) -> ViewSegmentation:
        t0 = time.perf_counter()
        intr = view.intrinsics
        H, W = int(intr.height), int(intr.width)
        scale = (H * W) / (320 * 240)
        depth = np.nan_to_num(np.asarray(view.depth, np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        P, valid = lift_view(view, depth)
        normals, nok = point_image_normals(P, valid, depth)
        nz_img = view_normal_z(P, normals, nok, np.asarray(view.T_map_cam)[:3, 3]).ravel()  # for colour names
        planes, inliers = find_support_planes(
            P,
            valid,
            normals,
            nok,
            min_support_z=self.min_support_z,
            inlier_m=self.plane_inlier_m,
            min_pixels=max(100, int(self.min_plane_pixels * scale)),
        )
        out = ViewSegmentation([], planes, self.name, True)
        #: the depth holes this view's segmentation turned down: (x, y, w, h, why) image boxes
        self.last_hole_reasons: list = []
        if not planes:
            out.time_s = time.perf_counter() - t0
            return out
        any_inlier = np.zeros((H, W), bool)
        for m in inliers:
            any_inlier |= m
        # each point's support: the plane below it with the smallest height above, inside its footprint
        best_h = np.full((H, W), np.inf, np.float32)
        best_p = np.full((H, W), -1, np.int64)
        cand = valid & ~any_inlier
        for k, pl in enumerate(planes):
            hh = P[..., 2] - pl.height_at(P[..., :2])
            ok = cand & (hh > self.min_height_m) & (hh < self.max_height_m) & (hh < best_h)
            if not ok.any():
                continue
            pts = P[ok][:, :2].astype(np.float32)
            inside = (
                np.array(
                    [
                        cv2.pointPolygonTest(
                            pl.hull_xy.astype(np.float32).reshape(-1, 1, 2), (float(x), float(y)), False
                        )
                        >= 0
                        for x, y in pts
                    ]
                )
                if len(pts) < 64
                else _inside_convex(pl.hull_xy, pts)
            )
            idx = np.flatnonzero(ok.ravel())[inside]
            if self.hidden_support_m > 0 and not inside.all():
                # beyond the table this view shows: still on it where the table beneath is hidden
                rest = np.flatnonzero(ok.ravel())[~inside]
                P_rest = P.reshape(-1, 3)[rest]
                near = _inside_convex(_grow_polygon(pl.hull_xy, self.hidden_support_m), P_rest[:, :2])
                if near.any():
                    idx = np.concatenate([idx, rest[near][support_hidden(view, depth, P_rest[near], pl)]])
            best_h.ravel()[idx] = hh.ravel()[idx]
            best_p.ravel()[idx] = k
        obj = best_p >= 0
        min_px = max(8, int(self.min_pixels * scale))

        def finish() -> ViewSegmentation:
            if self.depth_holes:  # glass: holes in the depth, also where nothing with depth stands
                taken = np.zeros((H, W), bool)
                for m in out.masks:
                    taken |= m.mask
                out.masks += depth_hole_objects(view, depth, planes, inliers, taken, min_px=min_px, backend=self.name,
                                                reasons=self.last_hole_reasons)
            out.time_s = time.perf_counter() - t0
            return out

        if not obj.any():
            return finish()
        idx = np.flatnonzero(obj.ravel())
        pts = P.reshape(-1, 3)[idx]
        depth_med = float(np.median(depth.ravel()[idx]))
        eps = max(self.eps_m, self.eps_px * depth_med / float(intr.fx))
        lab = cluster_points(pts, eps, min(self.voxel_m, eps / 2.5))
        rgb = np.asarray(view.rgb).reshape(-1, 3)
        order = np.argsort(lab, kind="stable")
        uk, start, counts = np.unique(lab[order], return_index=True, return_counts=True)
        for s0, cnt in zip(start, counts, strict=True):
            if cnt < min_px:
                continue
            sel = order[s0 : s0 + cnt]
            cp = pts[sel]
            ext = cp.max(0) - cp.min(0)
            if max(ext[0], ext[1]) > self.max_extent_m:
                continue
            pix = idx[sel]
            planes_here = best_p.ravel()[pix]
            pk = int(np.bincount(planes_here).argmax())
            mask = np.zeros(H * W, bool)
            mask[pix] = True
            mask = mask.reshape(H, W)
            cs = colour_scores(rgb[pix], nz_img[pix])
            feat = shape_features(cp, planes[pk].height, rgb[pix])
            cats, kind = category_scores(feat)
            rows, cols = np.divmod(pix, W)
            border = bool(rows.min() <= 1 or cols.min() <= 1 or rows.max() >= H - 2 or cols.max() >= W - 2)
            conf = float(np.clip(cnt / (4.0 * min_px), 0.2, 1.0) * (0.6 if border else 1.0))
            out.masks.append(
                InstanceMask(
                    mask,
                    colour_name(cs),
                    cs,
                    argmax_key(cats),
                    cats,
                    conf,
                    kind,
                    planes[pk].height,
                    {"backend": self.name, "border": border, "plane": pk, "shape": feat},
                )
            )
        return finish()


def depth_hole_objects(view, depth, planes, inliers, taken, *, min_px: int = 10, hole_frac: float = 0.6,
                       min_support_frac: float = 0.4, max_width_m: float = 0.2, max_height_m: float = 0.35,
                       backend: str = "classical", reasons: list | None = None) -> list[InstanceMask]:
    """Objects the depth camera does not see (glass, polished metal): blobs of missing depth that stand
    on a support plane. A D435 returns almost no depth on a glass bottle, so point clusters miss it,
    but the table around it is measured: a region where at least ``hole_frac`` of the pixels (5 px
    window at 320 px width) have no depth, not touching the image's left, right or bottom border (the
    top may cut the object), solid (at least 60 % of its convex hull: the edge holes around a measured
    object form a ring), bordering other objects' masks for at most 30 % of its outline, whose
    lower boundary is mostly (``min_support_frac``) inliers of one support plane, 3-20 cm wide and
    3-35 cm tall.

    Its size comes from the plane: the ray through the blob's lowest pixels meets the plane at the
    object's front foot, which gives the distance; width and height follow from the blob's extent at
    that distance. Category from those (a round footprint of that width: ``category_scores`` with the
    fill of a circle), colour from its pixels. The mask has no depth: a completer
    (``depth_completion.ShapePriorCompleter``) fills it before fusion (``build_semantics(completer=)``),
    else fusion has no points for it and drops it (the paper's "Ours*" without completion).
    ``reasons``: a list that gets ``(x, y, w, h, why)`` for every hole region turned down."""

    def no(why: str) -> None:
        if reasons is not None:
            reasons.append((x0, y0, w, h, why))
    H, W = depth.shape
    k = max(3, int(round(5 * W / 320)) | 1)
    invalid = (~(depth > 0)).astype(np.float32)
    frac = cv2.blur(invalid, (k, k), borderType=cv2.BORDER_REPLICATE)
    hole = (frac >= hole_frac) & ~cv2.dilate(taken.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    intr = view.intrinsics
    T = np.asarray(view.T_map_cam, np.float64)
    out = []
    for blob in _hole_candidates(hole, np.asarray(view.rgb), inliers, min_px):
        ys_b, xs_b = np.nonzero(blob)
        x0, y0 = int(xs_b.min()), int(ys_b.min())
        w, h, area = int(xs_b.max()) - x0 + 1, int(ys_b.max()) - y0 + 1, int(blob.sum())
        # the foot and both sides must be in view; the top may be cut off (a tall bottle seen from close)
        if x0 <= 1 or x0 + w >= W - 1 or y0 + h >= H - 1:
            no("touches the left, right or bottom border")
            continue
        hull = cv2.convexHull(np.stack([xs_b, ys_b], 1).astype(np.int32))
        if area < 0.6 * max(1.0, cv2.contourArea(hull)):  # the edge holes around a measured object: a ring
            no("not solid (a ring)")
            continue
        ring = cv2.dilate(blob.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~blob
        if (ring & taken).sum() > 0.3 * ring.sum():  # missing depth on a part of a measured object
            no("borders a measured object")
            continue
        # the boundary band just below the blob: one support plane's inliers
        below = np.zeros_like(blob)
        cols = np.flatnonzero(blob.any(0))
        bottom = np.array([np.flatnonzero(blob[:, u]).max() for u in cols])
        for u, b in zip(cols, bottom, strict=True):
            below[min(H - 1, b + 1):min(H, b + 1 + max(2, k)), u] = True
        if below.sum() < 3:
            continue
        fr = [float((m & below).sum()) / float(below.sum()) for m in inliers]
        pk = int(np.argmax(fr))
        if fr[pk] < min_support_frac:
            no(f"foot not on a support ({fr[pk]:.2f})")
            continue
        # the support continues on both sides of the blob's lower third (a stereo shadow has the nearer
        # object that casts it on one side; a bowl's shadowed inside has its rim around it)
        low = ys_b >= ys_b.max() - max(2, (ys_b.max() - ys_b.min()) // 3)
        step = max(1, int(round(W / 160)))  # 1-3 px beside the blob at 160 px width: the same distance at any size
        side_ok = []
        for sgn in (-1, 1):
            edge = {}
            for y_, x_ in zip(ys_b[low], xs_b[low], strict=True):
                edge[y_] = min(edge.get(y_, x_), x_) if sgn < 0 else max(edge.get(y_, x_), x_)
            pts_side = [(y_, x_ + sgn * dx) for y_, x_ in edge.items() for dx in (step, 2 * step, 3 * step)
                        if 0 <= x_ + sgn * dx < W]
            side_ok.append(np.mean([inliers[pk][y_, x_] for y_, x_ in pts_side]) if pts_side else 0.0)
        if min(side_ok) < 0.25:
            no(f"support not on both sides ({side_ok[0]:.2f}, {side_ok[1]:.2f})")
            continue
        pl = planes[pk]
        # the front foot: rays through the lowest blob pixels hit the plane
        vs = bottom.astype(float) + 0.5
        us = cols.astype(float)
        rays = np.stack([(us - intr.cx) / intr.fx, (vs - intr.cy) / intr.fy, np.ones_like(us)], 1) @ T[:3, :3].T
        o = T[:3, 3]
        # plane z = a x + b y + c: (o + t r)_z = a (o + t r)_x + b (o + t r)_y + c
        a, b_, c0 = pl.coeffs
        num = a * o[0] + b_ * o[1] + c0 - o[2]
        den = rays[:, 2] - a * rays[:, 0] - b_ * rays[:, 1]
        ok = den < -1e-6
        if not ok.any():
            continue
        t = num / den[ok]
        feet = o + t[:, None] * rays[ok]
        if not _inside_convex(pl.hull_xy, feet[:, :2]).mean() > 0.5:
            continue
        z_cam = float(np.median(t))  # ~ range along the optical axis to the foot
        width = max(1, w - 2) * z_cam / intr.fx  # less the edge dropout on both sides (~1 px each)
        height = h * z_cam / intr.fy * 1.15  # the blob's top edge is the object's top rim, seen a bit from above
        if not (0.045 <= width <= max_width_m and 0.03 <= height <= max_height_m):
            no(f"size {width:.3f} x {height:.3f} m")
            continue
        foot = np.median(feet, 0)
        away = foot[:2] - o[:2]
        away /= max(1e-9, float(np.linalg.norm(away)))
        cxy = foot[:2] + away * width / 2
        feat = {"length": width, "width": width, "height": height, "fill": math.pi / 4, "hollow": 0.0,
                "handle": 0.0, "cx": float(cxy[0]), "cy": float(cxy[1]), "yaw": 0.0, "n": float(area),
                "height_lower_bound": bool(y0 <= 1)}  # the image's top cuts it: at least this tall
        cats, kind = category_scores(feat)
        cs = colour_scores(np.asarray(view.rgb)[blob])
        out.append(InstanceMask(blob, colour_name(cs), cs, argmax_key(cats), cats, 0.5, kind, pl.height,
                                {"backend": backend, "border": False, "plane": pk, "shape": feat,
                                 "depth_hole": True}))
    return out


def _hole_candidates(hole: np.ndarray, rgb: np.ndarray, inliers: list, min_px: int,
                     max_colour_dist: float = 20.0) -> list[np.ndarray]:
    """Regions of missing depth that may be one object each: every connected hole region; and where
    a region also takes in the background (a glass bottle near the top of the image joins the band of
    far pixels a D435 does not measure), the part of it that grows from where it meets a support
    (hole pixels just above plane inliers) through pixels of the colour found there (CIELAB distance
    below ``max_colour_dist``)."""
    H, W = hole.shape
    n, lab, stats, _ = cv2.connectedComponentsWithStats(hole.astype(np.uint8), connectivity=8)
    support = np.zeros((H, W), bool)
    for m in inliers:
        support |= m
    # a hole pixel with the support right below it (within 2 px): where an object stands
    below = np.zeros((H, W), bool)
    for d in (1, 2):
        below[:-d] |= support[d:]
    foot = hole & below
    labc = cv2.cvtColor(np.ascontiguousarray(rgb[..., :3]).astype(np.uint8), cv2.COLOR_RGB2LAB).astype(np.float32)
    out = []
    for c in range(1, n):
        x0, y0, w, h, area = (int(v) for v in stats[c])
        if area < min_px:
            continue
        comp = lab == c
        out.append(comp)
        touches = x0 <= 1 or y0 <= 1 or x0 + w >= W - 1 or y0 + h >= H - 1
        if not touches and area <= 0.1 * H * W:
            continue
        # split: colour-consistent regions grown from each stretch of foot pixels
        fk, flab = cv2.connectedComponents((foot & comp).astype(np.uint8), connectivity=8)
        for f in range(1, fk):
            seed = flab == f
            if seed.sum() < 3:
                continue
            ys, xs = np.nonzero(seed)
            rows = np.clip(np.r_[ys, ys - 1, ys - 2, ys - 3], 0, H - 1)
            cols = np.r_[xs, xs, xs, xs]
            ref = np.median(labc[rows, cols], 0)
            close = comp & (np.linalg.norm(labc - ref, axis=-1) < max_colour_dist)
            rk, rlab = cv2.connectedComponents(close.astype(np.uint8), connectivity=4)
            ids = np.unique(rlab[seed & close])
            region = np.isin(rlab, ids[ids > 0])
            region = cv2.morphologyEx(region.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool) & comp
            if min_px <= region.sum() < 0.9 * area:
                out.append(region)
    return out


def _inside_convex(hull_xy: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Points (N, 2) inside a convex polygon (K, 2) (either orientation), vectorised."""
    poly = np.asarray(hull_xy, float)
    if len(poly) < 3:
        return np.zeros(len(pts), bool)
    a = poly
    b = np.roll(poly, -1, axis=0)
    cross = (b[:, 0] - a[:, 0])[None] * (pts[:, 1:2] - a[:, 1][None]) - (b[:, 1] - a[:, 1])[None] * (
        pts[:, 0:1] - a[:, 0][None]
    )
    tol = 1e-9
    return (cross >= -tol).all(1) | (cross <= tol).all(1)


def lift_view(view, depth: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Map-frame point image (H, W, 3) float32 and validity (H, W) of a view (pinhole back-projection
    with OpenCV camera axes, ``p_map = T_map_cam @ p_cam``; the same as ``pointcloud.depth_to_points``)."""
    intr = view.intrinsics
    H, W = int(intr.height), int(intr.width)
    d = np.nan_to_num(
        np.asarray(view.depth if depth is None else depth, np.float32), nan=0.0, posinf=0.0, neginf=0.0
    )
    valid = d > 0
    T = np.asarray(view.T_map_cam, np.float64)
    x = ((np.arange(W, dtype=np.float32) - np.float32(intr.cx)) / np.float32(intr.fx))[None, :] * d
    y = ((np.arange(H, dtype=np.float32) - np.float32(intr.cy)) / np.float32(intr.fy))[:, None] * d
    R = T[:3, :3].astype(np.float32)
    t = T[:3, 3].astype(np.float32)
    P = np.empty((H, W, 3), np.float32)
    for k in range(3):
        P[..., k] = R[k, 0] * x + R[k, 1] * y + R[k, 2] * d + t[k]
    P[~valid] = 0.0
    return P, valid
