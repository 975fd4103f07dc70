"""ORACLE task runner in the TaMMa room: ground-truth poses, the real navigation / arm planning /
physical grasping stack. Success is judged from the simulator state, never from the runner's own
bookkeeping. Nothing is teleported while a task runs (only in a test's setup, before it starts)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tamma_lerobot.sim.tamma_room.oracle import (
    POUR_SUCCESS_ML,
    TASK_KINDS,
    OracleFailure,
    oracle_runner,
    fits_inside,
    inside_spots,
    sample_tasks,
)


@pytest.fixture(scope="module")
def sim(room_sims):
    """The session's simulator (tests/conftest.py); every test here resets it first."""
    return room_sims.get("three_tables", seed=0, width=160, height=120)  # nothing is rendered


@pytest.fixture
def planner(panda_planner):
    return panda_planner


def _gt(sim) -> dict:
    return {o["name"]: o for o in sim.ground_truth_objects()}


def _bottom_in(sim, obj: str, container: str) -> bool:
    """Ground truth: the object's bottom centre lies inside the container's interior."""
    o = _gt(sim)
    Tc = o[container]["T_map_obj"]
    p = np.linalg.solve(Tc, np.r_[o[obj]["T_map_obj"][:3, 3] + [0, 0, 0.005], 1.0])[:3]
    return bool(sim.object_specs[container].interior.contains(p[None])[0])


def _check_result(res: dict) -> None:
    assert res["stage"] is None, res["message"]
    assert res["success"], res
    assert 0 < res["time_s"] < 300 and res["wall_s"] > 0
    assert res["max_track_err_rad"] < 0.02  # the servos follow the streamed trajectories


@pytest.mark.parametrize("names", [["sponge", "toy_car", "duck", "red_cube", "blue_cube"],
                                   ["red_cube", "green_cube", "blue_cube", "yellow_cube", "sponge", "toy_car"]])
def test_a_full_table_packs_into_the_basket(names):
    """Each object at the first spot ``inside_spots`` gives: every one fits inside the walls and
    keeps 1 cm from the others. The grid that reached only half-way to the walls left the corners
    empty and had no room for the fifth (sixth) object of these tables."""
    from tamma_lerobot.sim.tamma_room import objects as O
    from tamma_lerobot.sim.tamma_room import scene as S

    cat = O.catalogue()
    basket = cat["basket"]
    placed = []
    for name in names:
        spots = inside_spots(cat[name], basket, placed)
        assert spots, f"no room for {name} after {len(placed)} objects"
        x, y, a, (neg_gap, _) = spots[0]
        assert fits_inside(cat[name], basket, x, y, a) and -neg_gap >= 0.01
        P = S.place_polygon(cat[name].footprint, x, y, a)
        assert all(S.convex_gap(P, Q) >= 0.01 for Q in placed)
        placed.append(P)
    # the first object goes into a corner (within 3 cm of two walls), not the middle
    hx, hy = basket.interior.dims[:2]
    assert np.abs(placed[0][:, 0]).max() > hx - 0.03 and np.abs(placed[0][:, 1]).max() > hy - 0.03


def test_sample_tasks_are_cross_table(sim):
    sim.reset(0)
    objs = _gt(sim)
    rng = np.random.default_rng(0)
    for kind in TASK_KINDS:
        for t in sample_tasks(sim, rng, kind, n=5):
            assert t["kind"] == kind
            if kind == "tidy_up":
                assert objs[t["into"]]["table"] != t["table"]
                assert any(o["table"] == t["table"] and o["category"] in ("cube", "sponge", "toy")
                           for o in objs.values())
            else:
                assert objs[t["object"]]["table"] != objs[t["target"]]["table"], t
    with pytest.raises(ValueError):
        sample_tasks(sim, rng, "juggle")


