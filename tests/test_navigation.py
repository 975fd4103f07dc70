"""Navigation: occupancy binning, inflation/clearance, search optimality (scipy's Dijkstra against a reference
graph and against the reference A*), the graph cache, shortcutting, the waypoint follower in a unicycle
simulation, and base goal choice for the Panda. No simulator: grids are built by hand or from
synthetic point clouds, and every reference (Dijkstra graph, clearance, reach) is computed here independently.
"""

import itertools
import math

import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from tamma_lerobot.planning import navigation
from tamma_lerobot.planning.navigation import (
    GoalInCollision,
    NavigationError,
    NoPathError,
    NoReachableGoal,
    OccupancyGrid,
    Path,
    PathBlocked,
    StartInCollision,
    WaypointFollower,
    choose_base_goal,
    occupancy_from_points,
    plan_base_path,
    plan_path,
    simplify_path,
)
from tamma_lerobot.robots.mobile_panda.geometry import (
    BASE_MAX_ANG_RPS,
    BASE_MAX_LIN_MPS,
    BASE_RADIUS_M,
    T_map_arm,
)

R = BASE_RADIUS_M


def _grid(nx, ny, res=0.05, boxes=()):
    """Grid of nx x ny cells at the map origin; ``boxes`` are (x0, y0, x1, y1) in metres, occupied where the
    cell centre lies inside."""
    g = OccupancyGrid(np.zeros((ny, nx), bool), (0.0, 0.0), res)
    cells = np.stack(np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij"), -1)
    cx, cy = g.cell_to_world(cells).transpose(2, 0, 1)
    for x0, y0, x1, y1 in boxes:
        g.occupied |= (cx >= x0) & (cx <= x1) & (cy >= y0) & (cy <= y1)
    return g


def _obstacle_distance(grid, xy):
    """Reference: distance from map points to the nearest occupied centre or the map's edge."""
    xy = np.atleast_2d(xy)
    occ = grid.cell_to_world(np.argwhere(grid.occupied))
    d = np.linalg.norm(xy[:, None] - occ[None], axis=-1).min(axis=1) if len(occ) else np.full(len(xy), np.inf)
    x0, y0, x1, y1 = grid.bounds
    edge = np.min([xy[:, 0] - x0, x1 - xy[:, 0], xy[:, 1] - y0, y1 - xy[:, 1]], axis=0) + grid.resolution / 2
    return np.minimum(d, edge)


def _reference_graph(grid, robot_radius, weight, scale):
    """The search graph written the slow, obvious way from the module docstring's definition."""
    blocked = grid.inflated(robot_radius).occupied
    clear = grid.clearance_m()
    ny, nx = grid.shape
    rows, cols, wts = [], [], []
    for iy in range(ny):
        for ix in range(nx):
            if blocked[iy, ix]:
                continue
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    jy, jx = iy + dy, ix + dx
                    if (dy, dx) == (0, 0) or not (0 <= jy < ny and 0 <= jx < nx) or blocked[jy, jx]:
                        continue
                    if dy and dx and (blocked[iy + dy, ix] or blocked[iy, ix + dx]):
                        continue
                    c = [1 + weight * math.exp(-(clear[cell] - robot_radius) / scale)
                         for cell in ((iy, ix), (jy, jx))]
                    rows.append(iy * nx + ix)
                    cols.append(jy * nx + jx)
                    wts.append(grid.resolution * math.hypot(dy, dx) * (c[0] + c[1]) / 2)
    return csr_matrix((wts, (rows, cols)), shape=(ny * nx, ny * nx))


def _distance_to_polyline(pts, xy):
    a, b = xy[:-1], xy[1:]
    ab = b - a
    t = np.einsum("psk,sk->ps", pts[:, None] - a[None], ab) / np.maximum((ab * ab).sum(1), 1e-12)
    t = np.clip(t, 0, 1)
    return np.linalg.norm(a[None] + t[..., None] * ab[None] - pts[:, None], axis=-1).min(axis=1)


def _dense_samples(xy, step_m=0.005):
    pts = [np.linspace(a, b, max(2, int(np.linalg.norm(b - a) / step_m) + 2))
           for a, b in itertools.pairwise(xy)]
    return np.concatenate(pts)


def test_inflation_and_clearance_match_brute_force():
    rng = np.random.default_rng(0)
    g = OccupancyGrid(rng.random((30, 40)) < 0.04, (-1.0, 2.0), 0.1)
    centres = g.cell_to_world(np.argwhere(np.ones(g.shape, bool)))
    ref = _obstacle_distance(g, centres).reshape(g.shape)
    np.testing.assert_allclose(g.clearance_m(), ref, atol=1e-9)
    for r in (0.05, 0.1, 0.25, 0.3, 0.37):
        np.testing.assert_array_equal(g.inflated(r).occupied, ref <= r + 1e-9)
    assert g.inflated(0.3).occupied[0].all()  # the map edge inflates like a wall


def test_occupancy_from_box_point_cloud():
    rng = np.random.default_rng(1)
    floor = np.c_[rng.uniform(0, 4, (20000, 2)), rng.normal(0, 0.01, 20000)]
    ceiling = np.c_[rng.uniform(0, 4, (5000, 2)), np.full(5000, 2.5)]
    box = rng.uniform([1.5, 1.0, 0.0], [2.0, 1.6, 0.8], (20000, 3))  # edges on cell boundaries
    nan = np.full((10, 3), np.nan)
    pts = np.concatenate([floor, ceiling, box, nan])
    g = occupancy_from_points(pts, resolution=0.05, bounds=(0.0, 0.0, 4.0, 3.0))
    assert g.shape == (60, 80) and g.origin_xy == (0.0, 0.0)
    expected = _grid(80, 60, boxes=[(1.5, 1.0, 2.0, 1.6)]).occupied
    np.testing.assert_array_equal(g.occupied, expected)  # the box's cells, never floor or ceiling
    # automatic bounds cover every point; the box lands in the same cells
    auto = occupancy_from_points(pts)
    cells = auto.world_to_cell(box[box[:, 2] > 0.05, :2])
    assert auto.in_bounds(cells).all() and auto.occupied[cells[:, 0], cells[:, 1]].all()
    assert auto.occupied.sum() == expected.sum()
    # a lone point in the band occupies its cell unless min_points_per_cell asks for more
    stray = np.concatenate([pts, [[3.0, 2.5, 1.0]]])
    assert occupancy_from_points(stray, bounds=(0, 0, 4, 3)).occupied[50, 60]
    assert not occupancy_from_points(stray, bounds=(0, 0, 4, 3), min_points_per_cell=3).occupied[50, 60]
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        occupancy_from_points(np.zeros((5, 2)))


@pytest.mark.parametrize("seed", range(2))
@pytest.mark.parametrize("robot_radius", [0.05, 0.1])
@pytest.mark.parametrize("weight", [0.0, 1.5])
def test_plan_path_is_optimal_against_dijkstra(seed, robot_radius, weight):
    rng = np.random.default_rng(seed)
    g = OccupancyGrid(rng.random((20, 26)) < rng.uniform(0.03, 0.1), (0.0, 0.0), 0.1)
    scale = 0.3
    graph = _reference_graph(g, robot_radius, weight, scale)
    free = np.argwhere(~g.inflated(robot_radius).occupied)
    nx = g.shape[1]
    found = 0
    for _ in range(5):
        s, t = free[rng.choice(len(free), 2, replace=False)]
        ref = dijkstra(graph, indices=s[0] * nx + s[1])[t[0] * nx + t[1]]
        start, goal = g.cell_to_world(s), g.cell_to_world(t)
        if not np.isfinite(ref):
            with pytest.raises(NoPathError):
                plan_path(g, start, goal, robot_radius, weight, scale)
            continue
        path = plan_path(g, start, goal, robot_radius, weight, scale)
        assert path.cost == pytest.approx(ref, rel=1e-9)
        # the path is a walk of the reference graph whose edges add up to its cost
        idx = path.cells[:, 0] * nx + path.cells[:, 1]
        assert (path.cells[0] == s).all() and (path.cells[-1] == t).all()
        assert sum(graph[a, b] for a, b in itertools.pairwise(idx)) == pytest.approx(path.cost, rel=1e-9)
        assert all(graph[a, b] > 0 for a, b in itertools.pairwise(idx))
        found += 1
    assert found >= 2  # the grids leave enough paths to compare


@pytest.mark.parametrize("seed", range(4))
def test_plan_path_costs_equal_the_reference_astar(seed):
    # random obstacles plus a wall with one door that a seed may close: connected and split maps
    rng = np.random.default_rng(100 + seed)
    ny, nx = rng.integers(20, 40, 2)
    res = float(rng.choice([0.05, 0.1]))
    occ = rng.random((ny, nx)) < rng.uniform(0.02, 0.08)
    wall = int(nx // 2)
    occ[:, wall] = True
    if seed % 2 == 0:
        occ[ny // 2 - 3:ny // 2 + 3, wall] = False
    g = OccupancyGrid(occ, (-1.0, 0.5), res)
    robot_radius, weight, scale = float(rng.choice([0.05, 0.1])), float(rng.uniform(0, 3)), 0.3
    cm = navigation._cost_map(g, robot_radius, weight, scale)
    free = np.argwhere(~cm.blocked)
    outcomes = set()
    for _ in range(8):
        s, t = free[rng.choice(len(free), 2, replace=False)]
        ref = navigation._astar_reference(cm.blocked, cm.mult, tuple(s), tuple(t), res)
        start, goal = g.cell_to_world(s), g.cell_to_world(t)
        if ref is None:
            with pytest.raises(NoPathError, match=r"obstacles separate them"):
                plan_path(g, start, goal, robot_radius, weight, scale)
            outcomes.add("none")
            continue
        path = plan_path(g, start, goal, robot_radius, weight, scale)
        assert path.cost == pytest.approx(ref[1], rel=1e-9)
        assert (path.cells[0] == s).all() and (path.cells[-1] == t).all()
        steps = np.abs(np.diff(path.cells, axis=0))
        assert steps.max() == 1 and not cm.blocked[path.cells[:, 0], path.cells[:, 1]].any()
        outcomes.add("path")
    expected = {"path", "none"} if seed % 2 else {"path"}
    assert expected <= outcomes  # the split maps exercised the no-path branch too


def test_long_detours_and_zero_length_paths():
    # start and goal 0.4 m apart across a wall: the detour round its end is far beyond the first, limited
    # search (a multiple of the straight-line distance), so the unlimited one must find it
    g = _grid(60, 60, res=0.1, boxes=[(2.9, 0.0, 3.1, 5.4)])
    start, goal = (2.75, 1.05), (3.25, 1.05)
    cm = navigation._cost_map(g, 0.1, 1.0, 0.25)
    s, t = (tuple(g.world_to_cell(xy)) for xy in (start, goal))
    ref = navigation._astar_reference(cm.blocked, cm.mult, s, t, g.resolution)
    path = plan_path(g, start, goal, robot_radius=0.1)
    assert path.cost > navigation._SEARCH_LIMIT_OCTILES * 0.5  # beyond the limited search's reach
    assert path.cost == pytest.approx(ref[1], rel=1e-9)
    assert path.xy[:, 1].max() > 5.4  # round the wall's end
    same = plan_path(g, start, (2.72, 1.08), robot_radius=0.1)  # the start's cell
    assert same.cost == 0.0 and same.cells.tolist() == [list(s)]


def test_graph_cache_follows_the_grid_content():
    g = _grid(40, 30, res=0.1)
    start, goal = (0.55, 1.55), (3.45, 1.55)
    open_cost = plan_path(g, start, goal, robot_radius=0.1, clearance_weight=0).cost
    assert open_cost == pytest.approx(2.9)
    g.occupied[:, 20] = True  # edited in place: the same object, a new map
    with pytest.raises(NoPathError):
        plan_path(g, start, goal, robot_radius=0.1, clearance_weight=0)
    g.occupied[3:9, 20] = False  # a door well below the straight line
    detour = plan_path(g, start, goal, robot_radius=0.1, clearance_weight=0)
    assert detour.cost > open_cost + 1e-6
    sg = navigation._search_graph(g, 0.1, 0.0, 1.0)
    with pytest.raises(ValueError, match="read-only"):
        sg.cm.blocked[0, 0] = False  # no caller can corrupt another's cached search


def test_corridor_and_diagonal_lengths():
    corridor = _grid(60, 25, boxes=[(0, 0, 3, 0.05), (0, 1.2, 3, 1.25)])  # walls on rows 0 and 24
    for weight in (0.0, 1.0):
        p = plan_path(corridor, (0.425, 0.625), (2.625, 0.625), clearance_weight=weight)
        assert p.length_m == pytest.approx(2.2, abs=1e-9)
        assert (p.cells[:, 0] == 12).all()  # the centre line
    assert plan_path(corridor, (0.425, 0.625), (2.625, 0.625), clearance_weight=0).cost == pytest.approx(2.2)
    # diagonal steps cost sqrt(2) cells: 10 diagonal + 10 straight cells
    open_ = _grid(40, 40, res=0.1)
    p = plan_path(open_, (0.55, 0.55), (2.55, 1.55), robot_radius=0.1, clearance_weight=0)
    assert p.cost == pytest.approx(1.0 * math.sqrt(2) + 1.0) and p.length_m == pytest.approx(p.cost)


def test_paths_stay_out_of_obstacles_also_when_simplified():
    rng = np.random.default_rng(3)
    corners = rng.uniform(1, 8, (14, 2))
    boxes = [(x, y, x + rng.uniform(0.2, 0.8), y + rng.uniform(0.2, 0.8)) for x, y in corners]
    g = _grid(200, 200, boxes=boxes)
    inflated = g.inflated(R)
    start, goal = (0.5, 0.5), (9.4, 9.3)
    path = plan_path(g, start, goal)
    assert not inflated.occupied[path.cells[:, 0], path.cells[:, 1]].any()
    short = simplify_path(path, g)
    assert 2 <= len(short) < len(path) and short.length_m <= path.length_m + 1e-9
    assert (short.cells[0] == path.cells[0]).all() and (short.cells[-1] == path.cells[-1]).all()
    samples = _dense_samples(short.xy)
    assert not inflated.is_occupied(inflated.world_to_cell(samples)).any()
    assert _obstacle_distance(g, samples).min() >= R - 0.005  # cell-centre model: mm between centres
    # a bigger clearance weight pushes the path away from obstacles
    clear = g.clearance_m()
    near, far = (plan_path(g, start, goal, clearance_weight=w).cells for w in (0.0, 5.0))
    assert np.median(clear[far[:, 0], far[:, 1]]) > np.median(clear[near[:, 0], near[:, 1]]) + 0.1


def test_simplified_paths_keep_a_margin_where_the_grid_path_had_it():
    """Shortcuts that hug the inflated obstacles leave no room for the base's localisation error
    (dev pour room 408: a box touched while carrying). With ``margin_m`` a shortcut keeps the radius
    plus the margin from every obstacle, or the grid path's own clearance where that is less (a
    doorway narrower than the margin is still passed)."""
    rng = np.random.default_rng(3)
    corners = rng.uniform(1, 8, (14, 2))
    boxes = [(x, y, x + rng.uniform(0.2, 0.8), y + rng.uniform(0.2, 0.8)) for x, y in corners]
    g = _grid(200, 200, boxes=boxes)
    path = plan_path(g, (0.5, 0.5), (9.4, 9.3))
    clear = g.clearance_m()
    on_path = clear[path.cells[:, 0], path.cells[:, 1]]
    margin = 0.05
    hug, kept = simplify_path(path, g), simplify_path(path, g, margin_m=margin)
    d_hug, d_kept = (_obstacle_distance(g, _dense_samples(p.xy)).min() for p in (hug, kept))
    assert d_hug < R + margin < on_path.min()  # the grid path kept the margin; its shortcut without one did not
    assert d_kept >= min(R + margin, on_path.min()) - 0.005 and d_kept > d_hug + 0.02, (d_hug, d_kept)
    assert len(kept) < len(path) and (kept.cells[-1] == path.cells[-1]).all()
    # a gap just wider than the base: the grid path's clearance there is the bound, and it is passed
    gap = _grid(80, 60, boxes=[(1.8, 0.0, 2.2, 1.5 - R - 0.03), (1.8, 1.5 + R + 0.03, 2.2, 3.0)])
    through = plan_path(gap, (0.5, 1.5), (3.5, 1.5))
    narrow = simplify_path(through, gap, margin_m=margin)
    assert (narrow.cells[-1] == through.cells[-1]).all()
    assert _obstacle_distance(gap, _dense_samples(narrow.xy)).min() >= R - 0.005
    with pytest.raises(ValueError, match="margin"):
        simplify_path(path, g, margin_m=-0.01)


def test_a_base_path_keeps_out_of_the_localisation_band_where_a_way_round_exists():
    """Dev pour room 408: the path passed a box just beyond the footprint (the clearance cost alone
    prefers that to a longer way), the base's localisation error took it into the box and the jolt
    shook the carried bottle out. A base path keeps twice the localisation error plus half a cell
    (an obstacle's face may lie half a cell nearer than its cell's centre) where a way round exists,
    and still takes a passage that has none."""
    keep = navigation.PATH_MARGIN_M + 0.5 * 0.05  # 3 sigma of the localisation error and half a cell
    # a wall with a doorway one cell wider than the base on the straight line, a wide one 2 m aside
    w = 2 * R + 0.06
    g = _grid(120, 100, boxes=[(2.9, 0.0, 3.1, 1.5 - w / 2), (2.9, 1.5 + w / 2, 3.1, 2.9), (2.9, 4.1, 3.1, 5.0)])
    start, goal = (1.5, 1.5), (4.5, 1.5)
    plain = simplify_path(plan_path(g, start, goal), g)
    base = plan_base_path(g, start, goal)
    d_plain, d_base = (_obstacle_distance(g, _dense_samples(p.xy)).min() - R for p in (plain, base))
    assert d_plain < keep <= d_base + 0.005, (d_plain, d_base)  # through the narrow door, or round by the wide one
    assert base.xy[:, 1].max() > 2.9 and np.allclose(base.xy[-1], plain.xy[-1])
    # the narrow door alone: passed all the same
    door = _grid(120, 100, boxes=[(2.9, 0.0, 3.1, 1.5 - w / 2), (2.9, 1.5 + w / 2, 3.1, 5.0)])
    through = plan_base_path(door, start, goal)
    assert np.allclose(through.xy[-1], plain.xy[-1]) and through.xy[:, 1].max() < 2.0
    assert _obstacle_distance(door, _dense_samples(through.xy)).min() >= R - 0.005
    with pytest.raises(ValueError, match="keep_m"):
        plan_path(g, start, goal, keep_m=-0.01)


def test_a_shortcut_keeps_the_margin_far_from_where_the_path_started_close():
    """Dev tidy-up room 507: the base left a table 5 cm beyond its footprint, and the shortcut from
    there, allowed that 5 cm because the grid path had it at its start, passed a box 2 m on at 5 cm
    where the grid path had kept 0.45 m; the base's drift took it into the box. Each cell of a
    shortcut now keeps the margin or what the grid path had nearest it."""
    g = _grid(140, 80, boxes=[(0.0, 0.0, 0.6, 1.0), (2.5, 1.45, 2.9, 1.85)])  # a table, a box
    start, goal, margin = (0.95, 0.5), (6.5, 2.2), 0.1
    raw = plan_path(g, start, goal, keep_m=margin)
    short = simplify_path(raw, g, margin_m=margin)
    xy = _dense_samples(short.xy)
    d = _obstacle_distance(g, xy) - R
    far = xy[:, 0] > 1.5  # beyond the table
    assert float(d[~far].min()) < margin  # it starts close, where the grid path did
    assert float(d[far].min()) >= margin - 0.005, float(d[far].min())  # and keeps the margin past the box
    assert len(short) < len(raw) // 4


def test_no_corner_cutting_between_diagonal_obstacles():
    # two blocked cells that touch only at a corner close the diagonal between them
    g = OccupancyGrid(np.zeros((12, 12), bool), (0.0, 0.0), 0.1)
    g.occupied[5, 6] = g.occupied[6, 5] = True
    path = plan_path(g, g.cell_to_world((3, 3)), g.cell_to_world((8, 8)), robot_radius=0.05,
                     clearance_weight=0)
    assert path.cost > 0.5 * math.sqrt(2) + 1e-6  # not the straight diagonal
    short = simplify_path(path, g, robot_radius=0.05)
    corner = np.array([0.6, 0.6])  # the shared corner of cells (5, 6) and (6, 5)
    assert _distance_to_polyline(corner[None], short.xy)[0] > 1e-6
    wall = OccupancyGrid(np.eye(12, dtype=bool)[::-1], (0.0, 0.0), 0.1)  # a wall of corner-touching cells
    with pytest.raises(NoPathError):
        plan_path(wall, (0.25, 0.25), (0.95, 0.95), robot_radius=0.05)


def test_a_base_stopped_just_inside_the_band_drives_out():
    """A base that stopped at the edge of the free space stands a little inside the inflated band (goal
    tolerance, localisation; dev long room 502: 0.30 m from the shelf after a grasp there, refused
    as a start in collision). As deep as the follower's footprint check tolerates (half a cell) it
    plans from the nearest free cell, and the follower drives it there; deeper stays an error."""
    g = _grid(80, 60, boxes=[(1.8, 0.0, 4.0, 3.0)])  # a wall face at x = 1.8 (its nearest cell centre 1.825)
    face = 1.825
    for inside in (0.005, 0.02):
        start = (face - BASE_RADIUS_M + inside, 1.5)
        path = plan_path(g, start, (0.5, 1.5))
        assert np.linalg.norm(path.xy[0] - start) <= 0.1 + 1e-9  # the nearest free cell, not far
        assert face - path.xy[0][0] > BASE_RADIUS_M  # out of the band
        f = WaypointFollower(path, g, goal_yaw=None)
        cmd = f.step((start[0], start[1], math.pi))  # no PathBlocked: it may leave
        assert cmd.v_mps >= 0.0
        assert choose_base_goal(g, (0.4, 1.5, 0.75), (*start, math.pi)) is not None
    with pytest.raises(StartInCollision, match="move the base away"):
        plan_path(g, (face - BASE_RADIUS_M + 0.04, 1.5), (0.5, 1.5))



def test_a_base_believed_deeper_than_the_follower_s_slack_drives_out_and_no_nearer():
    """Dev stack room 613: after a grasp the base was believed 0.27 m from a table's cell (its stop
    tolerance and a localisation update), deeper than the follower's slack (the radius less half a
    cell, 0.275 m), and every step of the path out was refused at the base's own pose: the episode
    ended stranded. It may now drive while no pose ahead is nearer than it stands; a path that leads
    nearer is still refused."""
    g = _grid(80, 60, boxes=[(1.8, 0.0, 4.0, 3.0)])  # the wall's nearest cell centres at x = 1.825
    p = (1.825 - 0.27, 1.5)
    away = Path(np.array([p, (0.5, 1.5)]), g.world_to_cell(np.array([p, (0.5, 1.5)])), 1.0)
    poses, done = _simulate(WaypointFollower(away, g, goal_yaw=None), (*p, math.pi))
    assert done and np.linalg.norm(poses[-1][:2] - np.array([0.5, 1.5])) < 0.06
    assert (_obstacle_distance(g, poses[:, :2]) >= 0.27 - 1e-6).all()  # never nearer than it started
    towards = Path(np.array([p, (p[0] + 0.05, 1.5)]), g.world_to_cell(np.array([p, (p[0] + 0.05, 1.5)])), 1.0)
    with pytest.raises(PathBlocked, match="inside the 0.30 m base footprint"):
        WaypointFollower(towards, g, goal_yaw=None).step((*p, 0.0))

def test_planning_errors_say_where_and_what_to_do():
    g = _grid(80, 60, boxes=[(0.8, 0.8, 1.2, 1.2), (2.5, 0.0, 2.6, 3.0)])  # the wall cuts the map in two
    with pytest.raises(StartInCollision, match=r"start \(1\.00, 1\.00\).*move the base away from the obst"):
        plan_path(g, (1.0, 1.0), (2.0, 2.0))
    with pytest.raises(StartInCollision, match=r"outside the map"):
        plan_path(g, (-1.0, 1.0), (2.0, 2.0))
    with pytest.raises(GoalInCollision, match=r"goal \(1\.10, 0\.70\).*choose another goal"):
        plan_path(g, (2.0, 2.0), (1.1, 0.7))
    with pytest.raises(NoPathError, match=r"\(0\.50, 2\.00\) to \(3\.50, 2\.00\).*choose another goal"):
        plan_path(g, (0.5, 2.0), (3.5, 2.0))
    for err in (StartInCollision, GoalInCollision, NoPathError, PathBlocked, NoReachableGoal):
        assert issubclass(err, NavigationError)


def _simulate(follower, pose, dt=0.05, max_steps=4000, grid_at=None):
    """Exact unicycle integration of the follower's commands; returns the poses visited."""
    poses = [tuple(pose)]
    for k in range(max_steps):
        cmd = follower.step(pose, None if grid_at is None else grid_at(k, pose))
        if cmd.done:
            return np.array(poses), True
        v, w = cmd.v_mps, cmd.w_rps
        assert abs(v) <= BASE_MAX_LIN_MPS + 1e-12 and abs(w) <= BASE_MAX_ANG_RPS + 1e-12
        x, y, th = pose
        if abs(w) < 1e-9:
            x, y = x + v * dt * math.cos(th), y + v * dt * math.sin(th)
        else:
            x += v / w * (math.sin(th + w * dt) - math.sin(th))
            y -= v / w * (math.cos(th + w * dt) - math.cos(th))
        pose = (x, y, th + w * dt)
        poses.append(pose)
    return np.array(poses), False


@pytest.mark.parametrize("simplify", [True, False])
def test_follower_reaches_goal_without_touching_obstacles(simplify):
    # a wall across most of the room forces a detour through the 0.9 m gap at the top, and a block
    # leaves a 1.1 m passage along the bottom to the goal
    g = _grid(100, 80, boxes=[(2.0, 0.0, 2.3, 3.1), (3.0, 0.9, 3.6, 4.0)])
    start, goal, goal_yaw = (0.6, 0.6, -2.5), (4.4, 0.5), 0.3  # starts facing away from the path
    path = plan_path(g, start[:2], goal)
    if simplify:
        path = simplify_path(path, g)
    poses, done = _simulate(WaypointFollower(path, g, goal_yaw=goal_yaw), start)
    assert done
    end = poses[-1]
    assert np.linalg.norm(end[:2] - path.xy[-1]) <= 0.05
    assert abs((end[2] - goal_yaw + math.pi) % (2 * math.pi) - math.pi) <= 0.05
    assert poses[:, 1].max() > 3.1  # it went through the gap
    assert _obstacle_distance(g, poses[:, :2]).min() >= R  # the footprint never touched an obstacle
    # it drives on the path: once clear of the start's offset from its cell centre, within 2 cm of it
    moved = np.linalg.norm(poses[:, :2] - poses[0, :2], axis=1) > 0.3
    assert _distance_to_polyline(poses[moved, :2], path.xy).max() <= 0.02


def test_path_blocked_when_an_obstacle_appears():
    g = _grid(120, 60)
    path = simplify_path(plan_path(g, (0.6, 1.5), (5.4, 1.5)), g)
    blocked = _grid(120, 60, boxes=[(2.6, 1.3, 2.9, 1.7)])  # a box drops onto the path
    follower = WaypointFollower(path, g)
    seen = []

    def grid_at(k, pose):
        seen.append(pose)
        return blocked if pose[0] > 1.0 else g

    with pytest.raises(PathBlocked, match=r"obstacle at \(2\.6\d, 1\.\d\d\).*replan") as info:
        _simulate(follower, (0.6, 1.5, 0.0), grid_at=grid_at)
    x_stop = seen[-1][0]
    assert 1.0 < x_stop < 2.6 - R  # it stopped before the footprint reached the box
    assert f"base at ({x_stop:.2f}, " in str(info.value)


def _table_grid():
    rng = np.random.default_rng(5)
    floor = np.c_[rng.uniform(0, 6, (30000, 2)), np.zeros(30000)]
    top = np.c_[rng.uniform([2.5, 2.0], [3.7, 2.8], (8000, 2)), np.full(8000, 0.75)]
    return occupancy_from_points(np.concatenate([floor, top]), bounds=(0, 0, 6, 5))


def test_choose_base_goal_parks_within_reach_facing_a_table():
    g = _table_grid()
    target = np.array([2.65, 2.4, 0.75])  # on the table top, 0.15 m in from its -x edge
    start = (0.8, 2.4, 0.0)
    pose = choose_base_goal(g, target, start)
    x, y, yaw = pose
    assert _obstacle_distance(g, [x, y])[0] > R  # footprint collision-free
    assert np.linalg.norm(T_map_arm(pose)[:3, 3] - target) <= 0.75  # the arm reaches the point
    assert yaw == pytest.approx(math.atan2(target[1] - y, target[0] - x))  # facing it: the table in front
    assert x < 2.5 - R  # on the start's side of the table
    path = plan_path(g, start[:2], (x, y))
    # cheapest among every qualifying pose, from a reference search over the reference graph
    graph = _reference_graph(g, R, 1.0, 0.25)
    cells = np.argwhere(np.ones(g.shape, bool))
    xy = g.cell_to_world(cells)
    ring = np.linalg.norm(xy - target[:2], axis=1)
    yaws = np.arctan2(target[1] - xy[:, 1], target[0] - xy[:, 0])
    arm = np.array([T_map_arm((px, py, pyaw))[:3, 3] for (px, py), pyaw in zip(xy, yaws)])
    ok = (ring >= 0.35) & (ring <= 1.0) & (_obstacle_distance(g, xy) > R + 1e-6) & \
         (np.linalg.norm(arm - target, axis=1) <= 0.75)
    s = g.world_to_cell(start[:2])
    cost = dijkstra(graph, indices=s[0] * g.shape[1] + s[1])[cells[:, 0] * g.shape[1] + cells[:, 1]]
    assert ok.sum() > 20
    assert path.cost == pytest.approx(cost[ok].min(), rel=1e-9)


def test_no_reachable_goal_says_why():
    g = _table_grid()
    with pytest.raises(NoReachableGoal, match=r"target \(2\.65, 2\.40, 2\.00\).*beyond reach_m"):
        choose_base_goal(g, (2.65, 2.4, 2.0), (0.8, 2.4, 0.0))
    big = _grid(120, 100, boxes=[(1.5, 1.0, 4.5, 4.0)])
    with pytest.raises(NoReachableGoal, match=r"every pose in range puts the base in collision"):
        choose_base_goal(big, (3.0, 2.5, 0.75), (0.5, 0.5, 0.0))
    # the target stands in a walled-in room: free poses within reach, none reachable from the start
    ring = [(1.5, 1.0, 4.5, 1.1), (1.5, 3.9, 4.5, 4.0), (1.5, 1.0, 1.6, 4.0), (4.4, 1.0, 4.5, 4.0)]
    walled = _grid(120, 100, boxes=ring)
    with pytest.raises(NoReachableGoal, match=r"target \(3\.00, 2\.50, 0\.75\).*no path from the start"):
        choose_base_goal(walled, (3.0, 2.5, 0.75), (0.5, 0.5, 0.0))
