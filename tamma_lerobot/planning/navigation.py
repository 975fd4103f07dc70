"""Navigation for the differential-drive base: occupancy grid, path search, waypoint following, base goals.

Frames and units
----------------
Every coordinate here is in metres in the ``map`` frame of ``robots/mobile_panda/geometry.py`` (z
up). A base pose is ``(x, y, yaw)`` of ``base`` in ``map``, yaw in radians about z (0 faces +x).
Grid cells are indexed ``(iy, ix)``: the row is y, the column is x, ``occupied[iy, ix]``; cell
``(0, 0)`` has its lower-left corner at ``origin_xy`` and cell ``(iy, ix)`` its centre at
``origin_xy + ((ix + 0.5), (iy + 0.5)) * resolution``.

Obstacle model
--------------
An occupied cell is an obstacle point at the cell's centre; distances (``clearance_m``) are from
cell centres to occupied cell centres. The base is a disc of ``BASE_RADIUS_M`` (margin included),
and its centre may stand on a cell iff that cell is free in ``grid.inflated(radius)``, i.e. its
centre is more than the radius from every occupied centre. Everything outside the map counts as
occupied, so no footprint leaves the map.

Search costs
------------
``plan_path`` finds the cheapest path of the 8-connected graph of the inflated grid's free cells. A
diagonal move needs both orthogonal neighbours free (no corner cutting), so a straight segment between
two path cells never touches a blocked cell, and reachability is plain 4-connectivity (a cheap no-path
test before searching). Moving from cell ``a`` to a neighbour ``b`` costs::

    step_m * (c[a] + c[b]) / 2,
    c = 1 + clearance_weight * exp(-(clearance_m - robot_radius) / clearance_scale_m)

with ``step_m`` the resolution, or resolution * sqrt(2) on a diagonal. The cost is a length in
metres that grows near obstacles, so paths keep to the middle of corridors and doorways; with
``clearance_weight=0`` it is the path length. ``keep_m`` adds ``KEEP_OUT_COST`` to ``c`` of the cells
less than ``keep_m`` beyond the radius from an obstacle: a band the path crosses only where no way
round costs less (``plan_base_path``: the localisation error's band).

The search is scipy's compiled Dijkstra (``scipy.sparse.csgraph``) over that graph as a sparse matrix
(``_grid_graph``), built once per grid content and search parameters and cached (``_search_graph``):
a replan on the same map only searches, first no farther than twice the octile distance, the whole
component only when the goal lies beyond (Dijkstra has no goal to stop at). ``_astar_reference`` is
the pure-Python A* it replaced (octile heuristic, admissible and consistent since ``c >= 1``), kept as
the slow reference that the tests and ``benchmarks/bench_navigation.py`` compare with; among paths of
equal cost the two may pick different ones. ``choose_base_goal`` needs the cost from the start to
hundreds of candidate cells at once: one Dijkstra over the same cached graph gives them all.

The graph is our own: pyastar2d charges a diagonal move the same as an orthogonal one (the target
cell's weight, no sqrt(2)), so its paths minimise a Chebyshev cost, not a length.
"""

from __future__ import annotations

import hashlib
import heapq
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from tamma_lerobot.geometry.occupancy import OccupancyGrid  # noqa: F401 (re-exported: the planner's map type)
from tamma_lerobot.geometry.transforms import wrap_angle
from tamma_lerobot.robots.mobile_panda.geometry import (
    BASE_LOCALISATION_SIGMA_M,
    BASE_MAX_ANG_RPS,
    BASE_MAX_LIN_MPS,
    BASE_RADIUS_M,
    T_BASE_ARM,
)

#: what a base path keeps beyond the footprint from obstacles wherever it can (``plan_base_path``:
#: ``plan_path(keep_m=)``, and ``simplify_path(margin_m=)`` where the grid path did): three times the
#: base's localisation error (1 sigma per axis). Twice it was not enough: on dev tidy-up room 507 the
#: base stood 6 cm off a path 5 cm beyond its footprint from a box, and touched it
PATH_MARGIN_M = 3.0 * BASE_LOCALISATION_SIGMA_M
#: the extra cost factor of a step inside ``plan_path``'s keep-out band: 10 m of detour are worth 1 m
#: less beside an obstacle (dev pour room 408: a path 1 cm beyond the footprint, as planned, touched a
#: box, and the jolt shook a carried bottle out of the fingers)
KEEP_OUT_COST = 10.0

_SQRT2 = math.sqrt(2.0)
_CORNER_TOL_M = 0.01  # how near a corner the follower gets before turning to the next segment
_ALIGN_TOL_RAD = 0.1  # a turn in place ends this near the heading of the segment ahead
_MIN_TURN_RPS = 0.2
# plan_path's first, limited search reaches this many octile distances: on random-box maps the cheapest
# cost is 1.2 of them (median), 1.4-1.7 (90th percentile), so a retry is rare (benchmarks/bench_navigation.py)
_SEARCH_LIMIT_OCTILES = 2.0
_RADIUS_EPS = 1e-6  # in cells: a cell right at the radius is inside (0.30 / 0.05 is not 6.0 in floats)


class NavigationError(RuntimeError):
    """Base of every navigation failure; the message says where, why and what to do."""


class StartInCollision(NavigationError):
    pass


class GoalInCollision(NavigationError):
    pass


class NoPathError(NavigationError):
    pass


class PathBlocked(NavigationError):
    pass


