"""Searching a table for an object the scan did not show.

A scan of a few views per table leaves parts of it unseen (behind a pot, under a basket's rim, at the
far side of a tall bottle) and shows small things in so few pixels that no instance forms (a 3 cm
cube at a metre and a half: a dozen pixels per view). When the query finds nothing the instruction
names, the policy looks there with the wrist camera, from 0.4-0.5 m, before it gives up.

1. :func:`search_spots`: where to look. The table top (the perceived rectangle, inset by
   ``EDGE_M``) is cut into ``cell_m`` cells. A cell is *seen* when some scan point lies on the top
   there or above it; *explained* when it lies under a fused instance's footprint (grown by
   ``cell_m``). The unseen cells, and the seen-but-unexplained cells holding at least
   ``MIN_STRAY_POINTS`` points standing above the top (something there that fused into no
   instance), are the candidates; their connected groups are the spots, the largest first. A group
   wider than the wrist view's footprint at the look distance is split into pieces of about
   ``VIEW_SPAN_M``.
2. :func:`new_instances`: what the search views show that the scene does not have. The views are
   segmented and fused on their own (``semantics.build_semantics``, no station registration: they
   are taken where the base stands now); an instance whose centre lies within an existing
   instance's footprint (grown by ``SAME_OBJECT_M``) on the same table is that object seen again
   and is dropped, the others are new. They come back *tentative* (seen in one search), with ids
   after the scene's.

Nothing here moves a robot: the policy drives, aims and takes the frames (``TaskRunner.search_view``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from tamma_lerobot.geometry.polygons import in_rect, within_rect


#: the table's rim this close to its edge is not searched (nothing stands on the edge)
EDGE_M = 0.03
#: a point this far above the table top stands on it (the top's own depth noise stays below)
ABOVE_TOP_M = 0.012
#: a seen cell not under any instance holding this many points above the top holds something
MIN_STRAY_POINTS = 3
#: an instance of a search view this close to an existing instance's footprint is that instance
SAME_OBJECT_M = 0.02
#: the side of the table area one wrist view covers well at the look distance (0.42 m, D435's
#: 69 x 42 deg field: ~0.58 x 0.33 m, of which the middle is used)
VIEW_SPAN_M = 0.30


@dataclasses.dataclass
class SearchSpot:
    """A part of a table to look at: ``aim`` (map xyz, on the top), ``area_m2`` of candidate cells,
    ``hidden`` of them never seen, ``stray`` seen with points that fused into no instance."""

    table: str
    aim: np.ndarray
    area_m2: float
    hidden: int
    stray: int

    def to_dict(self) -> dict:
        return {"table": self.table, "aim": np.round(self.aim, 3).tolist(), "area_m2": round(self.area_m2, 4),
                "hidden": self.hidden, "stray": self.stray}


def search_spots(points: np.ndarray, table: dict, instances, cell_m: float = 0.03,
                 min_cells: int = 2) -> list[SearchSpot]:
    """The spots of ``table`` (the runner's table dict: centre, size, yaw, height) to look at, those
    holding stray points first, then the largest, from the map points the scan saw of it (N, 3) and the scene's ``instances`` (module
    docstring). A group of fewer than ``min_cells`` cells counts only when it holds stray points."""
    from scipy import ndimage

    P = np.asarray(points, float)
    P = P[np.isfinite(P).all(1)]
    (cx, cy), (sx, sy), h, yaw = table["centre"], table["size"], float(table["height"]), float(table["yaw"])
    hx, hy = sx / 2 - EDGE_M, sy / 2 - EDGE_M
    if hx <= cell_m / 2 or hy <= cell_m / 2:
        return []
    nx, ny = max(1, int(math.ceil(2 * hx / cell_m))), max(1, int(math.ceil(2 * hy / cell_m)))
    c, s = math.cos(yaw), math.sin(yaw)

    def cells_of(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = xy - [cx, cy]
        u, v = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
        i, j = np.floor((u + hx) / cell_m).astype(int), np.floor((v + hy) / cell_m).astype(int)
        return i, j, (i >= 0) & (i < nx) & (j >= 0) & (j < ny)

    on = P[P[:, 2] > h - ABOVE_TOP_M]  # the top and what stands on it (the floor and the legs are below)
    i, j, ok = cells_of(on[:, :2])
    seen = np.zeros((nx, ny), bool)
    seen[i[ok], j[ok]] = True
    above = on[:, 2] > h + ABOVE_TOP_M
    n_above = np.zeros((nx, ny), int)
    np.add.at(n_above, (i[ok & above], j[ok & above]), 1)
    # cell centres in the map, and which lie under an instance's footprint
    gi, gj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    u, v = (gi + 0.5) * cell_m - hx, (gj + 0.5) * cell_m - hy
    centres = np.stack([cx + u * c - v * s, cy + u * s + v * c], -1).reshape(-1, 2)
    explained = np.zeros(nx * ny, bool)
    for inst in instances:
        if getattr(inst, "subscene", None) not in (None, table["name"]):
            continue
        ext = np.asarray(inst.extent, float)
        explained |= in_rect(centres, inst.centre, ext, float(inst.yaw), cell_m)
    explained = explained.reshape(nx, ny)
    stray = seen & ~explained & (n_above >= MIN_STRAY_POINTS)
    cand = (~seen & ~explained) | stray
    lab, n = ndimage.label(cand)
    grid_xy = centres.reshape(nx, ny, 2)
    spots = []
    for k in range(1, n + 1):
        ii, jj = np.nonzero(lab == k)
        if len(ii) < min_cells and not stray[ii, jj].any():
            continue
        for piece in _split(grid_xy[ii, jj], VIEW_SPAN_M):
            pi, pj = ii[piece], jj[piece]
            spots.append(SearchSpot(table["name"], np.r_[grid_xy[pi, pj].mean(0), h], float(len(pi)) * cell_m**2,
                                    int((~seen[pi, pj]).sum()), int(stray[pi, pj].sum())))
    spots.sort(key=lambda sp: (-(sp.stray > 0), -sp.area_m2))
    return spots


def _split(xy: np.ndarray, span_m: float) -> list[np.ndarray]:
    """Index arrays cutting ``xy`` (the cell centres of one group) into pieces no longer than about
    ``span_m``, evenly along the group's long axis."""
    idx = np.arange(len(xy))
    if len(xy) < 2:
        return [idx]
    d = xy - xy.mean(0)
    _, V = np.linalg.eigh(d.T @ d)
    t = d @ V[:, -1]
    n = max(1, int(math.ceil((t.max() - t.min()) / span_m)))
    edges = np.linspace(t.min(), t.max() + 1e-9, n + 1)
    pieces = [idx[(t >= a) & (t < b)] for a, b in zip(edges[:-1], edges[1:], strict=True)]
    return [p for p in pieces if len(p)]


def new_instances(found, existing, first_id: int, margin_m: float = SAME_OBJECT_M) -> list:
    """The instances of ``found`` (fused from search views alone) that none of ``existing`` already
    is (module docstring, step 2), renumbered from ``first_id``."""
    def same(inst, e) -> bool:
        other_table = e.subscene is not None and inst.subscene is not None and e.subscene != inst.subscene
        return not other_table and within_rect(inst.centre, e.centre, e.extent, float(e.yaw), margin_m)

    out = []
    for inst in found:
        if not any(same(inst, e) for e in existing):
            out.append(dataclasses.replace(inst, id=first_id + len(out)))
    return out


__all__ = ["EDGE_M", "SearchSpot", "VIEW_SPAN_M", "new_instances", "search_spots"]
