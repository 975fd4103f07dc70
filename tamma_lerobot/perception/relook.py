"""Finding a known object again in one wrist-camera view: the closed-loop look before a grasp and
before a place or a pour.

The robot believes an object of ``category`` and ``colour`` stands at ``centre`` (map) on a support
at ``support_z``, from its scan. Between the scan and now the base's localisation has drifted and
the scan's stations disagreed with one another, so the belief is off by up to ``radius_m`` (see
``semantics.station_spread_m``). ``locate_in_view`` looks for it in a view the wrist camera takes
from where the base stands now; that view's camera pose carries today's localisation error, the same
the arm's motions carry, so the pose it finds is the one the arm must reach.

1. Every pixel is lifted to the map; the support height is re-measured as the median height of the
   pixels within ``SUPPORT_BAND_M`` of ``support_z`` around the object (the table as this view sees
   it).
2. Candidate pixels lie within ``radius_m`` plus the object's half-size of the believed centre (in
   xy) and between ``CLEARANCE_M`` above the support and a little above the object's believed top.
3. Their connected image regions are the candidates (an object the view sees whole is one region;
   a neighbour is another). The region whose colour name can be the object's and whose centroid lies
   nearest the believed centre wins, joined by every other such region that keeps the union's
   footprint within ``OWN_REGIONS_SLACK`` times the believed size: one object seen as several
   regions (a bottle's neck and body, where the shoulder's depth breaks), where a neighbour of the
   same colour would make it too long. A region can be the object when its colour is ``colour``, one
   the room's shading turns it into (a shaded orange side is brown, white grey:
   ``classical.same_colour``), or the colour the category shows on top (a sponge seen from above is
   its green scourer: ``classical.top_colours``). A region of another colour is another object: with
   only such regions the look finds nothing (a neighbour's pose would move the belief onto it).
   Nearness ranks the regions whose shape can be the object's first: one whose footprint is longer
   than the union allows, or whose top stands lower than ``LOW_TOP_SHARE`` of the believed height, is
   a neighbour of the same colour (dev tidy-up room 508: a yellow plate, whose centroid lay nearer a
   belief 90 mm off, beside the yellow cube sought), tried only after them. Where the fit to the
   first region scores below ``min_score`` and another region could seed the object, that one is
   fitted too, and the better fit wins.
4. **Objects without depth** (a clear glass bottle: a D435 returns ~3 % of its pixels): when no region
   matches the colour, or the matching ones hold less than ``ALMOST_NO_DEPTH`` of the pixels the
   object should cover at that distance, the view's depth holes are looked at as the scan does: the
   classical segmenter's depth-hole masks (missing depth standing on a support plane, the support
   measured on both sides: ``segmentation.classical.depth_hole_objects``) whose centroid lies within
   the search radius of the believed centre projected into the image, those of the believed colour
   first, then the nearest. The first whose depth the shape prior completes
   (``semantics.complete_depth_holes`` with ``make_completer("shape_prior")`` and the believed
   category: template silhouette IoU >= 0.6, no fallback, filled only inside the template's surface
   and where depth was missing; on a copy, the caller's view keeps its depth) replaces the regions:
   its completed pixels are the mask of step 5. A hole the category's shape does not explain leaves
   the regions as they were (without any, the ``LookError`` says why). An object seen with its depth
   is found exactly as without this step.
5. ``pose.estimate_pose`` fits the category template to that region with the view's depth
   (visibility and free-space terms included) on the re-measured support plane. A completed hole is
   fitted on its completed depth at the template's own size: the hole's outline holds the camera's
   edge dropout around the glass, so the size the prior gives it is too large, and no measurement.

Raises ``LookError`` (a ``PoseError``) with the cause when the view holds nothing that can be it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tamma_lerobot.perception.pose import PoseError, PoseEstimate, estimate_pose

CLEARANCE_M = 0.008  # above the support: the table's own depth noise at 0.4 m stays below
SUPPORT_BAND_M = 0.03  # pixels this close to the believed support height measure the support
MIN_REGION_PX = 25  # smaller regions are speckle, not an object at 0.3-0.5 m
#: a colour-matched region with less than this fraction of the object's expected image area is
#: "almost no depth": the few returns a D435 keeps on glass, not the object seen
ALMOST_NO_DEPTH = 0.2
#: regions of the object's colour join the nearest one while their union's footprint stays within
#: this times the believed size (+1 cm of depth noise): the believed size is the scan's estimate
OWN_REGIONS_SLACK = 1.25
#: a region whose top stands lower above the support than this share of the believed height is not
#: the object seen whole (a plate of the cube's colour, 2 cm high against the cube's 5 cm); a view
#: from 55 deg above sees every object's top, so the share only needs the belief's height error
LOW_TOP_SHARE = 0.5


class LookError(PoseError):
    """The object is not found in the view (nothing there, or nothing of its size and colour)."""


def locate_in_view(view, category: str, colour: str | None, centre, size, support_z: float,
                   radius_m: float, complete_holes: bool = True, min_score: float = 0.6
                   ) -> tuple[PoseEstimate, dict]:
    """Find the object in ``view`` (``rgb`` (H, W, 3) uint8, ``depth`` (H, W) m, ``intrinsics``,
    ``T_map_cam``) near the believed ``centre`` (map, its bounding box's centre) with believed ``size``
    (x, y, z), standing on ``support_z``, at most ``radius_m`` away (module docstring).
    ``complete_holes``: look for it in the view's depth holes when its depth is missing (step 4).
    ``min_score``: a fit poorer than this to the first region also tries the next (step 3).
    Returns the pose estimate and what was seen (``n_regions``, ``colour_match``, ``colour_seen``,
    ``support_z``, ``pixels``, ``completed``: whether the depth came from the shape prior, and
    ``filled_px``: how many pixels it filled). ``view`` itself is never modified."""
    import cv2

    from tamma_lerobot.geometry.pointcloud import depth_to_points
    from tamma_lerobot.perception.segmentation.classical import colour_name, colour_scores, same_colour, top_colours

    depth = np.nan_to_num(np.asarray(view.depth, np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    H, W = depth.shape
    rgb = np.asarray(view.rgb)
    if rgb.shape[:2] != (H, W):
        raise LookError(f"wrist view: rgb {rgb.shape[:2]} and depth {(H, W)} differ: pass aligned images")
    if not (depth > 0).any():
        raise LookError("wrist view: the depth is empty (camera covered, or too close to the object)")
    T_map_cam = np.asarray(view.T_map_cam, float)
    P, ok = depth_to_points(depth, view.intrinsics, depth_unit="m", T_base_cam=T_map_cam)
    P, ok = np.asarray(P).reshape(H, W, 3), np.asarray(ok).reshape(H, W)
    c = np.asarray(centre, float)
    half = 0.5 * float(np.hypot(size[0], size[1]))
    r_xy = np.hypot(P[..., 0] - c[0], P[..., 1] - c[1])
    near = ok & (r_xy <= radius_m + half)
    band = near & (np.abs(P[..., 2] - support_z) < SUPPORT_BAND_M)
    z_support = float(np.median(P[..., 2][band])) if band.sum() >= 30 else float(support_z)
    top = z_support + float(size[2]) * 1.3 + 0.03
    cand = near & (P[..., 2] > z_support + CLEARANCE_M) & (P[..., 2] < top)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(cand.astype(np.uint8), connectivity=8)
    tops = top_colours(category)
    regions = []
    for k in range(1, n):
        if stats[k, cv2.CC_STAT_AREA] < MIN_REGION_PX:
            continue
        m = labels == k
        pts = P[m]
        mid = np.median(pts[:, :2], 0)
        name = colour_name(colour_scores(rgb[m].reshape(-1, 3).astype(np.uint8)))
        regions.append((not colour or same_colour(name, colour) or name in tops, float(np.hypot(*(mid - c[:2]))), m,
                        name, mid))
    matches = [r for r in regions if r[0]]
    hole, why_hole = None, ""
    if complete_holes and (not matches or max(int(r[2].sum()) for r in matches)
                           < ALMOST_NO_DEPTH * _expected_px(view.intrinsics, T_map_cam, c, size)):
        hole, why_hole = _complete_hole_near(view, depth, category, colour, c, radius_m + half)
    if hole is not None:
        mask, depth, filled, match, seen_colour = hole
        seeds = [(mask, seen_colour)]
    elif not regions:
        raise LookError(f"nothing stands within {radius_m + half:.2f} m of the believed {colour or ''} "
                        f"{category} in the wrist view{why_hole}")
    elif not matches:
        seen = ", ".join(sorted({r[3] for r in regions}))
        raise LookError(f"nothing of the {colour} {category}'s colour within {radius_m + half:.2f} m of its "
                        f"belief in the wrist view, only {seen} (other objects){why_hole}")
    else:
        # the nearest colour-matched region, and the others that keep the union within the object's
        # size: one object seen as several regions (a bottle's neck and body, where its shoulder's
        # depth breaks), while a neighbour of the same colour would make it too long
        longest = OWN_REGIONS_SLACK * max(float(size[0]), float(size[1])) + 0.01

        def footprint(m) -> float:
            return float(max(cv2.minAreaRect(P[m][:, :2].astype(np.float32))[1]))

        def unlike(r) -> bool:  # a neighbour of the object's colour: too long, or too low to be it
            top_seen = float(np.percentile(P[r[2]][:, 2], 99)) - z_support
            return footprint(r[2]) > longest or top_seen < LOW_TOP_SHARE * float(size[2])

        ranked = sorted(matches, key=lambda r: (unlike(r), r[1]))
        seeds = []  # (mask, colour name) of the object grown from a region; two are ever fitted
        for seed in ranked:
            if len(seeds) == 2:
                break
            if any((seed[2] & m).any() for m, _ in seeds):
                continue
            mask = seed[2].copy()
            for r in ranked:
                if r is not seed and footprint(mask | r[2]) <= longest:
                    mask = mask | r[2]
            own = [r for r in ranked if (r[2] & mask).any()]
            seeds.append((mask, max(own, key=lambda r: int(r[2].sum()))[3]))
        match, filled = True, 0
    plane = np.array([0.0, 0.0, 1.0, -z_support])
    # a completed hole's size is no measurement: its outline holds the D435's edge dropout and stereo
    # shadow (2-4 px at 0.4 m), so the prior's template is ~30 % wide and its centre behind the glass;
    # the front surface, anchored at the foot, is right (the room's bottle: median error 11 -> 5.6 mm)
    best = None
    for mask, seen_colour in seeds:
        est = estimate_pose(category=category, depth=depth, intrinsics=view.intrinsics,
                            T_map_cam=T_map_cam, mask=mask, plane=plane, estimate_size=hole is None)
        if best is None or est.score > best[0].score:
            best = (est, mask, seen_colour)
        if est.score >= min_score:
            break
    est, mask, seen_colour = best
    return est, {"n_regions": len(regions), "colour_match": bool(match), "colour_seen": seen_colour,
                 "support_z": round(z_support, 4), "pixels": int(mask.sum()),
                 "completed": hole is not None, "filled_px": int(filled)}


def _expected_px(intr, T_map_cam: np.ndarray, centre: np.ndarray, size) -> float:
    """Roughly how many pixels the object covers seen from the camera: its side (widest footprint
    extent by height) at the centre's depth; an underestimate, since the top shows too."""
    z = float((np.linalg.inv(T_map_cam) @ np.r_[centre[:3], 1.0])[2])
    if z <= 0.05:
        return 0.0
    return float(max(size[0], size[1]) * size[2] * intr.fx * intr.fy / z**2)


def _depth_holes(view, reasons: list) -> list:
    """The classical segmenter's depth-hole masks of ``view`` (the scan's segmenter and parameters:
    ``depth_hole_objects`` on its support planes). ``reasons`` gets ``(image centre or None, why)`` for
    each hole turned down (None: none could be looked for)."""
    from tamma_lerobot.perception.segmentation.classical import ClassicalSegmenter

    seg = ClassicalSegmenter()
    out = seg.segment(view)
    if not out.planes:
        reasons.append((None, "no support plane in view"))
        return []
    reasons += [((x + w / 2, y + h / 2), why) for x, y, w, h, why in seg.last_hole_reasons]
    return [m for m in out.masks if m.meta.get("depth_hole")]


def _complete_hole_near(view, depth: np.ndarray, category: str, colour: str | None, centre: np.ndarray,
                        reach_m: float) -> tuple[tuple | None, str]:
    """Step 4 of the module docstring: the depth hole near the believed centre that the category's
    shape prior completes. Returns ``((mask, completed depth, pixels filled, colour match, colour
    name), "")``, or ``(None, why)`` with ``why`` a clause for the ``LookError``."""
    from tamma_lerobot.perception.depth_completion import make_completer
    from tamma_lerobot.perception.segmentation.base import ViewSegmentation
    from tamma_lerobot.perception.semantics import HOLE_MIN_IOU, complete_depth_holes
    from tamma_lerobot.perception.views import RGBDView

    intr = view.intrinsics
    T = np.asarray(view.T_map_cam, float)
    p = np.linalg.inv(T) @ np.r_[centre[:3], 1.0]
    if p[2] <= 0.05:
        return None, " (its believed centre is behind the camera)"
    u0, v0 = intr.fx * p[0] / p[2] + intr.cx, intr.fy * p[1] / p[2] + intr.cy
    r_px = reach_m * intr.fx / p[2]  # the search radius at the centre's depth
    probe = RGBDView(np.asarray(view.rgb), depth, T, intr)
    reasons: list = []
    holes = []
    for m in _depth_holes(probe, reasons):
        ys, xs = np.nonzero(m.mask)
        d_px = float(np.hypot(xs.mean() - u0, ys.mean() - v0))
        if d_px <= r_px:
            holes.append((m.colour == colour if colour else True, d_px, m))
    if not holes:
        # the cause for the turned-down hole nearest the believed centre, if one was near
        near = [(0.0 if uv is None else float(np.hypot(uv[0] - u0, uv[1] - v0)), why) for uv, why in reasons]
        near = [n for n in near if n[0] <= r_px]
        return None, (f" (and no depth hole stands there: the nearest is turned down, {min(near)[1]})"
                      if near else " (and no depth hole stands there)")
    completer = make_completer("shape_prior")
    why = []
    for match, _, m in sorted(holes, key=lambda h: (not h[0], h[1])):
        one = RGBDView(probe.rgb, depth.copy(), T, intr)  # complete_depth_holes fills in place
        completer.last_report = {}
        as_believed = ViewSegmentation([dataclasses.replace(m, category=category)], [])  # not its shape guess
        fills = complete_depth_holes([one], [as_believed], completer, min_iou=HOLE_MIN_IOU, mask_kind="depth_hole")
        rep = completer.last_report
        if not fills:
            # the acceptance rule's own terms (the completer's fallback names its lower min_iou)
            why.append(f"silhouette IoU {rep['iou']:.2f} < {HOLE_MIN_IOU}" if "iou" in rep
                       else rep.get("fallback") or "completion failed")
            continue
        prior = rep.get("prior_mask")
        mask = (m.mask if prior is None else prior) & (np.asarray(one.depth) > 0)
        return (mask, np.asarray(one.depth, np.float32), int(fills[0][1].size), match, m.colour), ""
    return None, f" (and the {category}'s shape prior explains no depth hole there: {'; '.join(why)})"
