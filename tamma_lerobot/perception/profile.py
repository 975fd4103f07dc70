"""A round container's wall profile from depth: how its radius changes with height.

The bounding box (``pose.estimate_pose``) gives a cup's or a bowl's rim radius and height; how far
its wall slopes in is a shape parameter of its own, and what a place into it needs: a bowl's floor
is its base radius less the wall, and a test-split bowl of base fraction 0.70 has a floor 7 mm wider
than the train family's typical 0.62 at the same rim. :func:`measured_shape` fits the wall of the
object's points (map frame, around the estimated pose's axis) as a circle whose radius changes
linearly with height (``segmentation.classical._refine_circle``: geometric, soft-L1, so the inner
wall seen from above and the depth noise do not bend it), on the band of heights where the wall
stands clear of the foot and the rim, and turns the radii at the foot and at the rim into the
family parameter the template takes (``objects.family_templates.MEASURED``): a bowl's
``base_fraction = r_foot / r_rim`` (on dev rooms 300-305 within 0.025 of the truth for 7 bowls,
1-2 mm of floor radius). A cup's taper is not taken: its wall narrows 3-8 mm over its height, the
size of the depth noise, and the fit read 0.02-0.05 for the dev cups' 0.09-0.11.

Too few wall points, too short a band or a fit that does not converge give nothing: the template
keeps the train family's value.
"""

from __future__ import annotations

import numpy as np

from tamma_lerobot.objects.family_templates import MEASURED

#: heights (fractions of the object's) of the wall band the profile is fitted on: above the foot's
#: rounding and the table's depth noise, below the rim's lip
BAND = (0.15, 0.85)
#: fewest wall points in the band for a profile
MIN_POINTS = 150
#: the height of the foot's radius: the families' base and bottom slabs (5-6 mm) are below it
FOOT_M = 0.005


def wall_radii(points_map: np.ndarray, T_map_obj: np.ndarray, height: float, radius: float
               ) -> tuple[float, float] | None:
    """``(r at the foot, r at the rim)`` (m) of a round object standing at ``T_map_obj`` (bottom centre,
    z up) with estimated ``height`` and rim ``radius``, from its map points (N, 3), or None."""
    from tamma_lerobot.perception.segmentation.classical import _refine_circle

    P = np.asarray(points_map, float)
    P = P[np.isfinite(P).all(1)]
    T = np.asarray(T_map_obj, float)
    q = (P - T[:3, 3]) @ T[:3, :3]  # object frame
    rho = np.hypot(q[:, 0], q[:, 1])
    band = (q[:, 2] > BAND[0] * height) & (q[:, 2] < BAND[1] * height) & (rho > 0.4 * radius) & (rho < 1.4 * radius)
    if band.sum() < MIN_POINTS or np.ptp(q[band, 2]) < 0.5 * (BAND[1] - BAND[0]) * height:
        return None
    z = q[band, 2]
    (cx, cy), r_mid, k = _refine_circle(q[band, :2], (0.0, 0.0), float(np.median(rho[band])), z=z)
    if not (np.isfinite([cx, cy, r_mid, k]).all() and r_mid > 0) or np.hypot(cx, cy) > 0.5 * radius:
        return None
    z_mean = float(np.mean(z))
    return r_mid + k * (FOOT_M - z_mean), r_mid + k * (height - z_mean)


def measured_shape(category: str, points_map: np.ndarray, T_map_obj: np.ndarray, size) -> dict:
    """The family parameters of ``category`` that its wall profile measures (module docstring), as
    ``{name: value}`` (as measured: the template holds it to its range); empty when the category
    has none or the points do not give it."""
    if category not in MEASURED:
        return {}
    sx, sy, sz = (float(s) for s in size)
    radii = wall_radii(points_map, T_map_obj, sz, max(sx, sy) / 2)
    if radii is None or min(radii) <= 0:
        return {}
    r_foot, r_rim = radii
    return {"base_fraction": round(r_foot / r_rim, 4)}  # the bowl's, the one category MEASURED has


__all__ = ["BAND", "FOOT_M", "MIN_POINTS", "measured_shape", "wall_radii"]