class NoReachableGoal(NavigationError):
    pass


def _xy_str(xy) -> str:
    return f"({float(xy[0]):.2f}, {float(xy[1]):.2f})"


# ---------------------------------------------------------------------------------------------------------
# occupancy grid
# ---------------------------------------------------------------------------------------------------------


def occupancy_from_points(points_map, resolution: float = 0.05, z_min: float = 0.05, z_max: float = 1.9,
                          bounds=None, min_points_per_cell: int = 1) -> OccupancyGrid:
    """Occupancy from a point cloud in the map frame (z up) by height-band binning.

    A cell is occupied iff at least ``min_points_per_cell`` points with ``z_min <= z <= z_max`` fall in
    it: the band drops the floor and the ceiling, and keeps anything the base or the arm could hit.
    ``bounds=(x_min, y_min, x_max, y_max)`` fixes the map (points outside are dropped); ``None`` takes
    the cells spanned by all points, floor included. Rows holding a NaN or inf are dropped.
    """
    pts = np.asarray(points_map, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points_map must have shape (N, 3) (x, y, z in the map frame, metres), "
                         f"got shape {pts.shape}")
    if not resolution > 0:
        raise ValueError(f"resolution must be > 0 m, got {resolution}")
    pts = pts[np.isfinite(pts).all(axis=1)]
    if bounds is None:
        if len(pts) == 0:
            raise ValueError("no finite points to size the map: pass bounds=(x_min, y_min, x_max, y_max)")
        lo = np.floor(pts[:, :2].min(axis=0) / resolution)
        hi = np.floor(pts[:, :2].max(axis=0) / resolution)
        origin = lo * resolution
        nx, ny = (hi - lo + 1).astype(int)
    else:
        x_min, y_min, x_max, y_max = (float(b) for b in bounds)
        if not (x_max > x_min and y_max > y_min):
            raise ValueError(f"bounds must be (x_min, y_min, x_max, y_max) with max > min, got {bounds}")
        origin = np.array([x_min, y_min])
        nx = max(1, math.ceil((x_max - x_min) / resolution - 1e-9))
        ny = max(1, math.ceil((y_max - y_min) / resolution - 1e-9))
    band = pts[(pts[:, 2] >= z_min) & (pts[:, 2] <= z_max)]
    ix = np.floor((band[:, 0] - origin[0]) / resolution).astype(np.int64)
    iy = np.floor((band[:, 1] - origin[1]) / resolution).astype(np.int64)
    if bounds is None:  # every point is inside by construction; clip float round-off at the top edge
        ix, iy = np.clip(ix, 0, nx - 1), np.clip(iy, 0, ny - 1)
    else:
        keep = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        ix, iy = ix[keep], iy[keep]
    counts = np.bincount(iy * nx + ix, minlength=nx * ny).reshape(ny, nx)
    return OccupancyGrid(counts >= max(1, int(min_points_per_cell)), (origin[0], origin[1]), resolution)


# ---------------------------------------------------------------------------------------------------------
# path planning
# ---------------------------------------------------------------------------------------------------------


@dataclass
class Path:
    """A base path in the map frame.

    xy: (K, 2) waypoints in metres, cell centres from the start's cell to the goal's. cells: (K, 2)
    their ``(iy, ix)``. cost: the search cost in metres (module docstring); ``simplify_path`` keeps the
    cost of the grid path it shortened.
    """

    xy: np.ndarray
    cells: np.ndarray
    cost: float

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.xy, axis=0), axis=1).sum())

    def __len__(self) -> int:
        return len(self.xy)


class _CostMap(NamedTuple):
    blocked: np.ndarray  # inflated occupancy: where the base centre may not be
    clearance: np.ndarray  # metres to the nearest occupied centre
    mult: np.ndarray  # per-cell cost factor c >= 1


def _cost_map(grid: OccupancyGrid, robot_radius: float, clearance_weight: float,
              clearance_scale_m: float, keep_m: float = 0.0) -> _CostMap:
    if clearance_weight < 0 or not clearance_scale_m > 0 or not keep_m >= 0:
        raise ValueError(f"need clearance_weight >= 0, clearance_scale_m > 0 and keep_m >= 0, got "
                         f"{clearance_weight}, {clearance_scale_m}, {keep_m}")
    clearance = grid.clearance_m()
    margin = np.maximum(clearance - robot_radius, 0.0)
    mult = 1.0 + clearance_weight * np.exp(-margin / clearance_scale_m)
    if keep_m > 0:  # the band the base keeps out of where any other way exists
        mult = mult + KEEP_OUT_COST * (margin < keep_m)
    # the same cells as grid.inflated(robot_radius) (a test checks), without a second pass over the grid
    blocked = clearance <= robot_radius + _RADIUS_EPS * grid.resolution
    return _CostMap(blocked, clearance, mult)


