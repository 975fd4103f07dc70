"""Registering a scan's base stations to one another by the objects they all see.

A scan is recorded from a few base stations around each table. Each station's camera poses carry
that station's localisation error (a lidar SLAM base: a few cm and 1-2 deg, constant while the base
stands still), so two stations place one object centimetres apart, and fusion would see two
objects. ``register_stations`` estimates each station's planar error from the objects themselves,
as landmarks:

1. The views of each station are fused on their own (``semantics.fuse_views``, one view suffices):
   its objects' centres (a round body's from a circle fitted to what the station saw of it, so a
   side seen from one direction does not pull the centre), categories and colours.
2. Two stations' objects of the same category and colour on the same table, each the other's
   nearest within ``spread_m`` (``semantics.station_spread_m``), are one landmark seen twice.
3. Every station ``s`` gets a correction ``(dx, dy, dtheta)``: a turn by ``dtheta`` about its base
   position, then a shift. The corrections minimise the landmark disagreements (each weighted by
   the centres' noise ``landmark_sigma_m``) plus the prior that the errors are as small as the base
   promises (``sigma_m``, ``sigma_deg``): a linear least-squares problem, solved by iteratively
   reweighted least squares with Cauchy weights at ``landmark_sigma_m``, so that the few landmarks
   two stations saw from opposite sides (their centres centimetres apart) do not drag the rest.

4. The corrections are kept only when the landmarks' median disagreement exceeds twice their own
   noise (``2 landmark_sigma_m``) and the fit at least halves it: on exact poses with D435 noise
   the stations agree to 1-7 mm already, and a fit would only turn the centres' own few-mm biases
   (an object one station saw from one side) into station shifts, moving every object off.

A station with no landmark shared keeps its poses (its prior alone: no correction). Views without a
base pose (``meta["base_pose"]``) are left alone and registration says so.
"""

from __future__ import annotations

import math

import numpy as np

from tamma_lerobot.geometry.transforms import pose


def station_key(view) -> tuple | None:
    """The base station a view was taken from (its base pose, mm / mrad), or None when unknown."""
    bp = (getattr(view, "meta", None) or {}).get("base_pose")
    if bp is None:
        return None
    return tuple(int(round(1000 * float(v))) for v in bp)


def correction_T(base_xy, d) -> np.ndarray:
    """The map-frame correction of a station at ``base_xy``: turn by ``d[2]`` about it, shift by
    ``d[:2]``."""
    bx, by = float(base_xy[0]), float(base_xy[1])
    return pose(bx + d[0], by + d[1], 0.0, d[2]) @ pose(-bx, -by, 0.0, 0.0)


