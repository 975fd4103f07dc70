"""The TaMMa task runner on PERCEIVED poses: the oracle runner's skills (navigation, grasping,
placing, pouring) driven by a ``WorldModel`` that perception fills, executed through the robot's
commands only.

``OracleTaskRunner`` (``sim/tamma_room/oracle.py``) reads tables, objects and collision shapes
from the simulator's ground truth. ``PerceptionTaskRunner`` replaces every one of those reads:

- objects and tables come from the ``WorldModel`` (scene memory, semantics, estimated poses);
- object shapes are **category templates**: the simulator's shape for that category (the nearest
  in size where a category has several), as a real deployment would use category-mean models;
- the arm's collision scene is the perceived tables (top slab and body down to the floor), the
  room's walls and the base map's other occupied cells as boxes (heights from the scan where it saw
  them, else 1 m), and the perceived objects;
- a held object is where the grasp put it relative to the hand, centred between the fingers when
  they close (they push it there); after release it stands upright on the support it was put on
  (the table's or the other object's top, the container's floor), where the hand let go. Whether
  something is still held is read from the gripper opening (the fingers did not close fully), not
  from ground truth;
- liquid: the object of a pour holds liquid until it has been poured; then the target holds it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tamma_lerobot.sim.tamma_room import objects as O
from tamma_lerobot.sim.tamma_room.oracle import OracleTaskRunner

EMPTY_GRIP_M = 0.0025  # the fingers closed to less than this: nothing between them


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


def template_spec(category: str, size=None):
    """The category template: the catalogue shape of that category nearest in size."""
    cands = [s for s in O.catalogue().values() if s.category == category]
    if not cands:
        raise KeyError(f"no template for category {category!r}")
    if size is None or len(cands) == 1:
        return cands[0]
    size = np.asarray(size, float)
    return min(cands, key=lambda s: float(np.abs(np.asarray(s.size) - size).sum()))


def _box(name, owner, size, T) -> dict:
    return {"name": name, "owner": owner, "dynamic": False, "type": "box", "size": tuple(float(v) for v in size),
            "T": np.asarray(T, float)}


def _T(x, y, z, yaw=0.0) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = (x, y, z)
    return T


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


class PerceptionTaskRunner(OracleTaskRunner):
    """``OracleTaskRunner``'s skills on a ``WorldModel`` (see the module docstring); ``robot`` is a
    ``RobotProxy`` (or anything with the simulator's command/state methods)."""

    def __init__(self, robot, world: WorldModel, planner=None, pour_source: str | None = None, **kw):
        super().__init__(robot, planner, **kw)
        self.world = world
        self._held = None
        self.placement_override: dict | None = None  # {"object", "T_map_obj"}: the imagined placement
        if pour_source is not None:
            world.liquid.setdefault(pour_source, 300.0)

    # ``held`` as a property: a release leaves the object where the hand let it go
    @property
    def held(self):
        return self._held

    @held.setter
    def held(self, value):
        old = self.__dict__.get("_held")
        if old is not None and value is None and old.name in self.world.objects:
            T = self.sim.T_map_tcp() @ old.T_tcp_obj
            rest = self.__dict__.pop("_rest_z", None)
            if rest is not None:  # put down: it stands upright on its support, where the hand let go
                T = _T(T[0, 3], T[1, 3], rest, math.atan2(T[1, 0], T[0, 0]))
            self.world.set_pose(old.name, T)
            self.world.moved.add(old.name)
        self._held = value

    def _let_go(self, name: str, support_z: float) -> None:
        """Let go over a support at ``support_z``: the object comes to rest standing on it (its
        height in the hand had the perceived pose's error; the support's height is known)."""
        self._rest_z = float(support_z)

    def objects(self) -> dict[str, dict]:
        objs = {n: dict(o) for n, o in self.world.objects.items()}
        h = self._held
        if h is not None and h.name in objs:
            T = self.sim.T_map_tcp() @ h.T_tcp_obj
            objs[h.name]["T_map_obj"] = T
            objs[h.name]["centre"] = (T @ np.r_[0.0, 0.0, objs[h.name]["size"][2] / 2, 1.0])[:3]
            objs[h.name]["table"] = None
        return objs

    def tables(self) -> dict[str, dict]:
        return self.world.tables

    def spec(self, name: str):
        o = self.world.objects[name]
        return template_spec(o["category"], o["size"])

    def base_map(self):
        return self.world.base_map

    def collision_shapes(self) -> list[dict]:
        out = []
        for t in self.world.tables.values():
            out.extend(table_shapes(t))
        out.extend(map_obstacle_shapes(self.world.base_map, self.world.tables, self.world.points))
        for n, o in self.objects().items():  # containers' walls, for placing into them
            spec = self.spec(n)
            for k, g in enumerate(spec.geoms):
                sh = _geom_shape(g, o["T_map_obj"])
                if sh is not None:
                    out.append({"name": f"{n}/g{k}", "owner": n, "dynamic": True, **sh})
        return out

    def _liquid_ml(self, name: str) -> float:
        return float(self.world.liquid.get(name, 0.0))

    def _place_goals(self, name, on=None, inside=None, at=None, table=None):
        goals, point, touch = super()._place_goals(name, on, inside, at, table)
        ov = self.placement_override
        if ov is not None and ov.get("object") == name and (on or inside) in (ov.get("target"), None):
            T = np.asarray(ov["T_map_obj"], float)
            goals = [T] + [g for g in goals if np.linalg.norm(g[:3, 3] - T[:3, 3]) > 1e-6]
        return goals, point, touch

    def _poured(self, bottle: str, cup: str) -> None:
        """The robot cannot weigh the cup: after tilting the bottle to 140 deg and holding it there,
        it believes the bottle's whole content went into the cup (and the bottle is empty: carried on
        and put down, it need not be kept upright any more)."""
        liq = self.world.liquid
        liq[cup] = liq.get(cup, 0.0) + liq.get(bottle, 0.0)
        liq[bottle] = 0.0

    def _cup_ml(self, cup: str) -> float:
        return self._liquid_ml(cup)

    def _grasped_pose(self, name: str, T_tcp_obj: np.ndarray) -> np.ndarray:
        """Closing parallel fingers centres what they hold between them: the object's centre moves
        onto the fingers' midplane (TCP y = 0, y being the closing axis) whatever the perceived pose
        said; along the approach and the finger length the perceived offset stands. The world model
        follows (the object is where the hand holds it)."""
        o = self.world.objects[name]
        spec = self.spec(name)
        c = T_tcp_obj @ np.r_[spec.params.get("bbox_centre_x", 0.0), 0.0, o["size"][2] / 2, 1.0]
        T = np.asarray(T_tcp_obj, float).copy()
        T[1, 3] -= c[1]
        self.world.set_pose(name, self.sim.T_map_tcp() @ T)
        return T

    def _remeasure_hold(self) -> None:
        h = self._held
        if h is not None and self.sim.gripper_width() < EMPTY_GRIP_M:
            self._abort_hold()
            from tamma_lerobot.sim.tamma_room.oracle import OracleFailure

            raise OracleFailure("carry", h.name, "dropped: the fingers closed on nothing")

    def _holding(self, name: str, tol_m: float = 0.02) -> bool:
        return self.sim.gripper_width() >= EMPTY_GRIP_M


def _geom_shape(g, T_map_obj) -> dict | None:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    w, x, y, z = g.quat
    T[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    T[:3, 3] = g.pos
    T = np.asarray(T_map_obj, float) @ T
    if g.type == "box":
        return {"type": "box", "size": tuple(2 * float(v) for v in g.size[:3]), "T": T}
    if g.type == "cylinder":
        return {"type": "cylinder", "size": (float(g.size[0]), 2 * float(g.size[1])), "T": T}
    if g.type == "sphere":
        return {"type": "sphere", "size": (float(g.size[0]),), "T": T}
    return None