@pytest.mark.slow  # the skills run end to end in the default suite through the policy tests
def test_pick_place_across_tables(sim, planner):
    """'Move the blue cup to the plate': the cup stands inside the plate on the other table."""
    sim.reset(0)
    before = _gt(sim)
    assert before["blue_cup"]["table"] != before["plate"]["table"]
    runner = oracle_runner(sim, planner=planner)
    res = runner.run({"kind": "pick_place", "object": "blue_cup", "target": "plate"})
    _check_result(res)
    after = _gt(sim)
    assert after["blue_cup"]["table"] == after["plate"]["table"] == before["plate"]["table"]
    assert _bottom_in(sim, "blue_cup", "plate")
    assert after["blue_cup"]["T_map_obj"][2, 2] > 0.95  # upright
    assert sim.is_stable() and sim.gripper_width() > 0.03 and runner.held is None
    assert not sim.objects_touching_robot()  # let go, as the env's success test reads it
    for name in before:  # nothing else was knocked off its table
        if name != "blue_cup":
            moved = after[name]["T_map_obj"][:3, 3] - before[name]["T_map_obj"][:3, 3]
            assert np.linalg.norm(moved) < 0.03, name


@pytest.mark.slow  # a stack runs through the same TaskRunner in test_tamma_policy (copied world)
def test_stack_cube_on_cube(sim, planner):
    sim.reset(0)
    before = _gt(sim)
    assert before["green_cube"]["table"] != before["blue_cube"]["table"]
    task = {"kind": "stack", "object": "green_cube", "target": "blue_cube"}
    res = oracle_runner(sim, planner=planner).run(task)
    _check_result(res)
    o = _gt(sim)
    top = o["blue_cube"]["T_map_obj"] @ [0, 0, o["blue_cube"]["size"][2], 1]
    a = o["green_cube"]["T_map_obj"]
    assert abs(a[2, 3] - top[2]) < 0.01  # resting on the blue cube's top face
    assert np.linalg.norm(a[:2, 3] - top[:2]) < 0.02
    assert sim.is_stable()


def test_walled_in_object_fails_with_a_clear_stage(sim, planner):
    """Set-up teleport (before the task): the cube goes on the floor under a table's middle, where
    the top walls it in from above. The runner says where it gave up and with what."""
    sim.reset(0)
    tab = next(t for t in sim.ground_truth_tables() if t["name"] == "table_0")
    T = np.eye(4)
    T[:3, 3] = (*tab["centre"], 0.0005)
    sim.teleport_object("red_cube", T)
    for _ in range(3):
        sim.step()
    runner = oracle_runner(sim, planner=planner, standoffs_m=(0.55, 0.75))
    with pytest.raises(OracleFailure) as e:
        runner.pick("red_cube")
    assert e.value.object == "red_cube" and e.value.stage in ("navigate", "grasp_plan")
    assert "red_cube" in str(e.value)
    assert runner.held is None
    res = runner.run({"kind": "stack", "object": "red_cube", "target": "blue_cube"})
    assert not res["success"] and res["stage"] == e.value.stage and "red_cube" in res["message"]
    with pytest.raises(OracleFailure, match="no such object"):
        runner.pick("teapot")


def test_a_put_down_where_the_hand_drives_is_refused(sim, planner):
    """A tall bottle set down under where the hand is in the driving pose (READY_Q, same base pose):
    the arm lets go and can never get home (the long task stopped so after pouring in 2 of 3 rooms).
    ``_blocks_home`` says so there, not 30 cm further out, and not for a spot the hand only passes."""
    from tamma_lerobot.planning import grasps as G
    from tamma_lerobot.sim.tamma_room.oracle import READY_Q, Held

    sim.reset(0)
    runner = oracle_runner(sim, planner=planner)
    o = _gt(sim)["bottle"]
    g = G.grasps("bottle", o["size"])[0]
    runner.held = Held("bottle", g, 0.06, np.linalg.inv(g.T_obj_tcp))
    runner._mirror()
    tcp = planner.fk(READY_Q)[:3, 3]
    under = np.eye(4)
    under[:3, 3] = (tcp[0], tcp[1], tcp[2] - o["size"][2] + 0.10)  # its top in the palm
    assert runner._blocks_home(o, under)
    out = under.copy()
    out[0, 3] += 0.30
    assert not runner._blocks_home(o, out)
    low = under.copy()
    low[2, 3] -= 0.15  # its top 5 cm below the fingertips
    assert not runner._blocks_home(o, low)
    assert "_placed" not in planner.objects()  # the probe leaves the planner's scene as it was
    runner.held = None