def register_stations(views, segmentations, spread_m: float, sigma_m: float, sigma_deg: float, fuse,
                      landmark_sigma_m: float = 0.01, **fuse_kwargs) -> tuple[dict, dict]:
    """Per-station corrections (``station_key`` -> 4x4 map-frame transform to apply to its views'
    ``T_map_cam``) and a report (stations, landmarks matched and kept, the corrections in mm / deg,
    the median disagreement before and after). ``fuse`` fuses one station's views
    (``semantics.fuse_views``, which calls this module). See the module docstring."""
    groups: dict[tuple, list[int]] = {}
    for i, v in enumerate(views):
        k = station_key(v)
        if k is not None and v.subscene and v.subscene != "room":
            groups.setdefault(k, []).append(i)
    report = {"stations": len(groups), "matches": 0, "kept": 0}
    if len(groups) < 2 or spread_m <= 0:
        report["skipped"] = "no base poses in the views" if not groups else "fewer than two stations"
        return {}, report
    keys = sorted(groups)
    bases = {k: np.array(k[:2], float) / 1000.0 for k in keys}
    marks: dict[tuple, list] = {}
    kw = {**fuse_kwargs, "min_views": 1, "keep_segmentations": False}
    for k in keys:
        idx = groups[k]
        sem = fuse([views[i] for i in idx], [segmentations[i] for i in idx], **kw)
        marks[k] = [((i.category, i.colour, i.subscene), np.asarray(i.centre[:2], float)) for i in sem.instances]
    pairs = []  # (station a, point in a, station b, point in b)
    for ia, a in enumerate(keys):
        for b in keys[ia + 1:]:
            for la, pa in marks[a]:
                cand = [(float(np.linalg.norm(pb - pa)), pb) for lb, pb in marks[b] if lb == la]
                if not cand:
                    continue
                d, pb = min(cand, key=lambda c: c[0])
                back = min(float(np.linalg.norm(pb - q)) for lq, q in marks[a] if lq == la)
                if d <= spread_m and back >= d - 1e-9:  # mutual nearest
                    pairs.append((a, pa, b, pb))
    report["matches"] = len(pairs)
    if not pairs:
        report["skipped"] = "no object seen from two stations"
        return {}, report
    col = {k: 3 * j for j, k in enumerate(keys)}
    J = np.array([[0.0, -1.0], [1.0, 0.0]])
    prior = np.array([sigma_m, sigma_m, math.radians(sigma_deg)])

    def solve(weights):
        rows, rhs = [], []
        for (a, pa, b, pb), w in zip(pairs, weights, strict=True):
            if w <= 0:
                continue
            r = np.zeros((2, 3 * len(keys)))
            r[:, col[a]:col[a] + 2] = np.eye(2)
            r[:, col[a] + 2] = J @ (pa - bases[a])
            r[:, col[b]:col[b] + 2] = -np.eye(2)
            r[:, col[b] + 2] = -(J @ (pb - bases[b]))
            rows.append(r * math.sqrt(w) / landmark_sigma_m)
            rhs.append((pb - pa) * math.sqrt(w) / landmark_sigma_m)
        P = np.zeros((3 * len(keys), 3 * len(keys)))
        for k in keys:
            P[col[k]:col[k] + 3, col[k]:col[k] + 3] = np.diag(1.0 / prior)
        A = np.vstack(rows + [P])
        y = np.concatenate(rhs + [np.zeros(3 * len(keys))])
        x, *_ = np.linalg.lstsq(A, y, rcond=None)
        return x

    def residuals(x):
        out = []
        for a, pa, b, pb in pairs:
            xa, xb = x[col[a]:col[a] + 3], x[col[b]:col[b] + 3]
            qa = pa + xa[:2] + xa[2] * (J @ (pa - bases[a]))
            qb = pb + xb[:2] + xb[2] * (J @ (pb - bases[b]))
            out.append(float(np.linalg.norm(qa - qb)))
        return np.array(out)

    # iteratively reweighted (Cauchy weights at the landmarks' noise): a few objects whose centres
    # two stations saw from opposite sides disagree by centimetres, and plain least squares would
    # spread their disagreement over every station
    x = solve(np.ones(len(pairs)))
    for _ in range(8):
        x = solve(1.0 / (1.0 + (residuals(x) / landmark_sigma_m) ** 2))
    use = residuals(x) <= 3 * landmark_sigma_m
    before = np.array([float(np.linalg.norm(pa - pb)) for _, pa, _, pb in pairs])
    after = residuals(x)
    med_before, med_after = float(np.median(before)), float(np.median(after))
    report.update(kept=int(use.sum()), median_before_mm=round(1000 * med_before, 1),
                  median_after_mm=round(1000 * med_after, 1))
    if not (med_before > 2 * landmark_sigma_m and med_after < 0.5 * med_before):
        # the stations agree already (exact poses): the centres' own biases, of a few mm where a
        # station saw an object from one side, are all the fit could explain
        report["skipped"] = (f"the stations already agree (median {1000 * med_before:.0f} mm, within twice the "
                             f"landmarks' {1000 * landmark_sigma_m:.0f} mm)" if med_before <= 2 * landmark_sigma_m
                             else "the fit would not halve the stations' disagreement")
        return {}, report
    corr = {k: correction_T(bases[k], x[col[k]:col[k] + 3]) for k in keys}
    report["corrections"] = [{"station": [round(v / 1000, 3) for v in k],
                              "shift_mm": round(1000 * float(np.hypot(*x[col[k]:col[k] + 2])), 1),
                              "turn_deg": round(math.degrees(float(x[col[k] + 2])), 2)} for k in keys]
    return corr, report


def apply_corrections(views, corrections: dict) -> int:
    """Correct the camera poses of the views of each corrected station in place (``T_map_cam <-
    C @ T_map_cam``); returns how many views moved."""
    n = 0
    for v in views:
        C = corrections.get(station_key(v))
        if C is not None:
            v.T_map_cam = C @ np.asarray(v.T_map_cam, float)
            n += 1
    return n
