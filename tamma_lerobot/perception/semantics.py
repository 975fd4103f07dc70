"""Multi-view fusion of per-view instance masks into the scene's object instances.

``fuse_views(views, segmentations)`` lifts every mask of every view to map-frame points with that
view's depth and pose, associates the masks across views by 3-D overlap (the fraction of a mask's
points within ``match_dist_m`` of an instance's points, one-to-one per view by the Hungarian
method), merges instances that overlap after the pass, keeps those seen in fewer than ``min_views``
views apart as *tentative* (dropped when most of their points lie on a confirmed instance: a
shifted second copy), and returns a :class:`SceneSemantics`. Views are taken nearest first (close table views
shape the instances before far overviews add to them). Two instances that one mask covers and that
no view saw as separate masks are pieces of one object (early views saw it in part) and are joined;
a mask that covers two instances some view did separate (two touching objects merged by one view)
adds no points, and its pixels go to the nearest of them in the instance images.

Returns:

- ``instances``: :class:`ObjectInstance` (id, category, colour, centre in the map, points (M, 3),
  extent, subscene, n_views, scores ...), ids 0..N-1 ordered by subscene then position;
- ``tentative``: the same for the objects seen in one view only (the others' views hid them), ids
  N.. after the instances'; queries turn to them only when nothing confirmed matches;
- ``instance_images``: for every input view an (H, W) int32 image of global instance ids (-1: none),
  so the Gaussian scene memory can carry an instance id per Gaussian.

Per instance:

- **points**: the union of its masks' points on a ``voxel_m`` grid, keeping the voxels seen in at
  least two of its views (one-view strays are dropped) once it has four views or more.
- **centre**: the centre of the footprint's minimum-area rectangle in xy (of a round body seen from
  one side only, whose points are an arc: the centre of the circle fitted to it, and the circle's
  diameter as its extent); z halfway between its
  support surface (the median support height of its masks; the lowest points when none is known)
  and its top. This is the bounding-box centre of ``ground_truth_objects``, up to what the views
  saw. **extent**: (length, width, height) of that rectangle and height, ``yaw`` its direction.
- **colour**: the mean of two colour-score vectors, named by ``classical.colour_name``: the HSV
  scores of the fused voxels' colours (each surface patch once, whatever the number of views that saw
  it) and the pixel-weighted mean of the masks' own scores (a backend may know better than HSV).
- **category**: for a backend whose categories come from per-view shape (the classical one), the
  shape classifier re-run on the fused points (all views together see the whole object), mixed
  with the per-view votes; otherwise the confidence- and pixel-weighted mean of the per-view scores.
- **subscene**: the table whose scan views saw it most (a sighting from a view aimed at another
  table more than 0.8 m away counts a quarter); with no table view, the nearest subscene aim point
  within 1 m, else ``"room"``. The aim point of a subscene is the median of its views' central
  pixels in the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from tamma_lerobot.geometry.polygons import in_rect, within_rect
from tamma_lerobot.perception.segmentation.base import (
    CATEGORIES,
    HOLDING_RECEPTACLES,
    PALETTE,
    ViewSegmentation,
    argmax_key,
    normalise_scores,
)
from tamma_lerobot.perception.segmentation.classical import (
    ACHROMATIC,
    ROUND as ROUND_CATEGORIES,
    category_scores,
    colour_name,
    colour_scores,
    footprint_fill,
    lift_view,
    shape_features,
)


@dataclass
class ObjectInstance:
    """A global object instance of the scene (see the module docstring)."""

    id: int
    category: str
    colour: str
    centre: np.ndarray
    points: np.ndarray
    extent: np.ndarray
    subscene: str | None
    n_views: int
    scores: dict
    kind: str | None = None
    yaw: float = 0.0
    support_height: float | None = None
    point_colours: np.ndarray | None = None
    views: list[int] = field(default_factory=list)

    @property
    def description(self) -> str:
        """``"<colour> <category>"`` (the kind for a toy: ``"yellow duck"``)."""
        noun = self.kind if (self.category == "toy" and self.kind) else self.category
        return f"{self.colour} {noun}"

    def label(self) -> str:
        """``"green mug on table_2"``."""
        where = f" on {self.subscene}" if self.subscene and self.subscene != "room" else ""
        return f"{self.description}{where}"

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "category": self.category,
            "kind": self.kind,
            "colour": self.colour,
            "centre": [float(x) for x in self.centre],
            "extent": [float(x) for x in self.extent],
            "yaw": float(self.yaw),
            "subscene": self.subscene,
            "n_views": self.n_views,
            "n_points": int(len(self.points)),
            "confidence": float(self.scores.get("confidence", 0.0)),
            "category_scores": dict(self.scores.get("category", {})),
            "colour_scores": dict(self.scores.get("colour", {})),
        }


@dataclass
class SceneSemantics:
    """Fused instances, one instance-id image per input view, the per-view segmentations and the
    subscenes' aim points ``{name: {"centre": (x, y, z), "n_views": n}}`` (``centre`` None when no
    view of it had depth at its centre pixel). ``tentative``: instances seen in fewer views than
    fusion asked for, not part of ``instances`` (queries fall back to them only when nothing
    confirmed matches); their ids follow the instances' and they are labelled in
    ``instance_images`` too. ``depth_fills``: the depth
    that completion wrote into the views' depth-hole masks before fusion, ``(view index, flat pixel
    indices, metres)`` (:func:`apply_depth_fills` puts it back into views loaded again).
    ``registration``: what registering the scan's stations found (``perception.register``: the
    report, and ``corrections`` as ``[station key, 4x4]`` pairs that :func:`apply_registration`
    puts back into views loaded again); empty when the views were fused as given."""

    instances: list[ObjectInstance]
    instance_images: list[np.ndarray]
    segmentations: list[ViewSegmentation]
    subscenes: dict[str, dict]
    depth_fills: list = field(default_factory=list)
    tentative: list[ObjectInstance] = field(default_factory=list)
    registration: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.instances)

    def __iter__(self):
        return iter(self.instances)

    def get(self, instance_id: int) -> ObjectInstance:
        for inst in self.instances:
            if inst.id == instance_id:
                return inst
        raise KeyError(f"no instance {instance_id}: the scene has ids 0..{len(self.instances) - 1}")

    def in_subscene(self, name: str) -> list[ObjectInstance]:
        return [i for i in self.instances if i.subscene == name]

    def summary(self) -> str:
        """One line per subscene: ``table_0: green bottle, white plate, ...``."""
        by: dict[str, list[str]] = {}
        for inst in self.instances:
            by.setdefault(str(inst.subscene), []).append(inst.description)
        return "; ".join(f"{k}: {', '.join(sorted(v))}" for k, v in sorted(by.items()))


class _Track:
    """An instance being built: its masks' points (chunks with their view), voxelised on demand."""

    def __init__(self, voxel: float):
        self.voxel = voxel
        self.chunks: list[tuple] = []  # (voxel keys, point sums, colour sums, counts, view)
        self.members: list[tuple[int, int]] = []
        self._cache: tuple | None = None
        self._tree: cKDTree | None = None
        self.lo = np.full(3, np.inf)
        self.hi = np.full(3, -np.inf)

    def add(self, view_idx: int, mask_idx: int, pts: np.ndarray, rgb: np.ndarray) -> None:
        """Add a mask's points (N, 3) and colours (N, 3), voxelised at once."""
        self.members.append((view_idx, mask_idx))
        keys = _voxel_keys(pts, self.voxel)
        uk, inv = np.unique(keys, return_inverse=True)
        k = len(uk)
        cnt = np.bincount(inv, minlength=k).astype(np.float64)
        s_pts = np.stack([np.bincount(inv, pts[:, d], k) for d in range(3)], 1)
        s_rgb = np.stack([np.bincount(inv, rgb[:, d].astype(np.float64), k) for d in range(3)], 1)
        self.chunks.append((uk, s_pts, s_rgb, cnt, view_idx))
        self.lo = np.minimum(self.lo, pts.min(0))
        self.hi = np.maximum(self.hi, pts.max(0))
        self._cache = self._tree = None

    def absorb(self, other: _Track) -> None:
        self.members += other.members
        self.chunks += other.chunks
        self.lo = np.minimum(self.lo, other.lo)
        self.hi = np.maximum(self.hi, other.hi)
        self._cache = self._tree = None

    def voxels(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Voxel centres (mean of their points) (K, 3), mean colours (K, 3) and the number of distinct
        views that saw each voxel (K,)."""
        if self._cache is None:
            keys = np.concatenate([c[0] for c in self.chunks])
            s_pts = np.concatenate([c[1] for c in self.chunks])
            s_rgb = np.concatenate([c[2] for c in self.chunks])
            cnt = np.concatenate([c[3] for c in self.chunks])
            vid = np.concatenate([np.full(len(c[0]), c[4], np.int64) for c in self.chunks])
            uk, inv = np.unique(keys, return_inverse=True)
            k = len(uk)
            n = np.bincount(inv, cnt, k)
            cen = np.stack([np.bincount(inv, s_pts[:, d], k) for d in range(3)], 1) / n[:, None]
            col = np.stack([np.bincount(inv, s_rgb[:, d], k) for d in range(3)], 1) / n[:, None]
            nv = int(vid.max()) + 1
            pair = np.unique(inv.astype(np.int64) * nv + vid)
            nview = np.bincount(pair // nv, minlength=k)
            self._cache = (cen, col, nview)
        return self._cache

    def centres(self) -> np.ndarray:
        return self.voxels()[0]

    def kdtree(self) -> cKDTree:
        if self._tree is None:
            self._tree = cKDTree(self.centres())
        return self._tree

    def views(self) -> set[int]:
        return {v for v, _ in self.members}

    def near(self, pts: np.ndarray, dist: float) -> np.ndarray:
        """Distance (N,) of each of ``pts`` to this track's voxels (inf beyond ``dist``)."""
        lo, hi = pts.min(0), pts.max(0)
        if not self.chunks or (lo > self.hi + dist).any() or (hi < self.lo - dist).any():
            return np.full(len(pts), np.inf)
        d, _ = self.kdtree().query(pts, k=1, distance_upper_bound=dist)
        return d

    def overlap(self, pts: np.ndarray, dist: float) -> float:
        """Fraction of ``pts`` within ``dist`` of this track's voxels."""
        if not len(pts):
            return 0.0
        return float(np.isfinite(self.near(pts, dist)).mean())


def _voxel_keys(pts: np.ndarray, voxel: float) -> np.ndarray:
    """One int64 key per point of its ``voxel`` cell (21 bits per axis: +-5 km at 5 mm)."""
    ijk = np.floor(pts / voxel).astype(np.int64) + (1 << 20)
    return (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]


def _overlaps(samples: list[np.ndarray], tracks: list[_Track], dist: float) -> np.ndarray:
    """(masks, tracks) fraction of each mask's sample points within ``dist`` of each track."""
    cost = np.zeros((len(samples), len(tracks)))
    for j, smp in enumerate(samples):
        if len(smp) >= 5:
            for t, tr in enumerate(tracks):
                cost[j, t] = tr.overlap(smp, dist)
    return cost


def _merge_into(keep: _Track, other: _Track, assign: dict) -> None:
    """Move ``other`` into ``keep`` and point every assignment of ``other`` at ``keep``."""
    keep.absorb(other)
    for k, v in assign.items():
        if v is other:
            assign[k] = keep
        elif isinstance(v, tuple):
            v[1][:] = [keep if t is other else t for t in v[1]]


def _fragments_of_one(tracks: list[_Track], hits, pts: np.ndarray, dist: float) -> bool:
    """Whether the instances ``hits`` that one mask overlaps are pieces of a single object: no view
    saw two of them as separate masks, and each lies mostly (>= 50 %) within the mask's points."""
    views = [tracks[t].views() for t in hits]
    for a in range(len(views)):
        for b in range(a + 1, len(views)):
            if views[a] & views[b]:
                return False
    tree = cKDTree(pts)
    for t in hits:
        d, _ = tree.query(tracks[t].centres(), k=1, distance_upper_bound=dist)
        if np.isfinite(d).mean() < 0.5:
            return False
    return True


#: the largest container's footprint (m): no two pieces of one object together exceed it
MAX_CONTAINER_M, MAX_CONTAINER_WIDTH_M = 0.35, 0.25
#: how near two pieces of one object come somewhere (the segmenter's joining distance), and how level
#: a container's rim is between two of its pieces
JOIN_M = 0.015


def _inside_small(small: _Track, big: _Track, margin_m: float = 0.005, max_union_m: float = 0.16,
                  max_container_m: float = MAX_CONTAINER_M, max_piece_union_m: float = 0.11, join_m: float = JOIN_M,
                  max_container_width_m: float = MAX_CONTAINER_WIDTH_M, max_wall_fill: float = 0.62) -> bool:
    """Two pieces of one object: they come within ``join_m`` and together are no wider than
    ``max_piece_union_m``; or together they span no more than the bigger one's minimum-area
    rectangle (within 10 %) and no more than the largest container; or both are thin walls (convex
    footprint filling less than ``max_wall_fill`` of its rectangle) that touch and together fit the
    largest container (``max_container_m`` x ``max_container_width_m``); or the smaller one's centre lies
    inside the bigger one's footprint and
    together they are no wider than a small object (``max_union_m``), or no wider than the largest
    container and the centre is inside the bigger one's convex xy hull. Always both have the same
    colour name. (Noisy depth splits a cup's near and far walls
    into two instances; two real objects cannot stand with one's centre inside the other's footprint,
    and the scan sees the room before anything is put into a container.)"""
    import cv2

    c = small.centres().mean(0)
    lo, hi = np.minimum(small.lo, big.lo), np.maximum(small.hi, big.hi)
    if (hi[:2] - lo[:2]).max() > 1.5 * max_container_m:
        return False

    def colour(t) -> str:
        return colour_name(colour_scores(t.voxels()[1].clip(0, 255).astype(np.uint8)))

    if colour(small) != colour(big):  # pieces of one object have its colour
        return False
    _, (w, h), _ = cv2.minAreaRect(np.concatenate([small.centres(), big.centres()])[:, :2].astype(np.float32))
    union = max(w, h)  # the union's footprint length (rotation-free)
    # a small object's walls split apart (a cup's near and far side): closer than the segmenter's
    # joining distance somewhere, and together no wider than a mug
    touch = np.isfinite(big.near(small.centres(), join_m)).any()
    if union <= max_piece_union_m and touch:
        return True
    if union <= max_container_m:
        # inside the bigger one's footprint rectangle (the union's rectangle is the bigger one's):
        # two walls of a basket seen apart from the other two, whose corners neither piece's hull holds
        big_xy = big.centres()[:, :2].astype(np.float32)
        _, (bw, bh), _ = cv2.minAreaRect(big_xy)
        if w * h <= 1.1 * bw * bh + 1e-6:
            return True
        # walls of one container seen apart: two open, thin-walled pieces (their footprints fill
        # little of their rectangles) that touch, and together no bigger than the largest container
        if touch and min(w, h) <= max_container_width_m:
            small_xy = small.centres()[:, :2].astype(np.float32)
            if max(footprint_fill(small_xy), footprint_fill(big_xy)) < max_wall_fill:
                return True
            if _walls_around_nothing(small.centres(), big.centres(), level_m=join_m):
                return True
    if (c[:2] < big.lo[:2] - margin_m).any() or (c[:2] > big.hi[:2] + margin_m).any():
        return False
    if union <= max_union_m:
        return True
    # a container's wall seen apart from the rest of it: inside its footprint's convex hull
    if union > max_container_m:
        return False
    hull = cv2.convexHull(big.centres()[:, :2].astype(np.float32))
    return cv2.pointPolygonTest(hull, (float(c[0]), float(c[1])), False) >= 0


def _subsample(a: np.ndarray, n: int) -> np.ndarray:
    if len(a) <= n:
        return a
    return a[np.linspace(0, len(a) - 1, n).astype(np.int64)]


def fuse_views(
    views,
    segmentations: list[ViewSegmentation],
    *,
    voxel_m: float = 0.005,
    match_dist_m: float = 0.015,
    match_overlap: float = 0.3,
    fragment_overlap: float = 0.5,
    blob_overlap: float = 0.2,
    merge_overlap: float = 0.5,
    min_views: int | None = None,
    duplicate_dist_m: float = 0.015,
    duplicate_overlap: float = 0.3,
    shape_category: bool | None = None,
    geometry_weight: float = 0.75,
    max_points_per_mask: int = 4000,
    min_width_m: float = 0.02,
    max_length_m: float = 0.38,
    min_aspect: float = 0.1,
    keep_segmentations: bool = True,
    station_spread_m: float = 0.0,
) -> SceneSemantics:
    """Fuse per-view masks into global instances (module docstring). Views are taken nearest first
    (the median depth of their masks), so the close table views shape the instances before far
    overview views add to them. A mask that overlaps two instances by at least ``blob_overlap`` each
    (two objects that one view could not separate) adds no points; its pixels go to the nearest of
    them in the instance images. ``min_views`` defaults to 2 when there are at least 4 views, else
    1; ``shape_category`` defaults to the segmentations' own flag. Instances narrower than
    ``min_width_m`` or than ``min_aspect`` times their length (an edge of furniture: a chair's
    backrest above its seat, a shelf's side) or longer than ``max_length_m`` (the walls of a sink's
    basin; the basket, 30 cm, is the largest object of the catalogue) are dropped.
    ``keep_segmentations=False`` leaves the per-view masks out of the result (a 63-view scan's
    masks are ~20 MB when pickled; the instance images carry the same labels).
    ``station_spread_m``: how far apart two scan views taken from different base poses may place
    one object (see :func:`station_spread_m`; 0: the poses agree). Two confirmed instances of the
    same category and colour on the same table that no view saw as separate masks, with centres
    closer than that, are one object seen through two localisation errors, and are joined; so are
    two of one name on one table with one's centre over the other's footprint, whatever the spread
    (an object seen whole and as a piece; :func:`_join_copies`)."""
    if len(views) != len(segmentations):
        raise ValueError(f"{len(views)} views but {len(segmentations)} segmentations: pass one per view")
    if shape_category is None:
        shape_category = any(s.shape_category for s in segmentations)
    if min_views is None:
        min_views = 2 if len(views) >= 4 else 1
    tracks: list[_Track] = []
    assign: dict[tuple[int, int], object] = {}  # (view, mask) -> track, or (pixel idx, [track per pixel])
    aims: dict[str, list[np.ndarray]] = {}
    lifted_views = []
    for view, seg in zip(views, segmentations, strict=True):
        P, valid = lift_view(view)
        H, W = valid.shape
        if view.subscene and valid[H // 2, W // 2]:
            aims.setdefault(str(view.subscene), []).append(P[H // 2, W // 2].astype(np.float64))
        d = np.asarray(view.depth)
        any_mask = np.zeros((H, W), bool)
        for m in seg.masks:
            any_mask |= np.asarray(m.mask, bool)
        any_mask &= valid
        lifted_views.append((P, valid, float(np.median(d[any_mask])) if any_mask.any() else np.inf))
    order = sorted(range(len(views)), key=lambda i: lifted_views[i][2])
    for vi in order:
        seg = segmentations[vi]
        if not seg.masks:
            continue
        P, valid, _ = lifted_views[vi]
        rgb = np.asarray(views[vi].rgb).reshape(-1, 3)
        lifted = []
        for m in seg.masks:
            idx = np.flatnonzero((np.asarray(m.mask, bool) & valid).ravel())
            lifted.append((idx, P.reshape(-1, 3)[idx].astype(np.float64), rgb[idx]))
        samples = [_subsample(p, 600) for _, p, _ in lifted]
        cost = _overlaps(samples, tracks, match_dist_m)
        # instances that one mask covers and no view saw apart are pieces of one object seen in part
        for j, (_, pts, _) in enumerate(lifted):
            hits = np.flatnonzero(cost[j] >= blob_overlap) if tracks else np.zeros(0, int)
            if len(hits) >= 2 and _fragments_of_one(tracks, hits, pts, match_dist_m):
                keep_t = tracks[hits[0]]
                for t in hits[1:]:
                    _merge_into(keep_t, tracks[t], assign)
                gone = {id(tracks[t]) for t in hits[1:]}
                tracks = [t for t in tracks if id(t) not in gone]
                cost = _overlaps(samples, tracks, match_dist_m)
        matched: dict[int, int] = {}
        if tracks:
            rows, cols = linear_sum_assignment(-cost)
            for r, c in zip(rows, cols, strict=True):
                if cost[r, c] >= match_overlap:
                    matched[r] = c
        new_tracks = []
        for j, (idx, pts, col) in enumerate(lifted):
            if len(pts) < 5:
                continue
            hits = np.flatnonzero(cost[j] >= blob_overlap) if tracks else np.zeros(0, int)
            if len(hits) >= 2 and cost[j, hits].max() < 0.9:
                # one mask over two instances: split its pixels by the nearest instance, add nothing
                dist = np.stack([tracks[t].near(pts, 2 * match_dist_m) for t in hits], 1)
                best = hits[dist.argmin(1)]
                best[~np.isfinite(dist.min(1))] = -1
                assign[(vi, j)] = (idx, [tracks[t] if t >= 0 else None for t in best])
                continue
            if j in matched:
                tr = tracks[matched[j]]
            elif tracks and cost[j].max() >= fragment_overlap:  # a fragment of an object this view split
                tr = tracks[int(cost[j].argmax())]
            else:
                tr = _Track(voxel_m)
                new_tracks.append(tr)
            keep = np.linspace(0, len(pts) - 1, min(len(pts), max_points_per_mask)).astype(np.int64)
            tr.add(vi, j, pts[keep], col[keep])
            assign[(vi, j)] = tr
        tracks += new_tracks

    # merge tracks that overlap (an object first seen as two fragments, then whole)
    merged = True
    while merged:
        merged = False
        for a in range(len(tracks)):
            for b in range(a + 1, len(tracks)):
                ta, tb = tracks[a], tracks[b]
                if (ta.lo > tb.hi + match_dist_m).any() or (tb.lo > ta.hi + match_dist_m).any():
                    continue
                small, big = (ta, tb) if len(ta.centres()) <= len(tb.centres()) else (tb, ta)
                if big.overlap(small.centres(), match_dist_m * 0.7) >= merge_overlap or _inside_small(small, big):
                    _merge_into(ta, tb, assign)
                    tracks.pop(b)
                    merged = True
                    break
            if merged:
                break

    aim_pts = {k: np.median(np.array(v), 0) for k, v in aims.items()}

    def build(tr):
        inst = _build_instance(tr, views, segmentations, shape_category, geometry_weight, aim_pts)
        ok = (inst is not None and inst.extent[1] >= max(min_width_m, min_aspect * inst.extent[0])
              and inst.extent[0] <= max_length_m)
        return inst if ok else None

    built = [(inst, tr) for tr in tracks if len(tr.views()) >= min_views and (inst := build(tr)) is not None]
    built = _join_arcs(built, views, segmentations, shape_category, geometry_weight, aim_pts, assign)
    built = _join_copies(built, station_spread_m, views, segmentations, shape_category, geometry_weight,
                         aim_pts, assign)
    built = _join_floating(built, views, segmentations, shape_category, geometry_weight, aim_pts, assign)
    # seen in too few views: kept apart as tentative, unless it is a second copy of a confirmed
    # instance that one view's depth noise shifted: most of its points on it, or its centre within
    # its footprint (no two objects stand inside each other; in a basket, bowl or on a plate only
    # something of another colour)
    few = [(inst, tr) for tr in tracks if len(tr.views()) < min_views and (inst := build(tr)) is not None
           and not any(_copy_of(inst, tr, conf, big, duplicate_dist_m, duplicate_overlap)
                       for conf, big in built)]

    def by_place(it):
        return str(it[0].subscene), round(float(it[0].centre[0]), 3), round(float(it[0].centre[1]), 3)

    built.sort(key=by_place)
    few.sort(key=by_place)
    ids: dict[int, int] = {}
    instances, tentative = [], []
    for new_id, (inst, tr) in enumerate(built + few):
        inst.id = new_id
        ids[id(tr)] = new_id
        (instances if new_id < len(built) else tentative).append(inst)
    images = []
    for vi, (view, seg) in enumerate(zip(views, segmentations, strict=True)):
        img = np.full((int(view.intrinsics.height), int(view.intrinsics.width)), -1, np.int32)
        flat = img.reshape(-1)
        for j, m in enumerate(seg.masks):
            a = assign.get((vi, j))
            if isinstance(a, tuple):
                idx, trs = a
                flat[idx] = [ids.get(id(t), -1) if t is not None else -1 for t in trs]
            elif a is not None and id(a) in ids:
                img[np.asarray(m.mask, bool)] = ids[id(a)]
        images.append(img)
    subs = {k: {"centre": tuple(float(x) for x in v), "n_views": len(aims[k])} for k, v in aim_pts.items()}
    # a subscene whose views all aimed at no depth (a glass bottle, a gap between shelf boards) is
    # still one the scan covered
    for view in views:
        if view.subscene and str(view.subscene) not in subs:
            subs[str(view.subscene)] = {"centre": None, "n_views": 0}
    return SceneSemantics(instances, images, list(segmentations) if keep_segmentations else [], subs,
                          tentative=tentative)


def _copy_of(inst: ObjectInstance, tr: _Track, conf: ObjectInstance, big: _Track, dist_m: float,
             overlap: float) -> bool:
    """Whether the one-view ``inst`` (track ``tr``) is a shifted copy of the confirmed ``conf``
    (track ``big``): ``overlap`` of its points within ``dist_m`` of it, or its centre over its
    footprint, unless ``conf`` holds things (basket, bowl, plate, pot) and ``inst`` is another colour."""
    if big.overlap(tr.centres(), dist_m) >= overlap:
        return True
    holds = conf.category in HOLDING_RECEPTACLES and conf.colour != inst.colour
    return not holds and _within_footprint(inst.centre, conf, dist_m)


def _within_footprint(p, inst: ObjectInstance, margin_m: float) -> bool:
    """Whether the map point ``p`` lies over ``inst``'s footprint rectangle (its extent turned by
    its yaw) grown by ``margin_m``."""
    return within_rect(p, inst.centre, inst.extent, inst.yaw, margin_m)


# a round body whose footprint is narrower than this fraction of its fitted diameter was seen from
# one side (at most half of it: width <= 0.5 diameter, plus noise)
ARC_WIDTH = 0.6
ARC_MAX_DIAMETER = 0.24  # the catalogue's largest round body is the 22 cm plate; a wider "circle" is a box's side


#: a view aimed farther than this from an object saw it from another table: a far sighting
FAR_SIGHTING_M = 0.8
#: the share of an instance's points its near sightings must give for the shape to be theirs alone
NEAR_SHARE_MIN = 0.2


def _near_sightings(tr: _Track, views, aim_pts: dict[str, np.ndarray]) -> _Track:
    """The track of ``tr``'s near sightings (views aimed at a table within ``FAR_SIGHTING_M`` of it),
    when they give at least ``NEAR_SHARE_MIN`` of its points; else ``tr``. A view of another table sees
    an object from metres away, where a pixel spans centimetres and the base's and the hand-eye
    calibration's errors shift it by as much again: fused with the near views, its blob smeared a 5 cm
    cube to 11 x 5 x 8 cm and named it a toy (dev stack room 611, with the policy's pose errors); it
    still says which table the object stands on and that it is there."""
    c = tr.centres().mean(axis=0)
    near = [k for k, ch in enumerate(tr.chunks)
            if (s := views[ch[4]].subscene) in aim_pts and math.dist(aim_pts[s][:2], c[:2]) <= FAR_SIGHTING_M]
    if len(near) == len(tr.chunks) or not near:
        return tr
    n_all = sum(float(ch[3].sum()) for ch in tr.chunks)
    if sum(float(tr.chunks[k][3].sum()) for k in near) < NEAR_SHARE_MIN * n_all:
        return tr
    out = _Track(tr.voxel)
    out.chunks = [tr.chunks[k] for k in near]
    out.members = [tr.members[k] for k in near]
    return out


def _build_instance(
    tr: _Track, views, segs, shape_category: bool, geometry_weight: float, aim_pts: dict[str, np.ndarray]
) -> ObjectInstance | None:
    n_views = len(tr.views())
    shape_tr = _near_sightings(tr, views, aim_pts)
    cen, rgb, nview = shape_tr.voxels()
    keep = nview >= (2 if len(shape_tr.views()) >= 4 else 1)
    if keep.sum() < 10:
        keep[:] = True
    pts = cen[keep]
    cols = rgb[keep].clip(0, 255).astype(np.uint8)
    masks = [segs[v].masks[j] for v, j in shape_tr.members]
    w = np.array([max(1, m.n_pixels) * max(1e-3, m.confidence) for m in masks], float)
    # colour from the fused voxels (each surface patch once, lit or shaded as it is), mixed with the
    # masks' own scores (a backend may know better than HSV). A voxel has no orientation, so how the
    # voxels' achromatic share splits into white, grey and black and their chromatic share into hues,
    # the masks say (their pixels know which way they face: classical.colour_scores)
    vox_col = colour_scores(cols)
    mask_col = {
        c: float(sum(wi * m.colour_scores.get(c, 0.0) for wi, m in zip(w, masks, strict=True)) / w.sum())
        for c in PALETTE
    }
    for group in (ACHROMATIC, tuple(c for c in PALETTE if c not in ACHROMATIC)):
        in_masks = sum(mask_col[c] for c in group)
        if in_masks > 0:
            in_vox = sum(vox_col[c] for c in group)
            vox_col.update({c: in_vox * mask_col[c] / in_masks for c in group})
    col = {c: 0.5 * vox_col[c] + 0.5 * mask_col[c] for c in PALETTE}
    view_cat = {
        c: float(sum(wi * m.category_scores.get(c, 0.0) for wi, m in zip(w, masks, strict=True)) / w.sum())
        for c in CATEGORIES
    }
    sup = [m.support_height for m in masks if m.support_height is not None]
    support = float(np.median(sup)) if sup else None
    feat = shape_features(pts, support, cols)
    # an object seen only as depth holes: its points were drawn by the completer from the masks'
    # category template, so their shape would only repeat (or, cut off by the image, distort) it
    completed = sum(m.n_pixels for m in masks if m.meta.get("depth_hole")) >= 0.5 * sum(m.n_pixels for m in masks)
    if shape_category and not completed:
        geo, geo_kind = category_scores(feat)
        cat = normalise_scores(
            {
                c: geo[c] ** geometry_weight * max(view_cat[c], 1e-6) ** (1 - geometry_weight)
                for c in CATEGORIES
            },
            CATEGORIES,
        )
    else:
        cat = normalise_scores(view_cat, CATEGORIES)
        geo_kind = None
    category = argmax_key(cat)
    kinds = [m.kind for m in masks if m.kind and m.category == category]
    if category == "toy":
        if geo_kind and shape_category:
            kind = geo_kind
        elif kinds:
            kind = max(set(kinds), key=kinds.count)
        else:
            kind = category_scores(feat)[1]
    else:
        kind = None
    base = support if support is not None else float(np.percentile(pts[:, 2], 0.5))
    height = feat["height"]
    centre = np.array([feat["cx"], feat["cy"], base + height / 2.0])
    extent = np.array([feat["length"], feat["width"], height])
    dia = float(feat.get("diameter", 0.0))
    if 0 < dia <= ARC_MAX_DIAMETER and category in ROUND_CATEGORIES and feat["width"] < ARC_WIDTH * dia:
        # a round body seen from one side only: its points are an arc, whose rectangle is a thin
        # strip off the axis; the fitted circle gives the footprint and the centre
        centre[:2] = (feat["circle_x"], feat["circle_y"])
        extent[:2] = (max(feat["length"], dia), dia)
    # subscene: the table whose views saw it most (far sightings count a quarter)
    votes: dict[str, float] = {}
    for v in tr.views():
        s = views[v].subscene
        if not s or s == "room":
            continue
        wv = 1.0
        if s in aim_pts and math.dist(aim_pts[s][:2], centre[:2]) > FAR_SIGHTING_M:
            wv = 0.25
        votes[s] = votes.get(s, 0.0) + wv
    if votes:
        subscene = max(
            votes.items(), key=lambda kv: (kv[1], -math.dist(aim_pts.get(kv[0], centre)[:2], centre[:2]))
        )[0]
    else:
        near = sorted(aim_pts.items(), key=lambda kv: math.dist(kv[1][:2], centre[:2]))
        subscene = near[0][0] if near and math.dist(near[0][1][:2], centre[:2]) < 1.0 else "room"
    conf = float(np.clip(np.mean([m.confidence for m in masks]) * min(1.0, n_views / 3.0), 0.0, 1.0))
    return ObjectInstance(
        -1,
        category,
        colour_name(col),
        centre,
        pts,
        extent,
        subscene,
        n_views,
        {"category": cat, "colour": col, "confidence": conf, "view_category": view_cat, "shape": feat},
        kind,
        feat["yaw"],
        support,
        cols,
        sorted(tr.views()),
    )


def _walls_around_nothing(a: np.ndarray, b: np.ndarray, level_m: float, core: float = 1.0 / 3.0,
                         max_core_share: float = 0.01) -> bool:
    """Whether two touching pieces (map-frame points (N, 3), (M, 3)) are the near and far walls of
    one open container: their rims level (top heights within ``level_m``) and nothing standing in
    the middle of their union (at most ``max_core_share`` of the points above a third of the union's
    height lie in the central ``core`` x ``core`` of its minimum-area rectangle). A view that sees a
    basket's or pot's near wall and the far wall's inner face above it, but not its inside (below
    the near rim, or its floor within the support plane's inlier band), has two masks there, so
    every view that saw both saw them apart (dev tidy-up rooms 501 and 503: a basket and a pot as
    two pieces each, the rims level within 3 mm, no point in the union's middle third). Two objects
    that touch show their own bodies where they meet, in the middle of their union."""
    import cv2

    if len(a) < 5 or len(b) < 5:
        return False
    top_a, top_b = np.percentile(a[:, 2], 98), np.percentile(b[:, 2], 98)
    if abs(top_a - top_b) > level_m:
        return False
    p = np.concatenate([a, b])
    z0 = float(np.percentile(p[:, 2], 1))
    up = p[p[:, 2] > z0 + (max(top_a, top_b) - z0) / 3.0]
    centre, (w, h), ang = cv2.minAreaRect(p[:, :2].astype(np.float32))
    in_core = in_rect(up, centre, (core * w, core * h), math.radians(ang))
    return float(in_core.sum()) <= max_core_share * len(p)


def _join_pair(built, a, b, views, segs, shape_category, geometry_weight, aim_pts, assign) -> None:
    """Merge ``built[b]``'s track into ``built[a]``'s, rebuild ``a``'s instance from it (keeping the old
    one where the rebuild yields none) and drop ``b``."""
    (ia, ta), (_, tb) = built[a], built[b]
    _merge_into(ta, tb, assign)
    inst = _build_instance(ta, views, segs, shape_category, geometry_weight, aim_pts)
    built[a] = (inst if inst is not None else ia, ta)
    built.pop(b)


def _join_arcs(built, views, segs, shape_category, geometry_weight, aim_pts, assign) -> list:
    """Two round instances whose fitted circles share a centre are two sides of one body that no
    view saw whole (their points do not overlap, so the track merge kept them apart): join them.
    Two real round objects cannot stand with their axes closer than ~30 % of a diameter."""
    joined = True
    while joined:
        joined = False
        for a in range(len(built)):
            ia, _ = built[a]
            da = float(ia.scores["shape"].get("diameter", 0.0))
            if ia.category not in ROUND_CATEGORIES or not 0 < da <= ARC_MAX_DIAMETER:
                continue
            for b in range(a + 1, len(built)):
                ib, _ = built[b]
                db = float(ib.scores["shape"].get("diameter", 0.0))
                if ib.category not in ROUND_CATEGORIES or not 0 < db <= ARC_MAX_DIAMETER:
                    continue
                if math.dist(ia.centre[:2], ib.centre[:2]) > max(0.015, 0.3 * min(da, db)):
                    continue
                _join_pair(built, a, b, views, segs, shape_category, geometry_weight, aim_pts, assign)
                joined = True
                break
            if joined:
                break
    return built


def station_spread_m(sigma_m: float, sigma_deg: float, lever_m: float = 1.0, quantile: float = 0.95) -> float:
    """The distance within which two scan views from different base stations place one object, at
    ``quantile``, for a base localised with an error of ``sigma_m`` per axis and ``sigma_deg`` in yaw
    (1 sigma, independent per station) at ``lever_m`` from the base (an object on a table in reach).
    Per axis one view's error is ``s = sqrt(sigma_m^2 + (sigma_rad * lever)^2)``; the difference of
    two has ``sqrt(2) s`` per axis, and its planar length is Rayleigh distributed, whose
    ``quantile`` is ``sqrt(2) s sqrt(-2 ln(1 - quantile))``."""
    if sigma_m < 0 or sigma_deg < 0 or not 0.0 < quantile < 1.0:
        raise ValueError(f"station_spread_m(sigma_m={sigma_m}, sigma_deg={sigma_deg}, quantile={quantile}): "
                         "spreads must be >= 0 and the quantile inside (0, 1)")
    s = math.hypot(sigma_m, math.radians(sigma_deg) * lever_m)
    return math.sqrt(2.0) * s * math.sqrt(-2.0 * math.log(1.0 - quantile))


#: a piece of an object is at most this fraction of the whole's footprint (the pieces joined on dev
#: rooms 300, 324 and 328: a plate's rim 0.58, bowls' near walls 0.53 and 0.60 of the whole)
PIECE_AREA = 0.8


def _join_copies(built, spread_m, views, segs, shape_category, geometry_weight, aim_pts, assign) -> list:
    """Join confirmed instances that are one object fused twice: the same category and colour on the
    same table, and

    - the smaller one's centre over the bigger one's footprint, and the smaller one a piece of it
      (footprint at most :data:`PIECE_AREA` of the bigger one's): no two objects stand inside each
      other's footprint, so this is an object seen whole and as a piece (a bowl's near wall cut off
      by some views' depth noise, a plate's rim), whatever views saw them; two copies of one size
      are left to the next rule; or
    - centres within ``spread_m`` and no view that has a mask in both: placed twice by the scan's
      localisation errors (one view seeing two masks sees two objects; a view seeing one object as
      two fragments joins them before this).

    Copies placed twice first, then nearest pairs first; the joined instance is rebuilt from both
    tracks."""
    while True:
        best = None
        for a in range(len(built)):
            ia, ta = built[a]
            for b in range(a + 1, len(built)):
                ib, tb = built[b]
                if (ia.category, ia.colour, ia.subscene) != (ib.category, ib.colour, ib.subscene):
                    continue
                d = math.dist(ia.centre[:2], ib.centre[:2])
                (area_small_m2, small), (area_big_m2, big) = sorted(
                    ((float(i.extent[0] * i.extent[1]), i) for i in (ia, ib)), key=lambda x: x[0])
                nested = area_small_m2 <= PIECE_AREA * area_big_m2 and _within_footprint(small.centre, big, 0.0)
                placed_twice = d <= spread_m and not (ta.views() & tb.views())
                # copies placed twice first: joining a piece first gives its whole the piece's
                # views, which may then share one with the other copy
                if (nested or placed_twice) and (best is None or (not placed_twice, d) < best[0]):
                    best = ((not placed_twice, d), a, b)
        if best is None:
            return built
        _join_pair(built, best[1], best[2], views, segs, shape_category, geometry_weight, aim_pts, assign)


#: a piece whose lowest point is this far above its support floats: every view that saw it saw
#: only its top, over something in front of it (the segmenter keeps points from 3 mm above a
#: plane, and an object standing on it shows points within its ~1 cm inlier band)
FLOAT_M = 0.02


def _floating_pair(insts: list, level_m: float = JOIN_M, max_container_m: float = MAX_CONTAINER_M,
                   max_container_width_m: float = MAX_CONTAINER_WIDTH_M) -> tuple[int, int] | None:
    """A floating piece and the instance it belongs to, as indices ``(whole, piece)`` into
    ``insts``, or None. A confirmed instance whose lowest point lies more than :data:`FLOAT_M` above
    its support, in every view that saw it, is the top of something whose lower part those views
    did not see (the far wall's rim of a basket, seen over its near wall from beyond the basket: dev
    tidy-up room 503, 3.4 cm of a wall 7.7 cm above the table). Nothing stands in the air, so it
    belongs to the nearest instance of its colour on its table that stands on the support, whose
    top is level with its top (within ``level_m``), and together they are no bigger than the
    largest container."""
    import cv2

    def bottom_gap_m(inst) -> float:
        if inst.support_height is None or len(inst.points) < 5:
            return 0.0
        return float(np.percentile(inst.points[:, 2], 2) - inst.support_height)

    floats = [bottom_gap_m(i) > FLOAT_M for i in insts]
    tops_z = [float(np.percentile(i.points[:, 2], 98)) if len(i.points) else -np.inf for i in insts]
    best = None
    for b, ib in enumerate(insts):
        if not floats[b]:
            continue
        for a, ia in enumerate(insts):
            if a == b or floats[a] or (ia.colour, ia.subscene) != (ib.colour, ib.subscene):
                continue
            if abs(tops_z[a] - tops_z[b]) > level_m:
                continue
            _, (w, h), _ = cv2.minAreaRect(np.concatenate([ia.points, ib.points])[:, :2].astype(np.float32))
            if max(w, h) > max_container_m or min(w, h) > max_container_width_m:
                continue
            d = math.dist(ia.centre[:2], ib.centre[:2])
            if best is None or d < best[0]:
                best = (d, a, b)
    return None if best is None else (best[1], best[2])


def _join_floating(built, views, segs, shape_category, geometry_weight, aim_pts, assign) -> list:
    """Join every floating piece to its instance (:func:`_floating_pair`), one pair at a time."""
    while (pair := _floating_pair([inst for inst, _ in built])) is not None:
        _join_pair(built, pair[0], pair[1], views, segs, shape_category, geometry_weight, aim_pts, assign)
    return built


def build_semantics(views, segmenter=None, completer=None, base_sigma=None, **fuse_kwargs) -> SceneSemantics:
    """Segment every view (``segmenter``: a ``Segmenter``, a backend name, or None for the classical
    one), complete the depth of objects the camera did not see (``completer``: a depth completer,
    see :func:`complete_depth_holes`; None: they stay without depth and fusion drops them), register
    the scan's base stations to one another when ``base_sigma`` = (m, deg) gives the base's
    localisation accuracy (``perception.register``: the views' ``T_map_cam`` are corrected in place)
    and fuse the masks (``fuse_views``)."""
    from tamma_lerobot.perception.segmentation.factory import get_segmenter

    if segmenter is None or isinstance(segmenter, str):
        segmenter = get_segmenter(segmenter or "classical")
    segs = segmenter.segment_views(views)
    fills = complete_depth_holes(views, segs, completer) if completer is not None else []
    registration: dict = {}
    if base_sigma is not None and (base_sigma[0] > 0 or base_sigma[1] > 0):
        from tamma_lerobot.perception.register import apply_corrections, register_stations

        spread = station_spread_m(*base_sigma)
        corr, registration = register_stations(views, segs, spread, *base_sigma, fuse=fuse_views)
        registration["views_moved"] = apply_corrections(views, corr)
        registration["corrections_T"] = [[list(k), np.asarray(T).tolist()] for k, T in corr.items()]
        fuse_kwargs.setdefault("station_spread_m", spread)
    sem = fuse_views(views, segs, **fuse_kwargs)
    sem.depth_fills = fills
    sem.registration = registration
    return sem


def apply_registration(views, registration: dict) -> int:
    """Put the station corrections a :class:`SceneSemantics` recorded back into freshly loaded
    ``views`` (their camera poses as recorded); returns how many views moved."""
    from tamma_lerobot.perception.register import apply_corrections

    corr = {tuple(k): np.asarray(T, float) for k, T in (registration or {}).get("corrections_T", [])}
    return apply_corrections(views, corr) if corr else 0


#: a completed depth hole counts when the category template's silhouette matches the hole this well
HOLE_MIN_IOU = 0.6


def complete_depth_holes(views, segmentations, completer, min_iou: float = HOLE_MIN_IOU,
                         mask_kind: str = "object") -> list:
    """Fill the masks flagged ``meta["depth_hole"]`` (objects the camera returned no depth on: glass,
    polished metal) in their views' depth with ``completer`` (``depth_completion``: the shape prior
    fits the mask's category template standing on the support around it). ``mask_kind="depth_hole"``
    fits the template to the hole less the sensor's dropout band (the wrist look does); the scan's
    fusion keeps ``"object"``: with the band taken off, dev room 103's glass bottle no longer fused
    into one instance across its table's views (its narrower per-view fits did not match up; not yet
    followed), so its size stays the whole hole's, ~30 % wide. Modifies ``view.depth``
    in place, only inside those masks and only where it was missing; returns the fills
    ``(view index, flat indices, metres)``. A completion that fails, falls back to a plain hole fill,
    or whose template silhouette matches the mask with an IoU below ``min_iou`` (a mask the image
    border cuts, a hole that is not the category's shape) leaves the view as it was."""
    import logging

    fills = []
    for vi, (view, seg) in enumerate(zip(views, segmentations, strict=True)):
        for m in seg.masks:
            if not m.meta.get("depth_hole"):
                continue
            d = np.asarray(view.depth, np.float32)
            try:
                new = completer.complete(d, rgb=view.rgb, mask=m.mask, intrinsics=view.intrinsics,
                                         T_map_cam=view.T_map_cam, category=m.category, mask_kind=mask_kind)
            except Exception as err:  # noqa: BLE001 - keep the measured depth
                logging.getLogger(__name__).info("completing a %s depth hole in view %d failed: %s", m.category, vi, err)
                continue
            rep = getattr(completer, "last_report", None) or {}
            logging.getLogger(__name__).debug("depth hole %s in view %d: iou %s", m.category, vi, rep.get("iou"))
            if rep.get("fallback") or rep.get("iou", 1.0) < min_iou:
                continue  # the category's shape does not explain the hole: no invented depth
            put = m.mask & ~(d > 0) & (np.asarray(new) > 0)
            if rep.get("prior_mask") is not None:  # only where the category's surface is, not the fill around it
                put &= rep["prior_mask"]
            if not put.any():
                continue
            idx = np.flatnonzero(put.ravel())
            vals = np.asarray(new, np.float32).ravel()[idx]
            d = d.copy()
            d.ravel()[idx] = vals
            view.depth = d
            fills.append((vi, idx.astype(np.int32), vals))
    return fills


def apply_depth_fills(views, fills) -> None:
    """Write :attr:`SceneSemantics.depth_fills` back into the same views (a cached semantics)."""
    for vi, idx, vals in fills or ():
        d = np.asarray(views[vi].depth, np.float32).copy()
        d.ravel()[idx] = vals
        views[vi].depth = d