def test_a_pour_the_full_bottle_reaches_upright_comes_first(sim, planner):
    """The pour's start must be reachable from the carry pose with the full bottle upright: a start
    that no straight upright line reaches (pour rooms 104 and 108: RRT's paths there all tilted the
    bottle) goes after those that one does. Feasibility stubbed: the candidates differ by their
    start only, in the order they are generated."""
    from tamma_lerobot.planning import grasps as G
    from tamma_lerobot.planning.arm import PlanningFailed
    from tamma_lerobot.sim.tamma_room.oracle import Held

    sim.reset(0)
    runner = oracle_runner(sim, planner=planner)
    o = _gt(sim)["bottle"]
    g = next(c for c in G.grasps("bottle", o["size"]) if c.name.startswith("bottle/body") and c.name.endswith("pitch=0"))
    runner.held = Held("bottle", g, 0.06, np.linalg.inv(g.T_obj_tcp))
    made = []

    def ik(T, q_seed=None):
        made.append(np.full(7, 0.01 * (len(made) + 1)))  # candidate k starts at 0.01 k (rad)
        return made[-1]

    def lines_to(q0, T_goal=None, q_goal=None, upright=False, errors=None):
        if np.allclose(q_goal, made[0]):
            raise PlanningFailed("no IK at 29% of the line")
        return np.array([q0, q_goal])

    ik0 = planner.ik
    planner.ik = ik
    runner._chain = lambda q0, poses, step_m=0.005: np.array([q0, q0])
    runner._clear_of = lambda W, margin_m: True
    runner._lines_to = lines_to
    try:
        two = runner._pour_plans("green_mug", None, max_results=2)
        assert [p[1][0][0] for p in two] == pytest.approx([0.02, 0.03])  # the first start is skipped
        made.clear()
        every = runner._pour_plans("green_mug", None, max_results=64)
        assert len(every) == len(made) > 2 and every[-1][1][0][0] == pytest.approx(0.01)  # it comes last
    finally:
        planner.ik = ik0
        runner.held = None


def test_an_object_that_may_have_slid_in_the_hand_gets_more_clearance_first(sim, planner):
    """After a pour the bottle may have slid along the fingers (9 mm in long room 100, whose
    put-down then hit the pot's handle): the first RRT try keeps the planner's padding plus the
    held object's slack, the next ones the padding alone."""
    from tamma_lerobot.planning import grasps as G
    from tamma_lerobot.planning.arm import PlanningFailed
    from tamma_lerobot.sim.tamma_room.oracle import POUR_SLIP_M, Held

    sim.reset(0)
    runner = oracle_runner(sim, planner=planner)
    o = _gt(sim)["bottle"]
    g = next(c for c in G.grasps("bottle", o["size"]) if c.name.startswith("bottle/body"))
    asked = []

    def plan(q0, q1, timeout_s=None, seed=None, padding_m=None, **kw):
        asked.append(padding_m)
        raise PlanningFailed("stub")

    plan0 = planner.plan
    planner.plan = plan
    try:
        q = sim.arm_q()
        for slack, want in ((0.0, [planner.padding_m] * 2), (POUR_SLIP_M, [planner.padding_m + POUR_SLIP_M,
                                                                        planner.padding_m])):
            runner.held = Held("bottle", g, 0.06, np.linalg.inv(g.T_obj_tcp), slack_m=slack)
            asked.clear()
            with pytest.raises(OracleFailure):
                runner._plan_to(q, q_goal=q + 0.1)
            assert asked == pytest.approx(want)
    finally:
        planner.plan = plan0
        runner.held = None
    assert POUR_SLIP_M >= 0.009


def test_a_duck_held_across_its_body_stays_in_the_hand(room_sim):
    """Tidy-up room 107: the duck pinched across its round body crept out of the pads (the opening
    closed 7.5 mm in 20 s standing still, and it fell after ~35 s: every 6.5 m drive dropped it) while
    MuJoCo's friction was 10x softer than its normal forces; at IMPRATIO it holds."""
    from tamma_lerobot.sim.tamma_room import scene

    seed = 107
    with room_sim("three_tables", seed=seed, width=64, height=48) as s:
        s.reset(seed)
        assert s.model.opt.impratio == scene.IMPRATIO
        runner = oracle_runner(s)
        runner.pick("duck", purpose="deep")
        assert runner.held.grasp.name.startswith("toy/duck-body")
        w0 = s.gripper_width()
        for _ in range(200):  # 20 s
            s.step()
        assert w0 - s.gripper_width() < 0.003 and runner._holding("duck")


