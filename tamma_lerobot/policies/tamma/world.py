"""The TaMMa policy's world: what the robot believes (``WorldModel``, filled by perception) as a
``skills.World`` (``PerceivedWorld``), and the task runner on it (``perceived_runner``).

``PerceivedWorld`` answers every question the task runner asks from the ``WorldModel``, never from a
simulator:

- objects and tables come from the ``WorldModel`` (scene memory, semantics, estimated poses);
- object shapes are **category templates** (``objects.categories.category_template``: today the
  simulated room's shape of that category nearest in size; see that module);
- the arm's collision scene is the perceived tables (top slab and body down to the floor), the
  room's walls and the base map's other occupied cells as boxes (heights from the scan where it saw
  them, else 1 m), and the perceived objects;
- a held object is where the grasp put it relative to the hand, centred between the fingers when
  they close (they push it there); after release it stands upright on the support it was put on
  (the table's or the other object's top, the container's floor), where the hand let go. Whether
  something is still held is read from the gripper opening (the fingers did not close fully), not
  from ground truth;
- liquid: the object of a pour holds liquid until it has been poured; then the target holds it;
- a look (``look``, the runner's closed loop before a grasp, a place and a pour): the object is
  found again in one wrist view (``perception.relook.locate_in_view``) within ``look_radius_m`` of
  where it is believed, and its position moves to where the view puts it (its height, yaw and size
  stay those of the scan, which saw it from every side). The objects of its table within
  ``NEIGHBOUR_SHIFT_M`` that neither a look nor the robot has placed move by the same shift: most of
  a belief's error is the localisation error between the scan and now, common to what one view sees
  (dev tidy-up room 509, three objects of one table off by (-11, 37), (-11, 37) and (-14, 43) mm;
  the cube moved alone, the bottle 7.5 cm beside it stood 38 mm nearer it in the belief than in the
  room, and every grasp of the cube met the believed bottle). They keep the scan's spread.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tamma_lerobot.geometry.transforms import pose, quat_wxyz_to_matrix
from tamma_lerobot.objects.categories import category_template
from tamma_lerobot.perception.templates import GENERIC
from tamma_lerobot.robots.mobile_panda.geometry import BASE_DRIFT_DECORRELATION_M, BASE_DRIFT_TURN_RADIUS_M
from tamma_lerobot.skills import HoldLost, TaskRunner

EMPTY_GRIP_M = 0.0025  # the fingers closed to less than this: nothing between them
#: how far a position a look found (or the robot's own put-down) may be off: the looks traced on dev
#: pour rooms 401 and 409 left 2.4-2.6 mm; the rest is the hand-eye calibration's few mm and the base's
#: drift over a short drive (2.5 cm spread decorrelating over 2 m: ~1.2 cm after 0.5 m)
LOCATED_SPREAD_M = 0.02
#: a look's shift moves the scan-placed objects of the same table this near the object with it: the
#: base's heading error (1.2 deg) turns one shift into another by ~1 cm over 0.5 m
NEIGHBOUR_SHIFT_M = 0.5


@dataclass
class WorldModel:
    """What the robot believes: ``objects`` name -> {name, category, colour, size, T_map_obj, centre,
    table, surface}; ``tables`` name -> {name, kind, centre, size, height, yaw, surfaces}; the base's
    occupancy grid; scan points (N, 3) for obstacle heights."""

    objects: dict = field(default_factory=dict)
    tables: dict = field(default_factory=dict)
    base_map: object = None
    points: np.ndarray | None = None
    liquid: dict = field(default_factory=dict)  # name -> ml believed inside
    moved: set = field(default_factory=set)  # objects the robot has moved: their pose is where it let go

    def set_pose(self, name: str, T_map_obj: np.ndarray) -> None:
        o = self.objects[name]
        T = np.asarray(T_map_obj, float)
        o["T_map_obj"] = T
        o["centre"] = (T @ np.r_[0.0, 0.0, o["size"][2] / 2, 1.0])[:3]


#: the category template (see ``objects.categories``)
template_spec = category_template


def _box(name, owner, size, T) -> dict:
    return {"name": name, "owner": owner, "dynamic": False, "type": "box", "size": tuple(float(v) for v in size),
            "T": np.asarray(T, float)}


_T = pose  # (x, y, z, yaw) -> T


def table_shapes(t: dict) -> list[dict]:
    (cx, cy), (sx, sy), h, yaw = t["centre"], t["size"], float(t["height"]), float(t["yaw"])
    out = [_box(f"{t['name']}/top", t["name"], (sx, sy, 0.03), _T(cx, cy, h - 0.015, yaw))]
    body = h - 0.03 - 0.02  # legs and whatever is under the top: one conservative block, inset 5 cm
    if body > 0.05:
        out.append(_box(f"{t['name']}/body", t["name"], (max(sx - 0.1, 0.05), max(sy - 0.1, 0.05), body),
                        _T(cx, cy, 0.01 + body / 2, yaw)))
    return out


def map_obstacle_shapes(grid, tables: dict, points: np.ndarray | None, margin_m: float = 0.08,
                        border_cells: int = 3) -> list[dict]:
    """The mapped area's walls (its border, where occupied) as four 2 m boxes, and every other group of
    occupied cells not under a perceived table as a box (its height from the scan points over it,
    else 1 m)."""
    import cv2

    x0, y0, x1, y1 = grid.bounds
    r = grid.resolution
    occ = grid.occupied
    ny, nx = occ.shape
    b = border_cells
    out = []
    sides = {"south": (occ[:b].any(), (x0 + x1) / 2, y0 + b * r / 2, (x1 - x0, b * r)),
             "north": (occ[-b:].any(), (x0 + x1) / 2, y1 - b * r / 2, (x1 - x0, b * r)),
             "west": (occ[:, :b].any(), x0 + b * r / 2, (y0 + y1) / 2, (b * r, y1 - y0)),
             "east": (occ[:, -b:].any(), x1 - b * r / 2, (y0 + y1) / 2, (b * r, y1 - y0))}
    for name, (hit, cx, cy, (w, h)) in sides.items():
        if hit:
            out.append(_box(f"map/wall_{name}", "wall", (w, h, 2.0), _T(cx, cy, 1.0)))
    inner = np.zeros(occ.shape, bool)
    inner[b:ny - b, b:nx - b] = occ[b:ny - b, b:nx - b]
    ys, xs = np.nonzero(inner)
    centres = grid.cell_to_world(np.stack([ys, xs], 1))
    keep = np.ones(len(xs), bool)
    for t in tables.values():
        (cx, cy), (sx, sy), yaw = t["centre"], t["size"], float(t["yaw"])
        rel = centres - np.array([cx, cy])
        c, s = math.cos(yaw), math.sin(yaw)
        lx, ly = rel @ [c, s], rel @ [-s, c]
        keep &= ~((np.abs(lx) < sx / 2 + margin_m) & (np.abs(ly) < sy / 2 + margin_m))
    mask = np.zeros(occ.shape, np.uint8)
    mask[ys[keep], xs[keep]] = 1
    n, labels = cv2.connectedComponents(mask, connectivity=8)
    for k in range(1, n):
        iy, ix = np.nonzero(labels == k)
        pts = grid.cell_to_world(np.stack([iy, ix], 1)).astype(np.float32)
        (cx, cy), (w, h), ang = cv2.minAreaRect(pts)
        height = 1.0
        if points is not None and len(points):
            near = points[(np.abs(points[:, 0] - cx) < w / 2 + r) & (np.abs(points[:, 1] - cy) < h / 2 + r)]
            if len(near) > 20:
                height = float(np.percentile(near[:, 2], 99)) + 0.02
        out.append(_box(f"map/{k}", "obstacle", (w + r, h + r, height), _T(cx, cy, height / 2, math.radians(ang))))
    return out


class PerceivedWorld:
    """``skills.World`` over a ``WorldModel`` (see the module docstring). ``robot`` is the robot the
    runner commands (for where the hand is and how far the fingers are open); ``pour_source`` is
    believed to hold 300 ml until it has been poured."""

    def __init__(self, model: WorldModel, robot, pour_source: str | None = None, look_radius_m: float | None = None,
                 look_min_score: float = 0.6):
        self.model = model
        self.robot = robot
        if look_radius_m is None:  # a Hermes-class base's spread (what policy.base_sigma_* default to)
            from tamma_lerobot.perception.semantics import station_spread_m
            from tamma_lerobot.robots.mobile_panda.geometry import BASE_LOCALISATION_SIGMA_DEG, BASE_LOCALISATION_SIGMA_M

            look_radius_m = station_spread_m(BASE_LOCALISATION_SIGMA_M, BASE_LOCALISATION_SIGMA_DEG)
        self.look_radius_m, self.look_min_score = float(look_radius_m), float(look_min_score)
        self._held: tuple[str, np.ndarray] | None = None  # name, T_tcp_obj
        # found by a look or put down by the robot since the scan: the odometer reading (m) then
        self._located_odo_m: dict[str, float] = {}
        self._odo, self._odo_pose = 0.0, None
        if pour_source is not None:
            model.liquid.setdefault(pour_source, 300.0)

    def odometer_m(self) -> float:
        """How far the base has moved since the world was made (m; a turn in place of 1 rad counts
        ``BASE_DRIFT_TURN_RADIUS_M``), from the base poses seen at each call (the runner asks for the
        objects before and after every drive)."""
        if self.robot is None:
            return self._odo
        p = np.asarray(self.robot.base_pose(), float)
        if self._odo_pose is not None:
            d = p - self._odo_pose
            turn = abs(math.remainder(d[2], 2 * math.pi))
            self._odo += float(np.hypot(d[0], d[1])) + BASE_DRIFT_TURN_RADIUS_M * turn
        self._odo_pose = p
        return self._odo

    def objects(self) -> dict[str, dict]:
        self.odometer_m()
        objs = {n: dict(o) for n, o in self.model.objects.items()}
        if self._held is not None and self._held[0] in objs:
            name, T_tcp_obj = self._held
            T = self.robot.T_map_tcp() @ T_tcp_obj
            objs[name]["T_map_obj"] = T
            objs[name]["centre"] = (T @ np.r_[0.0, 0.0, objs[name]["size"][2] / 2, 1.0])[:3]
            objs[name]["table"] = None
        return objs

    def tables(self) -> dict[str, dict]:
        return self.model.tables

    def spec(self, name: str):
        o = self.model.objects[name]
        return template_spec(o["category"], o["size"], kind=o.get("kind"), measured=o.get("measured"))

    def base_map(self):
        return self.model.base_map

    def position_spread_m(self, name: str) -> float:
        """How far the believed position of ``name`` may be from where it is, at 95 %: an object known
        from the scan alone carries the scan stations' and the base's errors (``look_radius_m``, the
        spread two stations give one object); one a look found, or the robot put down, is within
        :data:`LOCATED_SPREAD_M` of it (the look's error, a few mm, and the hand-eye calibration's)
        while the base stays, and the base's error since then grows back as it drives: the
        difference of two errors ``ds`` of driving apart, ``look_radius_m * sqrt(1 - exp(-ds / D))``
        (``D = BASE_DRIFT_DECORRELATION_M``; dev tidy-up room 505: a cube found by a look was 94 mm
        off after the base had driven 3 m and turned)."""
        if name not in self._located_odo_m:
            return self.look_radius_m
        ds = max(0.0, self.odometer_m() - self._located_odo_m[name])
        drift = self.look_radius_m * math.sqrt(1.0 - math.exp(-ds / BASE_DRIFT_DECORRELATION_M))
        return min(self.look_radius_m, float(math.hypot(LOCATED_SPREAD_M, drift)))

    def collision_shapes(self) -> list[dict]:
        out = []
        for t in self.model.tables.values():
            out.extend(table_shapes(t))
        out.extend(map_obstacle_shapes(self.model.base_map, self.model.tables, self.model.points))
        for n, o in self.objects().items():  # containers' walls, for placing into them
            spec = self.spec(n)
            for k, g in enumerate(spec.geoms):
                sh = _geom_shape(g, o["T_map_obj"])
                if sh is not None:
                    out.append({"name": f"{n}/g{k}", "owner": n, "dynamic": True, **sh})
        return out

    def liquid_ml(self, name: str) -> float:
        return float(self.model.liquid.get(name, 0.0))

    # ---- closed loop --------------------------------------------------------------------------------
    def look(self, name: str, view) -> dict:
        """Find ``name`` in the wrist ``view`` and move its believed position there (module
        docstring). Returns what the look found: ``found``, ``moved_mm`` (xy), ``score``, ``n_points``,
        the region's colour, whether its depth was completed (``completed``: glass, ``filled_px``), or
        ``why_not``. A fit poorer than ``look_min_score`` (except to a category's stand-in template,
        ``perception.templates.GENERIC``: a toy) or a shift beyond ``look_radius_m`` leaves the belief
        as it was."""
        from tamma_lerobot.perception.pose import PoseError
        from tamma_lerobot.perception.relook import locate_in_view

        o = self.model.objects.get(name)
        if o is None or view is None:
            return {"found": False, "why_not": "no wrist view" if view is None else "not in the world model"}
        if self._held is not None and self._held[0] == name:
            return {"found": False, "why_not": "it is in the hand"}
        T = np.asarray(o["T_map_obj"], float)
        try:
            est, seen = locate_in_view(view, o["category"], o.get("colour"), o["centre"], o["size"],
                                       float(T[2, 3]), self.look_radius_m, min_score=self.look_min_score)
        except PoseError as err:
            return {"found": False, "why_not": str(err)}
        shift = np.asarray(est.T_map_obj, float)[:2, 3] - T[:2, 3]
        out = {"score": round(float(est.score), 3), "n_points": int(est.n_points), **seen,
               "shift_mm": round(1000 * float(np.hypot(*shift)), 1)}
        if est.score < self.look_min_score and o["category"] not in GENERIC:  # a stand-in's score says nothing
            return {**out, "found": False, "why_not": f"fit {est.score:.2f} < {self.look_min_score}"}
        if float(np.hypot(*shift)) > self.look_radius_m:
            return {**out, "found": False, "why_not": f"{out['shift_mm']:.0f} mm from the belief"}
        neighbours = self._shift_neighbours(name, shift)  # first: distances in the scan's frame
        T_new = T.copy()
        T_new[:2, 3] += shift
        self.model.set_pose(name, T_new)
        self._located_odo_m[name] = self.odometer_m()
        return {**out, "found": True, "moved_mm": out["shift_mm"], "neighbours_moved": neighbours}

    def _shift_neighbours(self, name: str, shift_xy_m) -> list[str]:
        """Move the objects of ``name``'s table within ``NEIGHBOUR_SHIFT_M`` of where it is believed,
        placed by the scan alone (no look, not put down by the robot, not held), by a look's
        ``shift_xy_m`` (map frame; module docstring). Returns their names."""
        o = self.model.objects[name]
        table = o.get("table")
        if table is None:
            return []
        held = self._held[0] if self._held is not None else None
        c = np.asarray(o["centre"][:2], float)
        out = []
        for n, other in self.model.objects.items():
            placed = n in (name, held) or n in self._located_odo_m or n in self.model.moved
            far = float(np.hypot(*(np.asarray(other["centre"][:2], float) - c))) > NEIGHBOUR_SHIFT_M
            if placed or far or other.get("table") != table:
                continue
            T = np.asarray(other["T_map_obj"], float).copy()
            T[:2, 3] += shift_xy_m
            self.model.set_pose(n, T)
            out.append(n)
        return out

    # ---- handling --------------------------------------------------------------------------------
    def on_grasp(self, name: str, T_tcp_obj: np.ndarray) -> np.ndarray:
        """Closing parallel fingers centres what they hold between them: the object's centre moves
        onto the fingers' midplane (TCP y = 0, y being the closing axis) whatever the perceived pose
        said; along the approach and the finger length the perceived offset stands. The world model
        follows (the object is where the hand holds it)."""
        o = self.model.objects[name]
        spec = self.spec(name)
        c = T_tcp_obj @ np.r_[spec.params.get("bbox_centre_x", 0.0), 0.0, o["size"][2] / 2, 1.0]
        T = np.asarray(T_tcp_obj, float).copy()
        T[1, 3] -= c[1]
        self.model.set_pose(name, self.robot.T_map_tcp() @ T)
        self._held = (name, T)
        return T

    def measure_hold(self, name: str, T_tcp_obj: np.ndarray) -> np.ndarray | None:
        """The robot cannot see the object in its hand: only that the fingers closed on nothing."""
        if self.robot.gripper_width() < EMPTY_GRIP_M:
            raise HoldLost("dropped: the fingers closed on nothing")
        return None

    def holding(self, name: str, T_tcp_obj: np.ndarray, tol_m: float = 0.02) -> bool:
        return self.robot.gripper_width() >= EMPTY_GRIP_M

    def on_release(self, name: str, T_tcp_obj: np.ndarray, support_z: float | None) -> None:
        """Let go over a support at ``support_z``: the object comes to rest standing on it (its height
        in the hand had the perceived pose's error; the support's height is known). Dropped
        (``None``): it is where the hand let go."""
        self._held = None
        if name not in self.model.objects:
            return
        T = self.robot.T_map_tcp() @ np.asarray(T_tcp_obj, float)
        if support_z is not None:
            T = pose(T[0, 3], T[1, 3], float(support_z), math.atan2(T[1, 0], T[0, 0]))
        self.model.set_pose(name, T)
        self.model.moved.add(name)
        self._located_odo_m[name] = self.odometer_m()

    def on_poured(self, source: str, target: str) -> None:
        """The robot cannot weigh the target: after tilting the source to 140 deg and holding it there,
        it believes the source's whole content went into the target (and the source is empty: carried
        on and put down, it need not be kept upright any more)."""
        liq = self.model.liquid
        liq[target] = liq.get(target, 0.0) + liq.get(source, 0.0)
        liq[source] = 0.0


def perceived_runner(robot, model: WorldModel, planner=None, pour_source: str | None = None,
                     **kw) -> TaskRunner:
    """The task runner on what the robot believes: ``TaskRunner(robot, PerceivedWorld(model, robot))``.
    ``kw`` are ``TaskRunner``'s options."""
    kw.setdefault("log_name", "tamma")
    look = {k: kw.pop(k) for k in ("look_radius_m", "look_min_score") if k in kw}
    return TaskRunner(robot, PerceivedWorld(model, robot, pour_source, **look), planner, **kw)

def _geom_shape(g, T_map_obj) -> dict | None:
    T = np.eye(4)
    T[:3, :3] = quat_wxyz_to_matrix(g.quat)
    T[:3, 3] = g.pos
    T = np.asarray(T_map_obj, float) @ T
    if g.type == "box":
        return {"type": "box", "size": tuple(2 * float(v) for v in g.size[:3]), "T": T}
    if g.type == "cylinder":
        return {"type": "cylinder", "size": (float(g.size[0]), 2 * float(g.size[1])), "T": T}
    if g.type == "sphere":
        return {"type": "sphere", "size": (float(g.size[0]),), "T": T}
    return None
