"""Placement geometry: where an object fits inside a container, and whether one object is on or in
another (the judge of pick & place, stacking and tidy-up, for whichever world's poses it is given).

Poses are ``T_map_obj`` with the origin at the object's bottom centre, z up; footprints are convex
polygons in the object frame (``tamma_lerobot.objects.shapes.ObjectSpec.footprint``).
"""

from __future__ import annotations

import math

import numpy as np

from tamma_lerobot.geometry.polygons import convex_gap, place_polygon
from tamma_lerobot.geometry.transforms import rot2, yaw_of


def object_on(objs: dict, spec_b, a: str, b: str, tol_z: float = 0.015) -> bool:
    """``a`` rests on top of ``b`` (both upright): its bottom centre over ``b``'s box, at ``b``'s top."""
    Ta, Tb = objs[a]["T_map_obj"], objs[b]["T_map_obj"]
    p = np.linalg.solve(Tb, Ta[:, 3])[:3]
    sb = objs[b]["size"]
    cx = spec_b.params.get("bbox_centre_x", 0.0)
    inside_xy = abs(p[0] - cx) < sb[0] / 2 and abs(p[1]) < sb[1] / 2
    return bool(inside_xy and abs(p[2] - sb[2]) < tol_z and Ta[2, 2] > 0.95 and Tb[2, 2] > 0.95)


def object_inside(objs: dict, spec_c, a: str, container: str) -> bool:
    """``a``'s bottom centre lies in the upright container's interior."""
    Tc = objs[container]["T_map_obj"]
    p = np.linalg.solve(Tc, np.r_[objs[a]["T_map_obj"][:3, 3] + [0, 0, 0.005], 1.0])[:3]
    return bool(spec_c.interior.contains(p[None])[0] and Tc[2, 2] > 0.95)


def inside_spots(spec, container_spec, others=(), yaws=None, min_gap_m: float = 0.01) -> list[tuple]:
    """Where ``spec``'s object can stand inside ``container_spec``: ``(x, y, yaw, key)`` in the
    container frame, best first by ``key`` = (-gap to the nearest of ``others`` (footprint polygons in
    the container frame) capped at 3 cm, packing order). Every spot fits inside the walls
    (``fits_inside``) and keeps ``min_gap_m`` from the others.

    Candidates: a 7 x 5 grid (box) whose outer cells put the object against the walls (its narrow
    half-width from them), so that the first objects take the corners and the middle stays free for
    the later ones, and the centre. In a box the corners come first; in a round container the middle."""
    it = container_spec.interior
    yaws = [k * math.pi / 4 for k in range(8)] if yaws is None else list(yaws)
    span = (it.dims[0], it.dims[1]) if it.kind == "box" else (it.profile[0][1], it.profile[0][1])
    fp = np.asarray(spec.footprint, float)
    narrow = float(min(np.abs(fp[:, 0]).max(), np.abs(fp[:, 1]).max()))
    reach = [max(0.0, s - narrow - 0.009) for s in span]  # the fits_inside margin (8 mm) and a mm more
    fx = (-1, -2 / 3, -1 / 3, 0, 1 / 3, 2 / 3, 1) if it.kind == "box" else (-1, -0.5, 0, 0.5, 1)
    fy = (-1, -0.5, 0, 0.5, 1)
    cells = [(0.0, 0.0)] + [(a * reach[0], b * reach[1]) for a in fx for b in fy if (a, b) != (0, 0)]
    out = []
    for x, y in cells:
        for a in yaws:
            if not fits_inside(spec, container_spec, x, y, a):
                continue
            P = place_polygon(fp, x, y, a)
            gap = min((convex_gap(P, Q) for Q in others), default=1.0)
            if gap < min_gap_m:
                continue
            pack = -(abs(x) / span[0] + abs(y) / span[1]) if it.kind == "box" else math.hypot(x, y)
            out.append((x, y, a, (-min(gap, 0.03), round(pack, 6))))
    out.sort(key=lambda s: s[3])
    return out


def fits_inside(spec, container_spec, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> bool:
    """Whether ``spec``'s footprint at (x, y, yaw) of the container frame lies inside the container's
    interior at its floor (a few mm of margin)."""
    it = container_spec.interior
    P = place_polygon(spec.footprint, x, y, yaw)
    if it.kind == "box":
        m = 0.008
        return bool(np.all(np.abs(P[:, 0]) <= it.dims[0] - m) and np.all(np.abs(P[:, 1]) <= it.dims[1] - m))
    return bool(np.all(np.hypot(P[:, 0], P[:, 1]) <= float(it.profile[0][1]) - 0.004))


def surface_at(tables: dict, x: float, y: float, table: str | None = None) -> tuple[str, float] | None:
    """(table name, surface height) of the support surface under map (x, y), on ``table`` if named;
    None off every surface."""
    for t in tables.values():
        if table is not None and t["name"] != table:
            continue
        for s in t["surfaces"]:
            c, sz, yaw = np.asarray(s["centre"]), s["size"], s["yaw"]
            d = rot2(yaw).T @ (np.array([x, y]) - c)
            if abs(d[0]) <= sz[0] / 2 and abs(d[1]) <= sz[1] / 2:
                return t["name"], float(s["height"])
    return None


def footprint_radius(spec) -> float:
    """The largest distance of ``spec``'s footprint from its origin (m)."""
    return float(np.max(np.hypot(spec.footprint[:, 0], spec.footprint[:, 1])))


def free_spots(table: dict, objects: dict, spec_of, name: str, near_xy=None, step_m: float = 0.04,
               gap_m: float = 0.03, keep_m: dict | None = None) -> list:
    """(x, y) on ``table``'s first surface where ``name``'s footprint keeps ``gap_m`` from every other
    object of ``objects`` (world entries; ``spec_of(name)`` gives each one's shape), ``gap_m +
    keep_m[other]`` from the objects ``keep_m`` names (where a believed position may be that far off),
    and 4 cm from the edge, on a ``step_m`` grid, nearest ``near_xy`` first."""
    s = table["surfaces"][0]
    spec = spec_of(name)
    r = footprint_radius(spec)
    keep_m = keep_m or {}
    if any(not v >= 0.0 for v in keep_m.values()):
        raise ValueError(f"free_spots(keep_m={keep_m}): a distance to keep must be >= 0 (m)")
    others = [(place_polygon(spec_of(o["name"]).footprint, o["T_map_obj"][0, 3], o["T_map_obj"][1, 3],
                             yaw_of(o["T_map_obj"])), gap_m + float(keep_m.get(o["name"], 0.0)))
              for o in objects.values() if o["name"] != name]
    hx, hy = s["size"][0] / 2 - r - 0.04, s["size"][1] / 2 - r - 0.04
    out = []
    R, c = rot2(s["yaw"]), np.asarray(s["centre"], float)
    for lx in np.arange(-hx, hx + 1e-9, step_m):
        for ly in np.arange(-hy, hy + 1e-9, step_m):
            p = c + R @ [lx, ly]
            P = place_polygon(spec.footprint, p[0], p[1], 0.0)
            if all(convex_gap(P, Q) >= g for Q, g in others):
                out.append(p)
    if near_xy is not None:
        out.sort(key=lambda p: float(np.linalg.norm(p - np.asarray(near_xy)[:2])))
    return out
