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
   a neighbour is another). The region whose colour name matches ``colour`` and whose centroid lies
   nearest the believed centre wins; without a colour match, the nearest.
4. ``pose.estimate_pose`` fits the category template to that region with the view's depth
   (visibility and free-space terms included) on the re-measured support plane.

Raises ``LookError`` (a ``PoseError``) with the cause when the view holds nothing that can be it.
"""

from __future__ import annotations

import numpy as np

from tamma_lerobot.perception.pose import PoseError, PoseEstimate, estimate_pose

CLEARANCE_M = 0.008  # above the support: the table's own depth noise at 0.4 m stays below
SUPPORT_BAND_M = 0.03  # pixels this close to the believed support height measure the support
MIN_REGION_PX = 25  # smaller regions are speckle, not an object at 0.3-0.5 m


class LookError(PoseError):
    """The object is not found in the view (nothing there, or nothing of its size and colour)."""


def locate_in_view(view, category: str, colour: str | None, centre, size, support_z: float,
                   radius_m: float) -> tuple[PoseEstimate, dict]:
    """Find the object in ``view`` (``rgb`` (H, W, 3) uint8, ``depth`` (H, W) m, ``intrinsics``,
    ``T_map_cam``) near the believed ``centre`` (map, its bounding box's centre) with believed ``size``
    (x, y, z), standing on ``support_z``, at most ``radius_m`` away (module docstring). Returns the
    pose estimate and what was seen (``n_regions``, ``colour_match``, ``support_z``, ``pixels``)."""
    import cv2

    from tamma_lerobot.geometry.pointcloud import depth_to_points
    from tamma_lerobot.perception.segmentation.classical import colour_name, colour_scores

    depth = np.nan_to_num(np.asarray(view.depth, np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    H, W = depth.shape
    rgb = np.asarray(view.rgb)
    if rgb.shape[:2] != (H, W):
        raise LookError(f"wrist view: rgb {rgb.shape[:2]} and depth {(H, W)} differ: pass aligned images")
    if not (depth > 0).any():
        raise LookError("wrist view: the depth is empty (camera covered, or too close to the object)")
    P, ok = depth_to_points(depth, view.intrinsics, depth_unit="m", T_base_cam=np.asarray(view.T_map_cam, float))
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
    regions = []
    for k in range(1, n):
        if stats[k, cv2.CC_STAT_AREA] < MIN_REGION_PX:
            continue
        m = labels == k
        pts = P[m]
        d = float(np.hypot(*(np.median(pts[:, :2], 0) - c[:2])))
        name = colour_name(colour_scores(rgb[m].reshape(-1, 3).astype(np.uint8)))
        regions.append((name == colour if colour else True, d, m, name))
    if not regions:
        raise LookError(f"nothing stands within {radius_m + half:.2f} m of the believed {colour or ''} {category} "
                        "in the wrist view")
    matches = [r for r in regions if r[0]]
    match, dist, mask, seen_colour = min(matches or regions, key=lambda r: r[1])
    plane = np.array([0.0, 0.0, 1.0, -z_support])
    est = estimate_pose(category=category, depth=depth, intrinsics=view.intrinsics,
                        T_map_cam=np.asarray(view.T_map_cam, float), mask=mask, plane=plane)
    return est, {"n_regions": len(regions), "colour_match": bool(match), "colour_seen": seen_colour,
                 "support_z": round(z_support, 4), "pixels": int(mask.sum())}