def test_a_bottle_for_the_basket_is_held_level_by_its_neck(sim):
    """Into a deep container the bottle is held by its neck (the hand stays above the rim), level:
    the 30-deg pitched neck grip closes its lower pad on the shoulder's cone and the bottle squeezed
    out while the base drove (long task room 101)."""
    sim.reset(0)
    runner = oracle_runner(sim)
    o = _gt(sim)["bottle"]
    deep = runner._grasp_candidates(o, "deep")
    assert len(deep) == 8 and all(g.name.startswith("bottle/neck/") and g.name.endswith("/pitch=0") for g in deep)
    assert any("pitch=30" in g.name for g in runner._grasp_candidates(o, "place"))
    # half-way up the neck (17.5-21 cm), not at 0.8 of the height (16.8 cm: the shoulder's cone)
    p = sim.object_specs["bottle"].params
    for g in deep:
        z = float(g.T_obj_tcp[2, 3])
        assert p["neck_z"] + 0.012 < z < p["height"] - 0.012, (g.name, z)
        assert g.object_width_m == pytest.approx(2 * (p["neck_inner_radius"] + 0.003))


@pytest.mark.slow
def test_pour_fills_the_mug(sim, planner):
    sim.reset(0)
    assert sim.liquid_in("bottle") == 300.0
    task = {"kind": "pour", "object": "bottle", "target": "green_mug"}
    res = oracle_runner(sim, planner=planner).run(task)
    _check_result(res)
    assert sim.liquid_in("green_mug") > POUR_SUCCESS_ML
    o = _gt(sim)
    assert o["bottle"]["table"] == o["green_mug"]["table"]  # put down beside the mug
    assert o["bottle"]["T_map_obj"][2, 2] > 0.95
    assert math.isclose(res["liquid_ml"], sim.liquid_in("green_mug"))


@pytest.mark.slow
def test_tidy_up_into_the_basket(sim, planner):
    sim.reset(1)
    todo = [n for n, o in _gt(sim).items()
            if o["table"] == "table_0" and o["category"] in ("cube", "sponge", "toy")]
    assert todo and _gt(sim)["basket"]["table"] != "table_0"
    task = {"kind": "tidy_up", "table": "table_0", "into": "basket"}
    res = oracle_runner(sim, planner=planner).run(task)
    _check_result(res)
    assert sorted(res["inside"]) == sorted(todo)
    assert all(_bottom_in(sim, n, "basket") for n in todo)


def test_a_carried_bottle_is_tucked_over_the_base(planner):
    """Dev pour room 407 (train families): the pour's level grip on the bottle, then the carry pose.
    Held out toward where it was grasped, the arm reached 0.29 m beyond the base's footprint and, the
    base turning in place beside a table, the elbow struck its top and the bottle dropped. Tucked
    behind the mount, the arm's frames (padded) and the bottle stay over the footprint, upright."""
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv
    from tamma_lerobot.robots.mobile_panda import geometry

    env = TammaRoomEnv(task="pour", layout="tables_3", width=96, height=72, scan_views=0, room_views=0,
                       objects="families", object_split="train", noise=False, rig="test_tucked_carry")
    try:
        env.reset(seed=407)
        sim, name = env.sim, env.task["object"]
        runner = oracle_runner(sim, planner=planner)
        runner.pick(name, "pour")
        assert runner.held is not None and sim.gripper_width() > 0.05
        assert runner._beyond_base_m(sim.arm_q(), runner.objects()[name]["size"]) <= 0
        o = next(g for g in sim.ground_truth_objects() if g["name"] == name)
        x, y, th = sim.base_pose()
        assert math.hypot(o["centre"][0] - x, o["centre"][1] - y) + o["size"][0] / 2 < geometry.BASE_RADIUS_M
        assert o["T_map_obj"][2, 2] > 0.99 and o["T_map_obj"][2, 3] > 0.9  # upright, above the tables
    finally:
        env.close()