def _endpoint_cell(grid: OccupancyGrid, cm: _CostMap, xy, robot_radius: float, error: type) -> tuple:
    xy = np.asarray(xy, float)[:2]
    start = error is StartInCollision
    which = "start" if start else "goal"
    if xy.shape != (2,) or not np.all(np.isfinite(xy)):
        raise ValueError(f"{which} must be a finite (x, y) in metres, got {xy}")
    cell = grid.world_to_cell(xy)
    if not grid.in_bounds(cell):
        x0, y0, x1, y1 = grid.bounds
        fix = "localise the base in this map, or map where it is" if start else "choose a goal in the map"
        raise error(f"{which} {_xy_str(xy)} is outside the map x [{x0:.2f}, {x1:.2f}], "
                    f"y [{y0:.2f}, {y1:.2f}]: {fix}")
    cell = (int(cell[0]), int(cell[1]))
    # a base that stopped at the edge of the free space (its goal tolerance, its localisation) can stand
    # a little inside the inflated band: as far in as the follower's footprint check allows (the radius
    # less half a cell) it drives out to the nearest free cell instead of being refused (dev long room
    # 502: after a grasp at the shelf the base stood 0.30 m from it and could not leave)
    if start and cm.blocked[cell] and cm.clearance[cell] >= robot_radius - 0.5 * grid.resolution:
        out = _escape_cell(cm, cell, 2.0)
        if out is not None:
            return out
    if cm.blocked[cell]:
        fix = "move the base away from the obstacle, then replan" if start else "choose another goal"
        where = ("is inside an obstacle" if cm.clearance[cell] == 0 else
                 f"is {cm.clearance[cell]:.2f} m from an obstacle or the map edge")
        raise error(f"{which} {_xy_str(xy)} {where}, closer than the {robot_radius:.2f} m base radius: {fix}")
    return cell


def _escape_cell(cm: _CostMap, cell: tuple, reach_cells: float) -> tuple | None:
    """The free cell nearest ``cell`` within ``reach_cells`` (ties: the larger clearance), or None."""
    r = int(math.ceil(reach_cells))
    y0, x0 = max(cell[0] - r, 0), max(cell[1] - r, 0)
    ys, xs = np.nonzero(~cm.blocked[y0:cell[0] + r + 1, x0:cell[1] + r + 1])
    ys, xs = ys + y0, xs + x0
    d = np.hypot(ys - cell[0], xs - cell[1])
    keep = d <= reach_cells
    if not keep.any():
        return None
    ys, xs, d = ys[keep], xs[keep], d[keep]
    k = int(np.lexsort((-cm.clearance[ys, xs], d))[0])  # nearest first, then the larger clearance
    return int(ys[k]), int(xs[k])


def _grid_graph(cm: _CostMap, resolution: float) -> csr_matrix:
    """The search graph of ``plan_path`` as a sparse matrix (undirected, each edge once)."""
    ny, nx = cm.blocked.shape
    free = ~cm.blocked
    idx = np.arange(ny * nx).reshape(ny, nx)
    rows, cols, wts = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        ya, yb = slice(0, ny - dy), slice(dy, ny)
        xa, xb = (slice(0, nx - dx), slice(dx, nx)) if dx >= 0 else (slice(-dx, nx), slice(0, nx + dx))
        ok = free[ya, xa] & free[yb, xb]
        step = resolution
        if dy and dx:  # no corner cutting: both orthogonal neighbours free
            ok &= free[yb, xa] & free[ya, xb]
            step *= _SQRT2
        rows.append(idx[ya, xa][ok])
        cols.append(idx[yb, xb][ok])
        wts.append((step * 0.5 * (cm.mult[ya, xa] + cm.mult[yb, xb]))[ok])
    return csr_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(ny * nx, ny * nx))


class _SearchGraph(NamedTuple):
    cm: _CostMap
    graph: csr_matrix  # symmetric (both directions stored): a directed search needs no transpose per call
    component: np.ndarray  # (ny, nx) 4-connected component label of each free cell, 0 on blocked ones


_GRAPH_CACHE_SIZE = 4  # a few maps at once (the base's, a replanned one); an open 400 x 400 entry is ~20 MB
_graph_cache: OrderedDict[tuple, _SearchGraph] = OrderedDict()
_graph_cache_lock = threading.Lock()


def _search_graph(grid: OccupancyGrid, robot_radius: float, clearance_weight: float,
                  clearance_scale_m: float, keep_m: float = 0.0) -> _SearchGraph:
    """Cost map, search graph and components for ``grid``, cached on the occupancy's content.

    ``OccupancyGrid`` is a mutable dataclass and callers may edit ``occupied`` in place, so the key is a
    hash of the array's bytes (with its shape and the resolution), not the object's identity; hashing
    costs about 1 % of building the graph. The cached arrays are read-only, so no caller can corrupt
    another's search.
    """
    occ = np.ascontiguousarray(grid.occupied, dtype=bool)
    key = (hashlib.blake2b(occ.view(np.uint8).data, digest_size=16).digest(), occ.shape, grid.resolution,
           float(robot_radius), float(clearance_weight), float(clearance_scale_m), float(keep_m))
    with _graph_cache_lock:
        hit = _graph_cache.get(key)
        if hit is not None:
            _graph_cache.move_to_end(key)
            return hit
    cm = _cost_map(grid, robot_radius, clearance_weight, clearance_scale_m, keep_m)
    one_way = _grid_graph(cm, grid.resolution)
    component, _ = ndimage.label(~cm.blocked)  # 4-connected components == reachability without corner cuts
    for a in (*cm, component):
        a.setflags(write=False)
    entry = _SearchGraph(cm, (one_way + one_way.T).tocsr(), component)
    with _graph_cache_lock:
        _graph_cache[key] = entry
        while len(_graph_cache) > _GRAPH_CACHE_SIZE:
            _graph_cache.popitem(last=False)
    return entry


