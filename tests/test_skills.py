"""The task-execution layer on its own: ``skills.TaskRunner`` runs a pick & place with a fake
mobile Panda (kinematic: the joints reach their targets, the base integrates its velocity, the
fingers stop on whatever is between them) in a hand-built world, with no simulator in the process.

Run in a fresh interpreter so that ``sys.modules`` shows what the layer imports: neither MuJoCo nor
``tamma_lerobot.sim`` may be there."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


class FakeMobilePanda:
    """A ``skills.MobileManipulator`` without physics. ``objects()`` gives the objects that can be
    between the fingers (the world's view: a held one moves with the hand)."""

    control_period_s = 0.1

    def __init__(self, objects, base_pose=(0.0, 0.0, 0.0)):
        from tamma_lerobot.robots.mobile_panda import assets
        from tamma_lerobot.robots.mobile_panda.kinematics import PandaKinematics

        self.objects = objects
        self.kin = PandaKinematics()
        self.q = np.array(assets.READY_Q, float)
        self.q_cmd = self.q.copy()
        self.grip, self.grip_cmd = 0.08, 0.08
        self.pose = np.array(base_pose, float)
        self.vw = (0.0, 0.0)
        self.steps = 0
        self.odometry_m = 0.0
        self.prev_q = self.q.copy()
        self.empty_closes = 0  # closes of the gripper that find nothing, whatever is there

    @property
    def time_s(self) -> float:
        return self.steps * self.control_period_s

    def arm_q(self):
        return self.q.copy()

    def set_arm_target(self, q):
        self.q_cmd = np.asarray(q, float).copy()
        return self.q_cmd

    def T_map_tcp(self):
        return self.kin.T_map_tcp(tuple(self.pose), self.q)

    def arm_contacts(self):
        return []

    def gripper_width(self):
        return self.grip

    def set_gripper(self, width_m):
        self.grip_cmd = float(np.clip(width_m, 0.0, 0.08))
        return self.grip_cmd

    def base_pose(self):
        return tuple(float(v) for v in self.pose)

    def set_base_velocity(self, v, w):
        self.vw = (float(np.clip(v, -1, 1)), float(np.clip(w, -1, 1)))
        return self.vw

    def is_stable(self):
        return float(np.abs(self.q - self.prev_q).max()) < 2e-4

    def _between_fingers(self) -> float:
        """The width of the object between the fingers (its box across the closing axis, TCP y), 0 if none."""
        T_tcp_map = np.linalg.inv(self.T_map_tcp())
        for o in self.objects().values():
            p = (T_tcp_map @ np.r_[o["centre"], 1.0])[:3]
            R = (T_tcp_map @ o["T_map_obj"])[:3, :3]
            across = float(np.abs(R[1]) @ np.asarray(o["size"]))
            if abs(p[0]) < 0.03 and abs(p[2]) < 0.04 and abs(p[1]) < across / 2 + 0.01:
                return across
        return 0.0

    def step(self):
        dt = self.control_period_s
        self.prev_q = self.q.copy()
        self.q = self.q_cmd.copy()
        x, y, yaw = self.pose
        v, w = self.vw
        self.pose = np.array([x + v * math.cos(yaw) * dt, y + v * math.sin(yaw) * dt, yaw + w * dt])
        self.odometry_m += abs(v) * dt
        g = self.grip + float(np.clip(self.grip_cmd - self.grip, -0.1 * dt, 0.1 * dt))
        if g < self.grip:  # closing: the fingers stop on what is between them
            if self.empty_closes:  # as if the object had been elsewhere: the fingers close on air
                g = max(g, 0.0)
                if g == 0.0:
                    self.empty_closes -= 1
            else:
                g = max(g, self._between_fingers())
        self.grip = g
        self.steps += 1


def _table(name, x, y, size=(0.8, 0.6), height=0.75) -> dict:
    return {"name": name, "kind": "table", "centre": (x, y), "size": size, "height": height, "yaw": 0.0,
            "surfaces": [{"name": "top", "centre": (x, y), "size": size, "height": height, "yaw": 0.0,
                          "clearance": 1.0}]}


def hand_built_world():
    """Two tables 2.6 m apart in a 6 x 6 m room; a 5 cm cube on one, a plate on the other."""
    from tamma_lerobot.geometry.transforms import pose
    from tamma_lerobot.objects.categories import category_template, use_templates
    from tamma_lerobot.planning.navigation import OccupancyGrid
    from tamma_lerobot.policies.tamma.world import WorldModel

    use_templates("family")  # a robot's templates: the catalogue is the simulator's, not loaded here
    tables = {"table_a": _table("table_a", 1.3, 0.0), "table_b": _table("table_b", -1.3, 0.0)}
    objects = {}
    for name, cat, table, xy in (("red_cube", "cube", "table_a", (1.1, 0.05)), ("plate", "plate", "table_b", (-1.1, 0.0))):
        spec = category_template(cat)
        T = pose(xy[0], xy[1], 0.75)
        objects[name] = {"name": name, "category": cat, "colour": spec.colour, "size": tuple(spec.size),
                         "T_map_obj": T, "centre": (T @ np.r_[0.0, 0.0, spec.size[2] / 2, 1.0])[:3],
                         "table": table, "surface": "top"}
    res = 0.05
    occ = np.zeros((120, 120), bool)  # 6 x 6 m from (-3, -3)
    occ[:2], occ[-2:], occ[:, :2], occ[:, -2:] = True, True, True, True  # walls
    xs = -3.0 + (np.arange(120) + 0.5) * res
    for t in tables.values():
        (cx, cy), (sx, sy) = t["centre"], t["size"]
        occ[np.ix_(np.abs(xs - cy) < sy / 2, np.abs(xs - cx) < sx / 2)] = True
    grid = OccupancyGrid(occ, (-3.0, -3.0), res)
    return WorldModel(objects=objects, tables=tables, base_map=grid)


class _View:
    """What the fake robot's wrist camera returns: where the hand was when it was taken."""

    def __init__(self, T_map_tcp):
        self.T_map_tcp = T_map_tcp


def main(empty_closes: int = 0, grasp_retries: int = 1, belief_off_m: float = 0.0, look: bool = True,
         blind_looks: int = 0) -> None:
    """Run the pick & place; print what happened and what was imported, as JSON. ``empty_closes``:
    that many closes of the gripper miss the object. ``belief_off_m``: the world model believes the
    cube and the plate that far (along +x) from where they are; a look (``wrist_view`` + the world's
    ``look``, a perfect one here) finds them where they are; the first ``blind_looks`` looks find
    nothing."""
    import copy

    from tamma_lerobot.policies.tamma.world import PerceivedWorld, perceived_runner
    from tamma_lerobot.skills import MobileManipulator, World

    model = hand_built_world()
    truth = copy.deepcopy(model.objects)
    for n in ("red_cube", "plate"):
        T = model.objects[n]["T_map_obj"].copy()
        T[0, 3] += belief_off_m
        model.set_pose(n, T)
    looks = []

    class PerfectLook(PerceivedWorld):
        def look(self, name, view):
            assert isinstance(view, _View)
            looks.append({"name": name, "hand_above_m": float(view.T_map_tcp[2, 3] - 0.75)})
            if len(looks) <= blind_looks:
                return {"found": False, "why_not": "blind"}
            moved = float(np.linalg.norm(self.model.objects[name]["T_map_obj"][:3, 3] - truth[name]["T_map_obj"][:3, 3]))
            self.model.set_pose(name, truth[name]["T_map_obj"])
            return {"found": True, "moved_mm": 1000 * moved}

    # the fingers close on what is really there (a held object is where the hand holds it)
    robot = FakeMobilePanda(lambda: {n: (o if runner.held is not None and runner.held.name == n else truth[n])
                                     for n, o in runner.world.objects().items()})
    robot.empty_closes = empty_closes
    robot.wrist_view = lambda: _View(robot.T_map_tcp())
    runner = perceived_runner(robot, model, grasp_retries=grasp_retries, look=look)
    runner.world = PerfectLook(model, robot)
    res = runner.run({"kind": "pick_place", "object": "red_cube", "target": "plate"})
    T = model.objects["red_cube"]["T_map_obj"]
    print(json.dumps({
        "success": bool(res["success"]), "stage": res["stage"], "message": res["message"],
        "cube_xyz": [float(v) for v in T[:3, 3]], "plate_xyz": [float(v) for v in model.objects["plate"]["T_map_obj"][:3, 3]],
        "protocols": [isinstance(robot, MobileManipulator), isinstance(runner.world, World)],
        "odometry_m": robot.odometry_m, "steps": robot.steps, "empty_grasps": res["empty_grasps"],
        "looks": res["looks"], "seen_from": looks,
        "modules": sorted(m for m in sys.modules if m == "mujoco" or m.startswith(("mujoco.", "tamma_lerobot.sim",
                                                                                     "metaworld", "tamma_lerobot.envs")))}))


def test_task_runner_does_a_pick_and_place_with_a_fake_robot_and_no_simulator():
    out = subprocess.run([sys.executable, "-c", f"import sys; sys.path.insert(0, {str(ROOT / 'tests')!r}); "
                          "import test_skills; test_skills.main()"],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    rep = json.loads(out.stdout.strip().splitlines()[-1])
    assert rep["modules"] == [], rep["modules"]  # no MuJoCo, no simulator, no env
    assert rep["protocols"] == [True, True]
    assert rep["success"], rep
    cube, plate = np.array(rep["cube_xyz"]), np.array(rep["plate_xyz"])
    assert np.hypot(*(cube[:2] - plate[:2])) < 0.08 and cube[2] > plate[2]  # on the plate, not beside it
    assert rep["odometry_m"] > 1.5  # it drove to the cube's table, then to the plate's (~2 m apart)


def _run_main(*args) -> dict:
    out = subprocess.run([sys.executable, "-c", f"import sys; sys.path.insert(0, {str(ROOT / 'tests')!r}); "
                          f"import test_skills; test_skills.main{args!r}"],
                         capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_grasp_that_closes_on_nothing_is_retried_once_with_the_next_grasp():
    rep = _run_main(1, 1)
    assert rep["success"], rep
    assert len(rep["empty_grasps"]) == 1 and rep["empty_grasps"][0]["closed_mm"] == 0.0
    rep = _run_main(2, 1)  # one retry only: two misses end it at the grasp, naming both grasps tried
    assert not rep["success"] and rep["stage"] == "grasp" and "nothing between them" in rep["message"]
    assert "2 grasps tried" in rep["message"]


def test_a_look_before_the_grasp_and_the_place_finds_what_the_belief_misplaced():
    """The world model has the cube and the plate 5 cm from where they are (without a look the
    fingers close on nothing, and the retry trusts the same belief). The runner looks at the cube
    from above the table before the grasp and at the plate before the place, the world moves its
    belief, and the pick & place succeeds with the cube on the real plate."""
    rep = _run_main(0, 1, 0.05, True)
    assert rep["success"], rep
    assert [(x["object"], x["why"]) for x in rep["looks"]] == [("red_cube", "grasp"), ("plate", "place")]
    assert all(abs(x["moved_mm"] - 50.0) < 0.5 for x in rep["looks"])
    assert all(s["hand_above_m"] > 0.2 for s in rep["seen_from"])  # looked from above the table, not from home
    cube, plate = np.array(rep["cube_xyz"]), np.array(rep["plate_xyz"])
    assert np.hypot(*(cube[:2] - plate[:2])) < 0.08 and rep["empty_grasps"] == []


def test_a_grasp_that_closed_on_nothing_looks_again_before_the_retry():
    """Dev tidy-up room 508: the look before the grasp did not find the cube (90 mm off), both
    grasps went to the same belief and closed on nothing. A grasp verified empty is followed by a
    look from where the hand backed out, and the retry goes where that look found the object."""
    rep = _run_main(0, 1, 0.05, True, 1)  # the first look finds nothing
    assert rep["success"], rep
    assert [(x["object"], x["why"], x["found"]) for x in rep["looks"]] == [
        ("red_cube", "grasp", False), ("red_cube", "regrasp", True), ("plate", "place", True)]
    assert len(rep["empty_grasps"]) == 1


def test_ground_truth_and_perceived_worlds_follow_the_same_protocol():
    """Both worlds the runner is given, and both robots, provide every protocol member."""
    from tamma_lerobot.policies.tamma.executor import RobotProxy
    from tamma_lerobot.policies.tamma.world import PerceivedWorld
    from tamma_lerobot.robots.mobile_panda.manipulator import RobotManipulator, StateManipulator
    from tamma_lerobot.sim.tamma_room.world import GroundTruthWorld
    from tamma_lerobot.skills import MobileManipulator, World

    for cls in (PerceivedWorld, GroundTruthWorld):
        missing = [m for m in World.__protocol_attrs__ if not hasattr(cls, m)]
        assert not missing, (cls.__name__, missing)
    for cls in (RobotProxy, RobotManipulator, StateManipulator):
        missing = [m for m in MobileManipulator.__protocol_attrs__ if m != "control_period_s" and not hasattr(cls, m)]
        assert not missing, (cls.__name__, missing)


def test_a_retry_after_an_empty_grasp_tries_another_grasp_family_first():
    """Two rim pinches of a held-out test cup closed on nothing in a row (both rest on the same
    perceived rim); after one, a grasp around the body comes first, and with no other family left the
    untried grasps keep their rank."""
    from types import SimpleNamespace

    from tamma_lerobot.planning.grasps import cup_grasps
    from tamma_lerobot.skills.runner import grasp_family, retry_order

    names = [g.name for g in cup_grasps((0.07, 0.07, 0.09))]
    rims, sides = [n for n in names if n.startswith("cup/rim")], [n for n in names if n.startswith("cup/side")]
    assert rims and sides and grasp_family(rims[0]) == "cup/rim" and grasp_family(sides[0]).startswith("cup/side")
    ranked = [SimpleNamespace(grasp=SimpleNamespace(name=n)) for n in rims[:3] + sides[:2]]
    order = [r.grasp.name for r in retry_order(ranked, [rims[0]])]
    assert order == sides[:2] + rims[1:3]
    assert [r.grasp.name for r in retry_order(ranked[:3], [rims[0]])] == rims[1:3]
    assert [r.grasp.name for r in retry_order(ranked, [])] == rims[:3] + sides[:2]


def test_an_object_no_grasp_fits_ends_the_task_saying_so_before_the_robot_moves():
    """A block estimated wider than the hand can take (dev tidy-up room 504: a toy car's template
    came out 76 mm across, over the 75 mm a grasp allows) ends the pick with a sentence naming its
    size and the hand's opening, not "no grasp from any base pose", and the base never moves."""
    from tamma_lerobot.policies.tamma.world import perceived_runner

    model = hand_built_world()
    T = model.objects["red_cube"]["T_map_obj"]
    model.objects["red_cube"].update(size=(0.09, 0.09, 0.05), centre=(T @ np.r_[0.0, 0.0, 0.025, 1.0])[:3])
    robot = FakeMobilePanda(lambda: model.objects)
    runner = perceived_runner(robot, model, grasp_retries=1, look=False)
    res = runner.run({"kind": "pick_place", "object": "red_cube", "target": "plate"})
    assert not res["success"] and res["stage"] == "grasp_plan", res
    assert "no grasp fits it: a cube estimated 90 x 90 x 50 mm, and the hand opens 80 mm" in res["message"], res["message"]
    assert robot.odometry_m == 0.0


def test_a_bottle_put_down_to_look_keeps_clear_of_the_cup_it_is_about_to_pour_into():
    """Dev pour room 401: the bottle, put down so that the wrist camera could see the cup, was set
    10 cm from a cup believed 6 cm off, and knocked it over. Spots for a set-down keep the cup's
    believed-position spread on top of the usual gap, and stay off the camera's line to it; once a
    look has found the cup, its spread is a look's and spots may come near again."""
    from tamma_lerobot.geometry.polygons import convex_gap, place_polygon, segment_point_distance
    from tamma_lerobot.geometry.transforms import pose
    from tamma_lerobot.objects.categories import category_template
    from tamma_lerobot.policies.tamma.world import LOCATED_SPREAD_M, perceived_runner
    from tamma_lerobot.robots.mobile_panda import geometry
    from tamma_lerobot.skills.placement import free_spots

    model = hand_built_world()
    base = (0.35, 0.0, 0.0)  # facing table_a (x 0.9-1.7) from its -x side
    xy_arm = geometry.T_map_arm(base)[:2, 3]
    ahead = xy_arm + [0.45, 0.0]  # where the arm puts things down without driving
    for name, cat, xy in (("cup", "cup", ahead + [0.08, 0.0]), ("bottle", "bottle", (1.5, 0.2))):
        spec = category_template(cat)
        T = pose(float(xy[0]), float(xy[1]), 0.75)
        model.objects[name] = {"name": name, "category": cat, "colour": "blue", "size": tuple(spec.size),
                               "T_map_obj": T, "centre": (T @ np.r_[0.0, 0.0, spec.size[2] / 2, 1.0])[:3],
                               "table": "table_a", "surface": "top"}
    del model.objects["red_cube"]
    robot = FakeMobilePanda(lambda: {}, base_pose=base)
    runner = perceived_runner(robot, model)
    spread = runner.position_spread_m("cup")
    assert spread == runner.world.look_radius_m > 0.1  # known from the scan alone: two stations' spread

    cup = runner.objects()["cup"]
    P_cup = place_polygon(runner.spec("cup").footprint, *cup["T_map_obj"][:2, 3], 0.0)
    fp = runner.spec("bottle").footprint
    gap = lambda p: convex_gap(place_polygon(fp, p[0], p[1], 0.0), P_cup)  # noqa: E731
    plain = runner._spots_before_arm("table_a", "bottle")
    assert gap(plain[0]) < 0.03 + spread  # the spot nearest the arm's reach is right by the cup
    spots = runner._spots_before_arm("table_a", "bottle", clear_of="cup", n=4)
    assert len(spots) == 4
    for p in spots:
        assert gap(p) >= 0.03 + spread - 1e-9
        assert float(segment_point_distance(xy_arm, cup["T_map_obj"][:2, 3], p)[0]) >= spread  # off the camera's line
    assert float(np.linalg.norm(spots[0] - ahead)) < 0.5  # still within the arm's reach

    runner.world._located_odo_m["cup"] = runner.world.odometer_m()  # as World.look does when it finds it
    assert runner.position_spread_m("cup") == LOCATED_SPREAD_M
    near = runner._spots_before_arm("table_a", "bottle", clear_of="cup", n=1)[0]
    assert gap(near) < 0.03 + spread

    try:
        free_spots(model.tables["table_a"], runner.objects(), runner.spec, "bottle", keep_m={"cup": -0.01})
    except ValueError as err:
        assert "keep_m" in str(err)
    else:
        raise AssertionError("a negative distance to keep was accepted")


def test_a_pour_s_set_down_tries_the_pouring_station_before_driving():
    """Dev pour room 409: the bottle could not be put down at the first spot from the pouring station,
    so the base drove 2.6 m to put it down, looked at the cup there, and drove 2.4 m back to pour,
    its localisation drifting in between. The set-down tries every spot from where the base stands
    first (``place(drive=False)``), driving only when none takes it."""
    from tamma_lerobot.skills import SkillFailure
    from tamma_lerobot.skills.runner import TaskRunner

    calls = []

    class Probe(TaskRunner):
        def __init__(self):  # only what _set_down_to_look uses
            self.looked = []

        def objects(self):
            return {"cup": {"table": "t"}}

        def _spots_before_arm(self, table, name, clear_of=None, n=6):
            assert clear_of == "cup"
            return [np.array([float(k), 0.0]) for k in range(n)]

        def place(self, name=None, on=None, inside=None, at=None, table=None, drive=True):
            calls.append((float(at[0]), drive))
            if not drive or at[0] < 1.0:
                raise SkillFailure("place_plan", name, "no reachable placement")
            return {}

        def _log(self, stage, msg):
            pass

        def _look(self, name, why, detailed=()):
            self.looked.append(name)
            return True

    r = Probe()
    assert r._set_down_to_look("bottle", "cup")
    assert calls == [(0.0, False), (1.0, False), (2.0, False), (3.0, False), (0.0, True), (1.0, True)]
    assert r.looked == ["cup"]


def test_a_new_base_pose_keeps_the_arm_s_reach_for_where_the_look_may_find_the_object():
    """Dev stack room 613: the base drove to a pose 0.88 m from the cube to stack on, from which the
    placement was just reachable for the believed cube; the look there found it 21 mm farther, and no
    placement was left. A new base pose is first sought from which the solution holds also with the
    object its position spread farther away; only where none does, one that holds for the belief."""
    from tamma_lerobot.skills import SkillFailure
    from tamma_lerobot.skills.runner import TaskRunner

    point = np.array([0.0, 0.0, 0.7])
    reach = 0.8  # the arm's reach in this probe, from the base's centre

    class Probe(TaskRunner):
        def __init__(self, candidates, spread):
            self.candidates, self.spread, self.held, self.driven, self.logged = candidates, spread, None, [], []
            self.pose = (3.0, 0.0, math.pi)

        def navigate_to_reach(self, p, feasible=None, what=None, avoid=(), stay=None):
            if (stay or feasible)(self.pose) and np.hypot(*(np.asarray(p[:2]) - self.pose[:2])) < 1.0:
                return self.pose
            for c in self.candidates:  # base_pose_for's order: the first that passes
                if feasible(c):
                    self.driven.append(c)
                    self.pose = c
                    return c
            err = SkillFailure("navigate", what, "no base pose from which the arm can do it")
            err.arm_check = True
            raise err

        def position_spread_m(self, name):
            assert name == "cube"
            return self.spread

        def _log(self, stage, msg):
            self.logged.append(msg)

    def solve(p, n):
        return [1] if p is None or np.hypot(*(point[:2] - np.asarray(p[:2]))) <= reach else []

    far, near = (0.78, 0.0, math.pi), (0.0, 0.55, -math.pi / 2)
    for spread, candidates, chosen in ((0.113, [far, near], near), (0.0, [far, near], far), (0.113, [far], far)):
        r = Probe(candidates, spread)
        assert r._reach(point, solve, 1, "held", "place_plan", "no reachable placement", about="cube") == [1]
        assert r.driven == [chosen], (spread, candidates, r.driven)
    r = Probe([far, near], 0.113)
    r.pose = far  # already standing where the belief is reachable: it stays
    r._reach(point, solve, 1, "held", "place_plan", "no reachable placement", about="cube")
    assert r.driven == []
    r = Probe([(1.5, 0.0, math.pi)], 0.113)  # nothing reaches it: the stage's error, from any base pose
    with pytest.raises(SkillFailure, match="no reachable placement from any base pose"):
        r._reach(point, solve, 1, "held", "place_plan", "no reachable placement", about="cube")


def test_a_placement_out_of_reach_from_8_cm_above_comes_down_from_4_cm():
    """Dev stack room 613: the cube to stack on stood 0.75 m from the arm's mount across a wide
    table, and the pre-place 8 cm above the placement was out of reach from every base pose while the
    placement was not. The shorter approach is tried only where the first gives nothing."""
    import contextlib
    import types

    from tamma_lerobot.planning.arm import UnreachablePose
    from tamma_lerobot.skills import runner as R

    class Planner:
        finger_width_m = 0.05

        def __init__(self, top):
            self.top = top

        def ik(self, T, q_seed=None, restarts=None):
            if T[2, 3] > self.top:
                raise UnreachablePose("beyond the probe's reach", T, "out_of_reach")
            return np.full(7, T[2, 3])

        def in_collision(self, q):
            return False

        def allowing(self, *a):
            return contextlib.nullcontext()

    class Probe(R.TaskRunner):
        def __init__(self, top):
            self.planner = Planner(top)
            self.held = types.SimpleNamespace(name="cube", width_m=0.04,
                                              grasp=types.SimpleNamespace(T_obj_tcp=np.eye(4), pregrasp_m=0.08))
            self.robot = types.SimpleNamespace(arm_q=lambda: np.zeros(7))

        def _mirror(self, base_pose=None, detailed=()):
            pass

        def _T_arm_map(self, base_pose=None):
            return np.eye(4)

        def objects(self):
            return {"cube": {}}

        def _timed(self, f, *a, **k):
            return f(*a, **k)

        def _blocks_home(self, o, T):
            return False

    goal = np.eye(4)
    goal[2, 3] = 0.70
    assert R.PLACE_APPROACH_M[0] > R.PLACE_APPROACH_M[1] > 0
    for top, approach in ((0.79, R.PLACE_APPROACH_M[0]), (0.75, R.PLACE_APPROACH_M[1])):
        (_, _, poses, q_pre, q_pl), = Probe(top)._place_solutions([goal], None, 1)
        assert poses["preplace"][2, 3] - poses["place"][2, 3] == pytest.approx(approach)
    assert Probe(0.72)._place_solutions([goal], None, 1) == []  # neither: nothing


def test_a_look_that_sent_the_base_elsewhere_is_repeated_where_it_stops():
    """Dev tidy-up room 505: the look found a cube 72 mm off, nothing was graspable from the stand, the
    base drove 3 m, and the grasp went by the first look (the drive had changed the localisation
    error it measured; the hand struck a bottle beside the cube). ``_look_solve`` looks again where
    the base stopped and solves from there; a look that moves nothing leaves the caller's stand."""
    from tamma_lerobot.skills.runner import TaskRunner

    calls = []

    class Stub(TaskRunner):
        def __init__(self, moves, from_stand):
            self.moves, self.from_stand = list(moves), list(from_stand)

        def _look(self, name, why, detailed=()):
            calls.append(("look", name))
            return self.moves.pop(0)

        def _reach(self, point, solve, n, what, stage, message, tries=3, about=None):
            calls.append(("drive", tuple(point)))
            return ["after the drive"]

        def _log(self, *a):
            pass

    belief = {"x": 0.0}

    def make():
        belief["x"] += 1.0  # the world as the look left it
        return (belief["x"], 0.0, 0.0), lambda p, n: [f"from the stand, belief {belief['x']}"] if runner.from_stand.pop(0) else []

    runner = Stub(moves=[True, True], from_stand=[False, True])
    assert runner._look_solve("cube", "grasp", make, 4, "cube", "grasp_plan", "none") == ["from the stand, belief 2.0"]
    assert calls == [("look", "cube"), ("drive", (1.0, 0.0, 0.0)), ("look", "cube")]
    calls.clear()
    runner = Stub(moves=[True, False], from_stand=[False])  # the second look finds it where it was
    assert runner._look_solve("cube", "grasp", make, 4, "cube", "grasp_plan", "none") == ["after the drive"]
    assert [c[0] for c in calls] == ["look", "drive", "look"]
    calls.clear()
    runner = Stub(moves=[False], from_stand=[])
    assert runner._look_solve("cube", "grasp", make, 4, "cube", "grasp_plan", "none") is None
    assert calls == [("look", "cube")]