def _astar_reference(blocked: np.ndarray, mult: np.ndarray, start: tuple, goal: tuple, resolution: float):
    """Cells ``(K, 2)`` and cost of the cheapest path from ``start`` to ``goal`` ((iy, ix)), or None.

    The slow, obviously-correct reference for ``plan_path``'s search (tests and benchmarks only): A*
    with the octile heuristic, written straight from the module docstring's graph. Pure Python over flat
    lists (numpy scalar indexing would cost more than the search), on a copy padded with one blocked cell
    all round so that a neighbour index never leaves the array.
    """
    ny, nx = blocked.shape
    w = nx + 2
    free = (~np.pad(blocked, 1, constant_values=True)).ravel().tolist()
    half_c = (0.5 * np.pad(mult, 1, constant_values=1.0)).ravel().tolist()
    gy, gx = goal[0] + 1, goal[1] + 1
    yy, xx = np.divmod(np.arange((ny + 2) * w), w)
    dy, dx = np.abs(yy - gy), np.abs(xx - gx)
    h_octile = (resolution * np.maximum(dx, dy) + (_SQRT2 - 1.0) * resolution * np.minimum(dx, dy)).tolist()
    s, g = (start[0] + 1) * w + start[1] + 1, gy * w + gx
    r, rd = resolution, resolution * _SQRT2
    # (index step, length, the two orthogonal neighbours a diagonal needs free)
    moves = ((1, r, 0, 0), (-1, r, 0, 0), (w, r, 0, 0), (-w, r, 0, 0),
             (w + 1, rd, w, 1), (w - 1, rd, w, -1), (-w + 1, rd, -w, 1), (-w - 1, rd, -w, -1))
    cost = [math.inf] * len(free)
    parent = [-1] * len(free)
    closed = bytearray(len(free))
    cost[s] = 0.0
    heap = [(h_octile[s], h_octile[s], s)]  # (f, h, cell): on equal f, nearer the goal first
    push, pop = heapq.heappush, heapq.heappop
    while heap:
        u = pop(heap)[2]
        if closed[u]:
            continue
        if u == g:
            break
        closed[u] = 1
        cu, hu = cost[u], half_c[u]
        for d, step, a, b in moves:
            v = u + d
            if not free[v] or closed[v] or (a and not (free[u + a] and free[u + b])):
                continue
            cv = cu + step * (hu + half_c[v])
            if cv < cost[v]:
                cost[v], parent[v] = cv, u
                push(heap, (cv + h_octile[v], h_octile[v], v))
    if cost[g] == math.inf:
        return None
    flat = [g]
    while flat[-1] != s:
        flat.append(parent[flat[-1]])
    iy, ix = np.divmod(np.array(flat[::-1]), w)
    return np.stack([iy - 1, ix - 1], axis=1), cost[g]


def plan_path(grid: OccupancyGrid, start_xy, goal_xy, robot_radius: float = BASE_RADIUS_M,
              clearance_weight: float = 1.0, clearance_scale_m: float = 0.25, keep_m: float = 0.0) -> Path:
    """The cheapest collision-free path for a disc base from ``start_xy`` to ``goal_xy`` (map, metres).

    Both ends snap to the cells containing them. Raises ``StartInCollision`` / ``GoalInCollision`` when
    an end is outside the map or within ``robot_radius`` of an obstacle, ``NoPathError`` when obstacles
    separate them. Costs: module docstring; ``clearance_weight=0`` gives the shortest path. ``keep_m``:
    cells less than that beyond the footprint from an obstacle cost ``KEEP_OUT_COST`` more per metre,
    so the path passes there only where no way round costs less (the ends may lie in that band).
    """
    sg = _search_graph(grid, robot_radius, clearance_weight, clearance_scale_m, keep_m)
    s = _endpoint_cell(grid, sg.cm, start_xy, robot_radius, StartInCollision)
    g = _endpoint_cell(grid, sg.cm, goal_xy, robot_radius, GoalInCollision)
    nx = grid.shape[1]
    s_flat, g_flat = s[0] * nx + s[1], g[0] * nx + g[1]
    if sg.component[s] != sg.component[g]:
        raise NoPathError(f"no collision-free path for a {robot_radius:.2f} m base from "
                          f"{_xy_str(start_xy)} to {_xy_str(goal_xy)}: obstacles separate them; choose "
                          f"another goal, or clear the passage and update the map")
    # scipy's Dijkstra cannot stop at the goal: unlimited, it settles the whole component. The cost is at
    # least the octile distance (c >= 1), so a search limited to a multiple of it settles only the cells
    # that near the start, and its costs up to the limit are exact (every cell on such a path is nearer);
    # when the goal lies beyond, search again without the limit
    dy, dx = abs(g[0] - s[0]), abs(g[1] - s[1])
    octile_m = grid.resolution * (max(dy, dx) + (_SQRT2 - 1.0) * min(dy, dx))
    for limit in (_SEARCH_LIMIT_OCTILES * octile_m, math.inf):
        dist, pred = dijkstra(sg.graph, directed=True, indices=s_flat, return_predecessors=True, limit=limit)
        cost = float(dist[g_flat])
        if math.isfinite(cost):
            break
    flat = [g_flat]
    while flat[-1] != s_flat:
        flat.append(int(pred[flat[-1]]))
    cells = np.stack(np.divmod(np.array(flat[::-1], np.int64), nx), axis=1)
    return Path(grid.cell_to_world(cells), cells, cost)


def plan_base_path(grid: OccupancyGrid, start_xy, goal_xy, robot_radius: float = BASE_RADIUS_M) -> Path:
    """The path a localised base drives: ``plan_path`` keeping out of a band of :data:`PATH_MARGIN_M`
    plus half a cell beyond the footprint where it can (an occupied cell is an obstacle at its centre,
    and the obstacle's face may be half a cell nearer), simplified with the same margin
    (``simplify_path``). The runner and the simulated base's own navigation both drive it."""
    keep = PATH_MARGIN_M + 0.5 * grid.resolution
    path = plan_path(grid, start_xy, goal_xy, robot_radius, keep_m=keep)
    return simplify_path(path, grid, robot_radius, margin_m=keep)


def _segment_cells(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Every cell the segment between cell centres ``a`` and ``b`` ((iy, ix)) touches, corners included."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    ts = [np.array([0.0, 1.0])]
    for k in range(2):  # parameters where the segment crosses a cell boundary (half-integers)
        if d[k] != 0:
            lo, hi = sorted((a[k], b[k]))
            ts.append((np.arange(lo + 0.5, hi, 1.0) - a[k]) / d[k])
    t = np.unique(np.concatenate(ts))
    mids = a + ((t[:-1] + t[1:]) / 2)[:, None] * d
    # at a crossing, the cells on both sides of it, and all four at a corner
    e = 1e-6
    corners = (a + t[:, None] * d)[:, None, :] + np.array([[e, e], [e, -e], [-e, e], [-e, -e]])
    return np.floor(np.concatenate([mids, corners.reshape(-1, 2)]) + 0.5).astype(np.int64)


def _segment_clear(cm: _CostMap, a: np.ndarray, b: np.ndarray) -> bool:
    """True iff the segment between cell centres ``a`` and ``b`` touches only free cells of the inflated grid.

    Touched cells include those met only at a corner, so a single diagonal move passes exactly when A*
    allows it. The segment's points are then no nearer an obstacle than about the radius: a few mm
    nearer at worst, where a touched centre lies just beyond the radius and the line passes just inside.
    """
    cells = _segment_cells(a, b)
    return not cm.blocked[cells[:, 0], cells[:, 1]].any()


def simplify_path(path: Path, grid: OccupancyGrid, robot_radius: float = BASE_RADIUS_M,
                  margin_m: float = 0.0) -> Path:
    """Line-of-sight shortcutting: from each kept waypoint, skip ahead to a far path cell whose straight
    line from it touches no blocked cell of the inflated grid. Fewer, longer segments for
    ``WaypointFollower``. ``margin_m``: a shortcut also keeps ``margin_m`` beyond the radius from
    every obstacle, or, where the grid path itself passes nearer, the clearance the grid path had at
    its cell nearest each of the shortcut's cells (with 0 the shortcuts hug the inflated obstacles
    that the clearance cost kept the grid path away from, and a base that drifts by its localisation error touches them: dev pour
    room 408, a box touched while carrying)."""
    if margin_m < 0:
        raise ValueError(f"simplify_path(margin_m={margin_m}): the margin must be >= 0")
    cells = np.asarray(path.cells)
    if len(cells) <= 2:
        return Path(np.array(path.xy, float), cells.copy(), path.cost)
    cm = _cost_map(grid, robot_radius, 0.0, 1.0)
    on_path = cm.clearance[cells[:, 0], cells[:, 1]]
    want = robot_radius + margin_m

    def clear(i: int, j: int) -> bool:
        if not _segment_clear(cm, cells[i], cells[j]):
            return False
        if margin_m == 0:
            return True
        # each cell of the shortcut keeps the margin, or what the grid path had nearest it: the low
        # clearance where the path leaves a table does not license passing a box 2 m on that near
        # (dev tidy-up room 507: the grid path ran 0.75 m from a box, its shortcut 0.35 m)
        seg = _segment_cells(cells[i], cells[j])
        span = cells[i : j + 1].astype(float)
        d2 = ((seg[:, None, :].astype(float) - span[None]) ** 2).sum(-1)
        need = np.minimum(want, on_path[i : j + 1][np.argmin(d2, axis=1)])
        return bool((cm.clearance[seg[:, 0], seg[:, 1]] >= need - 1e-9).all())

    last = len(cells) - 1
    keep, i = [0], 0
    while i < last:
        # gallop then bisect for a far visible cell: O(log K) segment checks per kept waypoint. Visibility
        # along a path is not monotone, so this finds a far clear shortcut, not always the farthest.
        ok, step = i + 1, 1  # the next cell is always reachable: the search made that move
        while ok + step <= last and clear(i, ok + step):
            ok += step
            step *= 2
        bad = ok + step
        if bad > last:
            bad = last + 1 if clear(i, last) else last
            ok = last if bad > last else ok
        while bad - ok > 1:
            mid = (ok + bad) // 2
            ok, bad = (mid, bad) if clear(i, mid) else (ok, mid)
        keep.append(ok)
        i = ok
    kept = cells[keep]
    return Path(grid.cell_to_world(kept), kept, path.cost)


# ---------------------------------------------------------------------------------------------------------
# following
# ---------------------------------------------------------------------------------------------------------


def _occupied_centres_near(grid: OccupancyGrid, pts: np.ndarray, radius_m: float) -> np.ndarray:
    """(M, 2) centres of the occupied cells (outside-the-map cells included) in the box around ``pts``
    grown by ``radius_m``."""
    n = math.ceil(radius_m / grid.resolution) + 1
    cells = grid.world_to_cell(pts)
    lo, hi = cells.min(axis=0) - n, cells.max(axis=0) + n
    iy, ix = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
    window = np.stack([iy, ix], axis=-1)
    return grid.cell_to_world(window[grid.is_occupied(window)])


def footprint_hit(grid: OccupancyGrid, pts_xy, radius_m: float = BASE_RADIUS_M):
    """First of the base positions ``pts_xy`` ((N, 2)) whose disc of ``radius_m`` holds an occupied
    centre, as ``(index, obstacle_xy)``, or None when all are free."""
    pts = np.atleast_2d(np.asarray(pts_xy, float))
    occ = _occupied_centres_near(grid, pts, radius_m)
    if len(occ) == 0:
        return None
    dist = np.linalg.norm(pts[:, None, :] - occ[None, :, :], axis=-1)
    hit = (dist < radius_m).any(axis=1)
    if not hit.any():
        return None
    i = int(np.argmax(hit))
    return i, occ[int(np.argmin(dist[i]))]


class BaseCommand(NamedTuple):
    """Body-frame command for the differential drive: forward speed and yaw rate."""

    v_mps: float
    w_rps: float
    done: bool


class WaypointFollower:
    """Drives a differential base along a ``Path``: turn in place, then drive with heading correction.

    Each ``step(pose)`` aims at a point ``lookahead_m`` ahead of the base's projection on the current
    segment (pure pursuit on the polyline, so cross-track error decays), and yaws at ``heading_gain``
    times the heading error. When that error exceeds ``turn_in_place_rad`` the base turns on the spot
    until aligned (0.1 rad), so no segment starts at an angle; otherwise it drives at up to
    ``max_lin_mps``, slower the larger the heading error, and slowing linearly within ``slow_radius_m``
    of the next stop (the goal, or a corner sharper than ``turn_in_place_rad``, which it reaches to
    1 cm) so it does not overshoot. At the goal (within ``pos_tol_m``) it turns to ``goal_yaw`` if given
    (within ``yaw_tol_rad``), then reports ``done``. Speeds never exceed the base's caps
    (``geometry.BASE_MAX_LIN_MPS``, ``BASE_MAX_ANG_RPS``). Call it at 10 Hz or faster: turns in place
    run at 0.2 rad/s or more, and a slower loop would overshoot the yaw tolerance.

    Before returning a command it checks the disc footprint at the base and at the poses it is about to
    pass (the path over the next ``max_lin_mps * horizon_s`` metres, what it could cover at full speed)
    against the *non-inflated* grid, the latest one passed to ``step``, and raises ``PathBlocked``
    rather than drive into an obstacle. The path, not the arc of the current (v, w) held for the
    horizon, is the prediction: the heading correction is transient, and holding it for 0.5 s swings
    the arc 0.1 m off a path that hugs a doorway. The check uses the radius less half a cell: the slack
    absorbs the map's own quantisation and the follower's tracking error, not a new obstacle. A base
    that already stands nearer than that to an obstacle may drive as long as no pose ahead is nearer
    than it is now.
    """

    def __init__(self, path: Path, grid: OccupancyGrid, goal_yaw: float | None = None, *,
                 robot_radius: float = BASE_RADIUS_M, pos_tol_m: float = 0.05, yaw_tol_rad: float = 0.05,
                 max_lin_mps: float = BASE_MAX_LIN_MPS, max_ang_rps: float = BASE_MAX_ANG_RPS,
                 turn_in_place_rad: float = 0.35, heading_gain: float = 2.5, lookahead_m: float = 0.3,
                 slow_radius_m: float = 0.6, min_lin_mps: float = 0.05, horizon_s: float = 0.5):
        if not 0 < max_lin_mps <= BASE_MAX_LIN_MPS or not 0 < max_ang_rps <= BASE_MAX_ANG_RPS:
            raise ValueError(f"speed caps must be in (0, {BASE_MAX_LIN_MPS}] m/s and (0, {BASE_MAX_ANG_RPS}] "
                             f"rad/s (the base's limits), got {max_lin_mps}, {max_ang_rps}")
        self.xy = np.asarray(path.xy, float)
        if self.xy.ndim != 2 or self.xy.shape[1] != 2 or len(self.xy) == 0:
            raise ValueError(f"path.xy must be (K, 2) with K >= 1, got shape {self.xy.shape}")
        self.grid = grid
        self.goal_yaw = None if goal_yaw is None else float(goal_yaw)
        self.robot_radius, self.pos_tol, self.yaw_tol = robot_radius, pos_tol_m, yaw_tol_rad
        self.max_lin, self.max_ang, self.min_lin = max_lin_mps, max_ang_rps, min(min_lin_mps, max_lin_mps)
        self.turn_in_place, self.gain = turn_in_place_rad, heading_gain
        self.lookahead, self.slow_radius, self.horizon = lookahead_m, slow_radius_m, horizon_s
        seg = np.diff(self.xy, axis=0)
        self._seg_len = np.linalg.norm(seg, axis=1)
        heading = np.arctan2(seg[:, 1], seg[:, 0])
        # turn at waypoint k (between segment k-1 and k); the goal always stops
        self._stop_at = np.ones(len(self.xy), bool)
        if len(heading) > 1:
            turn = np.abs((np.diff(heading) + np.pi) % (2 * np.pi) - np.pi)
            self._stop_at[1:-1] = turn > turn_in_place_rad
        self._k = min(1, len(self.xy) - 1)  # the waypoint being driven to
        self._at_goal = False
        self._turning = False
        self.done = False

    def _advance(self, p: np.ndarray) -> None:
        last = len(self.xy) - 1
        while self._k < last:
            a, b = self.xy[self._k - 1], self.xy[self._k]
            dist = float(np.linalg.norm(b - p))
            ab = b - a
            passed = (p - a) @ ab >= ab @ ab and dist <= self.lookahead
            # switch at a stop only once there (or past it): switching early would start the next
            # segment off its line, and the base would cut the corner
            if dist > (_CORNER_TOL_M if self._stop_at[self._k] else self.pos_tol) and not passed:
                break
            self._k += 1
        if self._k == last and np.linalg.norm(self.xy[last] - p) <= self.pos_tol:
            self._at_goal = True

    def _aim_point(self, p: np.ndarray) -> np.ndarray:
        b = self.xy[self._k]
        if self._k == 0:
            return b
        a = b - self.xy[self._k - 1]
        t = float(np.clip((p - self.xy[self._k - 1]) @ a / max(a @ a, 1e-12), 0.0, 1.0))
        q = self.xy[self._k - 1] + t * a
        left = float(np.linalg.norm(b - q))
        return b if left <= self.lookahead else q + a / max(float(np.linalg.norm(a)), 1e-12) * self.lookahead

    def _stop_distance(self, p: np.ndarray) -> float:
        d, k = float(np.linalg.norm(self.xy[self._k] - p)), self._k
        while not self._stop_at[k]:
            d += float(self._seg_len[k])
            k += 1
        return d

    def _turn(self, err: float, in_place: bool = False) -> float:
        w = float(np.clip(self.gain * err, -self.max_ang, self.max_ang))
        # in place, a proportional turn would crawl through the last few degrees
        return math.copysign(max(abs(w), min(_MIN_TURN_RPS, self.max_ang)), err) if in_place else w

    def step(self, pose, grid: OccupancyGrid | None = None) -> BaseCommand:
        """The command for the base at ``pose`` = (x, y, yaw) in map; ``grid`` replaces the map checked for
        collisions (pass the latest one). Raises ``PathBlocked`` instead of driving into an obstacle."""
        x, y, yaw = (float(v) for v in pose)
        if grid is not None:
            self.grid = grid
        if self.done:
            return BaseCommand(0.0, 0.0, True)
        p = np.array([x, y])
        if not self._at_goal:
            self._advance(p)
        v = w = 0.0
        if self._at_goal:
            err = 0.0 if self.goal_yaw is None else wrap_angle(self.goal_yaw - yaw)
            if abs(err) <= self.yaw_tol:
                self.done = True
                return BaseCommand(0.0, 0.0, True)
            w = self._turn(err, in_place=True)
        else:
            aim = self._aim_point(p)
            err = wrap_angle(math.atan2(aim[1] - y, aim[0] - x) - yaw)
            # hysteresis: once turning in place, turn until aligned, so that no segment starts at an angle
            self._turning = abs(err) > (_ALIGN_TOL_RAD if self._turning else self.turn_in_place)
            w = self._turn(err, in_place=self._turning)
            if not self._turning:
                # slow near the next stop, and while the heading is off: driving fast at an angle is
                # what carries the base off the path
                v = self.max_lin * min(1.0, self._stop_distance(p) / self.slow_radius)
                v = max(v * (1.0 - abs(err) / self.turn_in_place), self.min_lin)
        self._check_ahead(p)
        return BaseCommand(v, w, False)

    def _check_ahead(self, p: np.ndarray) -> None:
        """Footprint check at the base and along the next ``max_lin * horizon_s`` metres of the path."""
        k = self._k
        a = self.xy[k - 1] if k > 0 else self.xy[k]
        ab = self.xy[k] - a
        q = a + float(np.clip((p - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)) * ab
        ahead = np.concatenate([[p, q], self.xy[k:]])
        along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ahead, axis=0), axis=1))])
        span = min(float(along[-1]), float(np.linalg.norm(q - p)) + self.max_lin * self.horizon)
        s = np.append(np.arange(0.0, span, 0.5 * self.grid.resolution), span)
        pts = np.stack([np.interp(s, along, ahead[:, 0]), np.interp(s, along, ahead[:, 1])], axis=1)
        r = self.robot_radius - 0.5 * self.grid.resolution
        # a base that already stands nearer than that (its stop tolerance, its localisation's update: dev
        # stack room 613, believed 0.27 m from a table after a grasp) may drive on as long as it gets no
        # nearer: stopping there would strand it, and its plan leads out
        occ = _occupied_centres_near(self.grid, p[None], r)
        if len(occ):
            r = min(r, float(np.linalg.norm(occ - p, axis=1).min()) - 1e-6)
        hit = footprint_hit(self.grid, pts, r)
        if hit is not None:
            i, obstacle = hit
            raise PathBlocked(f"obstacle at {_xy_str(obstacle)} is inside the {self.robot_radius:.2f} m base "
                              f"footprint at {_xy_str(pts[i])}, {s[i]:.2f} m along the path from the base at "
                              f"{_xy_str(p)}: stop the base and replan with plan_path on the updated map")


# ---------------------------------------------------------------------------------------------------------
# where to park the base for the arm
# ---------------------------------------------------------------------------------------------------------


def choose_base_goal(grid: OccupancyGrid, target_xyz, start_pose, reach_m: float = 0.75,
                     standoff_m: tuple[float, float] = (0.35, 1.0), facing: str | float = "target",
                     robot_radius: float = BASE_RADIUS_M, clearance_weight: float = 1.0,
                     clearance_scale_m: float = 0.25) -> tuple[float, float, float]:
    """A base pose ``(x, y, yaw)`` from which the Panda can reach ``target_xyz`` (map, metres).

    Candidates are every cell centre ``standoff_m`` (min, max) from the target horizontally. The yaw
    points from the base at the target (``facing="target"``: the table is in front), or is the given
    map yaw. A candidate qualifies when its footprint is collision-free (free in the inflated grid),
    the target lies within ``reach_m`` of the arm mount (``T_BASE_ARM``: sphere of reach, so the
    horizontal reach shrinks with the height difference), and ``plan_path`` can reach it from
    ``start_pose``; the cheapest path wins, ties to the larger clearance. Raises ``NoReachableGoal``
    saying which test removed the candidates, ``StartInCollision`` for a start in an obstacle.
    """
    target = np.asarray(target_xyz, float)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise ValueError(f"target_xyz must be a finite (x, y, z) in metres, got {target_xyz}")
    lo_m, hi_m = (float(v) for v in standoff_m)
    if not 0 <= lo_m < hi_m:
        raise ValueError(f"standoff_m must be (min, max) with 0 <= min < max, got {standoff_m}")
    where = f"target ({target[0]:.2f}, {target[1]:.2f}, {target[2]:.2f})"
    mount_z = float(T_BASE_ARM[2, 3])
    dz = target[2] - mount_z
    if abs(dz) >= reach_m:
        raise NoReachableGoal(f"no base pose reaches {where}: it is {dz:+.2f} m from the arm mount height "
                              f"{mount_z:.2f} m, beyond reach_m={reach_m:.2f}; choose a target nearer that "
                              f"height")
    reach_xy = math.sqrt(reach_m ** 2 - dz ** 2)

    # candidate cells: centres in the standoff ring around the target
    n = math.ceil(hi_m / grid.resolution) + 1
    c0 = grid.world_to_cell(target[:2])
    iy, ix = np.meshgrid(np.arange(c0[0] - n, c0[0] + n + 1), np.arange(c0[1] - n, c0[1] + n + 1),
                         indexing="ij")
    cells = np.stack([iy.ravel(), ix.ravel()], axis=1)
    xy = grid.cell_to_world(cells)
    dist = np.linalg.norm(xy - target[:2], axis=1)
    ring = (dist >= lo_m) & (dist <= hi_m) & grid.in_bounds(cells)
    cells, xy = cells[ring], xy[ring]
    if len(cells) == 0:
        raise NoReachableGoal(f"no base pose reaches {where}: no map cell lies {lo_m:.2f}-{hi_m:.2f} m "
                              f"from it; is the target inside the map?")
    if facing == "target":
        yaw = np.arctan2(target[1] - xy[:, 1], target[0] - xy[:, 0])
    elif isinstance(facing, str):
        raise ValueError(f"facing must be 'target' or a yaw in radians, got {facing!r}")
    else:
        yaw = np.full(len(xy), float(facing))
    mx, my = T_BASE_ARM[0, 3], T_BASE_ARM[1, 3]
    mount = xy + np.stack([np.cos(yaw) * mx - np.sin(yaw) * my, np.sin(yaw) * mx + np.cos(yaw) * my], axis=1)
    in_reach = np.linalg.norm(target[:2] - mount, axis=1) <= reach_xy

    sg = _search_graph(grid, robot_radius, clearance_weight, clearance_scale_m)
    cm = sg.cm
    s = _endpoint_cell(grid, cm, np.asarray(start_pose, float)[:2], robot_radius, StartInCollision)
    free = ~cm.blocked[cells[:, 0], cells[:, 1]]
    nx = grid.shape[1]
    cost = np.full(len(cells), np.inf)
    if (free & in_reach).any():
        to_all = dijkstra(sg.graph, directed=True, indices=s[0] * nx + s[1])
        cost = to_all[cells[:, 0] * nx + cells[:, 1]]
    ok = free & in_reach & np.isfinite(cost)
    if not ok.any():
        if not free.any():
            why = "every pose in range puts the base in collision"
        elif not (free & in_reach).any():
            why = "no collision-free pose is within the arm's reach"
        else:
            why = "the collision-free poses within reach have no path from the start"
        raise NoReachableGoal(
            f"no base pose reaches {where}: {why} ({len(cells)} candidates {lo_m:.2f}-{hi_m:.2f} m away: "
            f"{int((~free).sum())} in collision, {int((free & ~in_reach).sum())} out of the {reach_m:.2f} m "
            f"reach, {int((free & in_reach & ~np.isfinite(cost)).sum())} without a path from "
            f"{_xy_str(start_pose)}); choose a target next to free, reachable floor or clear the way")
    i_ok = np.flatnonzero(ok)
    clearance = cm.clearance[cells[i_ok, 0], cells[i_ok, 1]]
    best = i_ok[np.lexsort((-clearance, np.round(cost[i_ok], 9)))[0]]
    return float(xy[best, 0]), float(xy[best, 1]), float(yaw[best])
