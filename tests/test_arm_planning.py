"""Panda arm planning (pinocchio + coal + ruckig) against geometric truth: IK by FK round trips,
collisions by constructed configurations, paths by dense re-checking, trajectories by sampling."""

import math

import numpy as np
import pytest

from tamma_lerobot.planning import grasps as G
from tamma_lerobot.planning.arm import (
    ACCELERATION_LIMITS,
    JointPath,
    PandaPlanner,
    PlanningFailed,
    UnreachablePose,
    arm_from_map,
)
from tamma_lerobot.robots.mobile_panda import assets, geometry

READY = np.array(assets.READY_Q)
DOWN = np.diag([1.0, -1.0, -1.0])  # TCP pointing down, as at READY_Q
TABLE_Z = 0.74 - geometry.BASE_HEIGHT_M  # table top in the arm frame: a 0.74 m table (the sim room's)
FOLDED = np.array([0.0, -0.3, 0.0, -3.0, 0.0, 0.3, 0.785])  # elbow shut: the hand hits link 2


def pose(x, y, z, R=DOWN):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [x, y, z]
    return T


def rot_err_deg(A, B):
    return math.degrees(math.acos(np.clip((np.trace(A[:3, :3].T @ B[:3, :3]) - 1) / 2, -1, 1)))


@pytest.fixture(scope="module")
def shared_planner():
    return PandaPlanner()


@pytest.fixture
def planner(shared_planner):
    p = shared_planner
    p.detach()
    p.clear()
    p.finger_width_m = geometry.GRIPPER_MAX_WIDTH_M
    yield p
    p.detach()
    p.clear()


def test_ik_round_trip_on_reachable_poses(planner):
    rng = np.random.default_rng(3)
    n = 0
    while n < 8:
        q = rng.uniform(planner.low, planner.high)
        if planner.in_collision(q):
            continue
        T = planner.fk(q)
        q2 = planner.ik(T, q_seed=READY)
        T2 = planner.fk(q2)
        assert np.linalg.norm(T2[:3, 3] - T[:3, 3]) < 1e-3
        assert rot_err_deg(T2, T) < 0.5
        assert planner.within_limits(q2) and not planner.in_collision(q2)
        n += 1


def test_ik_far_pose_is_unreachable(planner):
    with pytest.raises(UnreachablePose, match="out of reach") as e:
        planner.ik(pose(2.0, 0.0, 0.3))
    assert e.value.reason == "out_of_reach"


def test_ik_pose_inside_obstacle_is_only_in_collision(planner):
    planner.add_box("block", (0.3, 0.3, 0.3), pose(0.5, 0.0, 0.0, np.eye(3)))
    with pytest.raises(UnreachablePose, match="only in collision") as e:
        planner.ik(pose(0.5, 0.0, 0.05), restarts=3)
    assert e.value.reason == "in_collision"
    assert any("block" in p for p in e.value.pairs)
    assert planner.ik(pose(0.5, 0.0, 0.05), collision_free=False, restarts=3) is not None


def test_collision_truth(planner):
    assert not planner.in_collision(READY)
    assert planner.min_distance(READY) > 0
    # self-collision of a folded arm, found as a robot-robot pair
    pairs = planner.collision_pairs(FOLDED)
    assert pairs and all(a.startswith("panda_") and b.startswith("panda_") for a, b in pairs)
    assert planner.min_distance(FOLDED) <= 0
    # a box around the hand
    T_tcp = planner.fk(READY)
    planner.add_box("crate", (0.12, 0.25, 0.1), pose(*T_tcp[:3, 3], np.eye(3)))
    assert planner.in_collision(READY)
    assert ("panda_hand", "crate") in planner.collision_pairs(READY)
    planner.remove("crate")
    assert not planner.in_collision(READY)
    # the base is always there (clear() keeps it): reaching down behind the arm hits it
    planner.clear()
    behind = np.array([2.8, 1.5, 0.0, -1.5, 0.0, 1.5707, 0.785398])
    assert ("panda_hand", "base") in planner.collision_pairs(behind)
    with pytest.raises(ValueError, match="always"):
        planner.remove("base")


def test_convex_hull_agrees_with_the_primitive(planner):
    """The convex-hull path (objects from vertices) against coal's analytic box, on configurations
    around a box in front of the arm; and a sphere's distance against the analytic one."""
    size, T_box = (0.2, 0.3, 0.25), pose(0.35, 0.05, 0.35, np.eye(3))
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * np.array(size) / 2
    rng = np.random.default_rng(5)
    qs = [READY + rng.normal(0, 0.6, 7) for _ in range(40)]
    qs = [np.clip(q, planner.low, planner.high) for q in qs]
    def hits():
        return [any("obj" in p for p in planner.collision_pairs(q)) for q in qs]

    planner.add_box("obj", size, T_box)
    ref = hits()
    planner.add_convex("obj", corners, T_box)
    assert hits() == ref
    assert 5 < sum(ref) < 35  # both outcomes were exercised
    planner.clear()
    # a sphere 10 cm straight below the closed fingertips (TCP +z at READY_Q points down)
    planner.finger_width_m = 0.0
    T_tcp = planner.fk(READY)
    tips = T_tcp[:3, 3] + T_tcp[:3, 2] * G.FINGERTIP_PAST_TCP_M
    planner.add_sphere("ball", 0.02, pose(*(tips + T_tcp[:3, 2] * 0.12), np.eye(3)))
    d, pair = planner.min_distance(READY, with_pair=True)
    assert "ball" in pair and abs(d - 0.1) < 1e-3


def test_map_frame_helper():
    T_map_arm = geometry.T_map_arm((1.0, -2.0, 0.7))
    T_arm_obj = pose(0.5, 0.1, -0.3, np.eye(3))
    np.testing.assert_allclose(arm_from_map(T_map_arm @ T_arm_obj, T_map_arm), T_arm_obj, atol=1e-12)


@pytest.fixture
def wall_problem(planner):
    planner.add_box("table", (0.6, 1.2, 0.05), pose(0.65, 0.0, TABLE_Z - 0.025, np.eye(3)))
    qa = planner.ik(pose(0.5, -0.3, TABLE_Z + 0.2))
    qb = planner.ik(pose(0.5, 0.3, TABLE_Z + 0.2))
    planner.add_box("wall", (0.3, 0.05, 0.6), pose(0.5, 0.0, TABLE_Z + 0.3, np.eye(3)))
    return planner, qa, qb


def test_plan_around_box_and_dense_trajectory_check(wall_problem):
    planner, qa, qb = wall_problem
    straight = JointPath(np.array([qa, qb])).interpolate(0.02)
    assert any(planner.in_collision(q) for q in straight)  # the direct move goes through the wall
    path = planner.plan(qa, qb, timeout_s=20.0)
    np.testing.assert_allclose(path.waypoints[0], qa)
    np.testing.assert_allclose(path.waypoints[-1], qb)
    assert path.length() <= path.raw_length() + 1e-9
    assert all(not planner.in_collision(q) for q in path.interpolate(0.02))
    traj = planner.time_parameterize(path)
    assert planner.check_trajectory(traj, dt=0.005) is None
    np.testing.assert_allclose(traj.sample(0.0)[0], qa, atol=1e-9)
    np.testing.assert_allclose(traj.sample(traj.duration)[0], qb, atol=1e-9)
    # plan_to_pose ends at the pose
    to_pose = planner.plan_to_pose(qa, planner.fk(qb), timeout_s=20.0)
    np.testing.assert_allclose(planner.fk(to_pose.waypoints[-1])[:3, 3], planner.fk(qb)[:3, 3], atol=1e-3)
    # the same seed gives the same path
    np.testing.assert_allclose(planner.plan(qa, qb, timeout_s=20.0).waypoints, path.waypoints)

    # limits, by sampling
    t, q, qd, qdd = traj.sample_uniform(0.002)
    assert np.all(np.abs(qd) <= planner.velocity_limits * planner.velocity_scaling + 1e-6)
    assert np.all(np.abs(qdd) <= ACCELERATION_LIMITS * planner.acceleration_scaling + 1e-6)
    p = np.array([planner.fk(x)[:3, 3] for x in q])
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t)
    assert speed.max() <= geometry.ARM_MAX_CART_MPS + 1e-3
    assert speed.max() > 0.5 * geometry.ARM_MAX_CART_MPS  # the cap is what limits this move


def test_plan_keeps_the_clearance_it_is_asked_for(wall_problem):
    planner, qa, qb = wall_problem
    near = min(planner.min_distance(q) for q in planner.plan(qa, qb, timeout_s=20.0).interpolate(0.02))
    path = planner.plan(qa, qb, timeout_s=20.0, padding_m=0.05)
    far = min(planner.min_distance(q) for q in path.interpolate(0.02))
    assert path.info["padding_m"] == 0.05 and far > 0.045 > near, (near, far)


def test_plan_keeps_a_path_constraint_and_refuses_an_endpoint_outside_it(wall_problem):
    """A held container kept upright: every configuration along the path keeps the TCP pointing
    within 20 deg of down (around the wall, where a free path need not)."""
    planner, qa, qb = wall_problem

    def tilt(q):
        return math.degrees(math.acos(np.clip(-planner.fk(q)[2, 2], -1.0, 1.0)))

    free = planner.plan(qa, qb, timeout_s=20.0)
    assert max(tilt(q) for q in free.interpolate(0.02)) > 45.0  # measured 77-94 deg over 3 seeds
    path = planner.plan(qa, qb, timeout_s=30.0, constraint=lambda q: tilt(q) <= 20.0)
    assert max(tilt(q) for q in path.interpolate(planner.step_rad / 2)) <= 21.0
    assert planner._constraint is None  # only while it plans
    with pytest.raises(PlanningFailed, match="violates the path constraint"):
        planner.plan(qa, qb, constraint=lambda q: tilt(q) <= 20.0 and q is not qb and not np.allclose(q, qb))


def test_cartesian_line_and_blended_trajectory(planner):
    q0 = planner.ik(pose(0.45, 0.1, 0.1))
    T0 = planner.fk(q0)
    T1 = T0.copy()
    T1[2, 3] -= 0.15
    path = planner.plan_cartesian(q0, T1, step_m=0.005)
    assert len(path) == 31
    traj = planner.time_parameterize(path)
    t, q, _, _ = traj.sample_uniform(0.002)
    p = np.array([planner.fk(x)[:3, 3] for x in q])
    assert np.max(np.linalg.norm(p[:, :2] - T0[:2, 3], axis=1)) < 2e-3  # stays on the line
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t)
    assert speed.max() <= geometry.ARM_MAX_CART_MPS + 1e-3
    stop_go = planner.time_parameterize(path, blend=False)
    assert traj.duration < 0.6 * stop_go.duration  # passing through waypoints instead of stopping
    # a line through an obstacle fails with its name
    planner.add_box("shelf", (0.2, 0.2, 0.02), pose(0.45, 0.1, 0.0, np.eye(3)))
    with pytest.raises(PlanningFailed, match="shelf"):
        planner.plan_cartesian(q0, T1)


def test_cartesian_escape_leaves_the_start_contact_and_nothing_else(planner):
    # a hand inside the walls of a (perceived) basket after releasing into it: the retreat upwards
    q0 = planner.ik(pose(0.45, 0.0, 0.10))
    T0 = planner.fk(q0)
    planner.add_box("basket_wall", (0.30, 0.01, 0.12), pose(0.45, 0.0, 0.08, np.eye(3)))
    assert planner.collision_pairs(q0) and all("basket_wall" in pr for pr in planner.collision_pairs(q0))
    T_up = T0.copy()
    T_up[2, 3] += 0.20
    with pytest.raises(PlanningFailed, match="start configuration in collision"):
        planner.plan_cartesian(q0, T_up)
    path = planner.plan_cartesian(q0, T_up, escape_start=True)
    assert np.allclose(planner.fk(path.waypoints[-1])[:3, 3], T_up[:3, 3], atol=1e-3)
    free = [not planner.in_collision(q) for q in path.waypoints]
    k = free.index(True)
    assert all(free[k:])  # once out, it stays out
    assert planner.fk(path.waypoints[k])[2, 3] - T0[2, 3] < 0.15
    # escaping into something new fails, naming it
    planner.add_box("shelf", (0.3, 0.3, 0.02), pose(0.45, 0.0, 0.24, np.eye(3)))
    with pytest.raises(PlanningFailed, match="shelf"):
        planner.plan_cartesian(q0, T_up, escape_start=True)
    planner.remove("shelf")
    # sliding along the wall instead of leaving it: still in contact after escape_max_m
    T_side = T0.copy()
    T_side[0, 3] += 0.10
    with pytest.raises(PlanningFailed, match="still touching"):
        planner.plan_cartesian(q0, T_side, escape_start=True, escape_max_m=0.05)


def test_start_and_goal_in_collision_are_named(planner):
    T_tcp = planner.fk(READY)
    planner.add_box("crate", (0.12, 0.25, 0.1), pose(*T_tcp[:3, 3], np.eye(3)))
    goal = planner.ik(pose(0.4, 0.3, 0.2))
    with pytest.raises(PlanningFailed, match=r"start configuration in collision: .*panda_hand <-> crate"):
        planner.plan(READY, goal)
    with pytest.raises(PlanningFailed, match="goal configuration in collision"):
        planner.plan(goal, READY)
    planner.remove("crate")
    with pytest.raises(PlanningFailed, match="start configuration in collision: .*panda_link2"):
        planner.plan(FOLDED, goal)


def test_planning_timeout_is_reported(wall_problem):
    planner, qa, qb = wall_problem
    with pytest.raises(PlanningFailed, match=r"RRT-Connect found no path in 0.00 s"):
        planner.plan(qa, qb, timeout_s=1e-4)


def test_attached_object_is_checked(planner):
    planner.add_box("table", (0.6, 1.2, 0.05), pose(0.65, 0.0, TABLE_Z - 0.025, np.eye(3)))
    q_low = planner.ik(pose(0.5, 0.0, TABLE_Z + 0.12))  # TCP 12 cm above the table
    assert not planner.in_collision(q_low)
    # a 0.2 m bottle held 5 cm above its middle: it reaches 3 cm into the table; it touches the hand
    T_tcp_obj = np.eye(4)
    T_tcp_obj[2, 3] = 0.05  # TCP z points down
    planner.attach("bottle", T_tcp_obj, G.object_shape("bottle", (0.06, 0.06, 0.2))[0])
    assert planner.attached == "bottle"
    assert planner.collision_pairs(q_low) == [("table", "bottle")] or planner.collision_pairs(q_low) == [
        ("bottle", "table")]
    assert not planner.in_collision(READY)  # held clear of everything, touching only the fingers
    # allowed contact (lifting it off the table it stands on)
    planner.detach()
    planner.attach("bottle", T_tcp_obj, G.object_shape("bottle", (0.06, 0.06, 0.2))[0], allow=["table"])
    assert not planner.in_collision(q_low)
    # released where the hand is, it becomes a scene object
    planner.detach(q=q_low)
    assert planner.attached is None and "bottle" in planner.objects()
    assert ("panda_hand", "bottle") in planner.collision_pairs(q_low)  # the open hand is around it
    planner.remove("bottle")
    assert not planner.in_collision(q_low)


SIZES = {"cup": (0.07, 0.07, 0.10), "mug": (0.115, 0.08, 0.10), "bottle": (0.065, 0.065, 0.25),
         "plate": (0.22, 0.22, 0.025), "basket": (0.30, 0.20, 0.25), "cube": (0.05, 0.05, 0.05),
         "pot": (0.26, 0.20, 0.14), "sponge": (0.10, 0.07, 0.03), "toy": (0.08, 0.05, 0.06)}


def test_a_basket_blocks_paths_up_to_its_rim():
    """The planning box of a 12 cm basket reaches its rim (pour room 108: a box of 0.6 of its height
    let a path carry the bottle's bottom into the real rim)."""
    size = (0.30, 0.22, 0.12)
    shape, T = G.object_shape("basket", size)
    assert T[2, 3] + shape.halfSide[2] == pytest.approx(0.12)
    assert T[2, 3] - shape.halfSide[2] == pytest.approx(0.0)
    assert 2 * shape.halfSide[0] == pytest.approx(0.30) and 2 * shape.halfSide[1] == pytest.approx(0.22)


def test_a_bowl_is_round_to_the_planner(planner):
    """Dev tidy-up room 508: a sponge stood 6 cm from a bowl, off the bowl's axes; the bowl was the box
    of its bounding box to the planner, whose corner reaches 3 cm past the round rim, and the hand's
    end, 5.5 cm above the table at the sponge's top grasp, met that corner from every base pose: no
    grasp. A bowl is a cylinder of its rim's radius; the same hand pose stays free of it, and a pose
    over the rim itself still collides."""
    planner.add_box("table", (0.8, 1.0, 0.04), pose(0.6, 0.0, TABLE_Z - 0.02, np.eye(3)))
    sponge, bowl = (0.093, 0.058, 0.032), (0.15, 0.15, 0.058)
    T_arm_sponge = pose(0.5, 0.0, TABLE_Z, np.eye(3))
    G.add_object(planner, "sponge", "sponge", sponge, T_arm_sponge)
    # the bowl's box corner 1.5 cm into the hand's footprint (x +-0.032, y +-0.105 about the sponge)
    G.add_object(planner, "bowl", "bowl", bowl, pose(0.5 + 0.032 + 0.06, 0.105 + 0.06, TABLE_Z, np.eye(3)))
    shape, T = G.object_shape("bowl", bowl)
    assert T[2, 3] + shape.halfLength == pytest.approx(0.058) and shape.radius == pytest.approx(0.075)
    ranked = G.rank_grasps(planner, G.grasps("sponge", sponge), T_arm_sponge, object_name="sponge",
                           max_results=1, check_approach=True)
    assert ranked
    planner.remove("bowl")  # over the rim: the hand comes down on the bowl
    G.add_object(planner, "bowl", "bowl", bowl, pose(0.5, 0.105 + 0.03, TABLE_Z, np.eye(3)))
    assert not G.rank_grasps(planner, G.grasps("sponge", sponge), T_arm_sponge, object_name="sponge",
                             max_results=1)


def test_every_category_has_a_feasible_grasp(planner):
    planner.add_box("table", (0.6, 1.0, 0.04), pose(0.6, 0.0, TABLE_Z - 0.02, np.eye(3)))
    T_arm_obj = pose(0.5, 0.0, TABLE_Z, np.eye(3))
    assert set(SIZES) == set(G.GRASP_CATEGORIES)
    assert set(G.GRASPS) == set(G.GRASP_CATEGORIES)
    for cat, size in SIZES.items():
        G.add_object(planner, "obj", cat, size, T_arm_obj)
        cands = G.grasps(cat, size)
        assert cands and all(0 < g.width_m <= geometry.GRIPPER_MAX_WIDTH_M for g in cands)
        ranked = G.rank_grasps(planner, cands, T_arm_obj, object_name="obj", max_results=1)
        assert ranked, f"no IK-feasible grasp for {cat}"
        r = ranked[0]
        T = planner.fk(r.q_grasp)
        assert np.linalg.norm(T[:3, 3] - r.T_arm_tcp[:3, 3]) < 1e-3 and rot_err_deg(T, r.T_arm_tcp) < 0.5
        planner.finger_width_m = r.grasp.width_m
        assert not planner.in_collision(r.q_pregrasp)
        planner.remove("obj")
    assert len(G.grasps("cube", SIZES["cube"])) == 4  # top-down, four yaws


def test_a_ranked_grasp_is_one_the_arm_can_lift(planner):
    """At the edge of the arm's reach a toy car's top grasp has IK and a straight approach, and its
    straight lift runs into a joint limit (dev tidy-up room 501: joint 4 jumped at the end of the
    lift, the hand 0.71 m out): ranking with the approach checked keeps only grasps that lift, so the
    runner looks for a nearer base pose instead of grasping what it cannot raise."""
    top = 0.85 - geometry.BASE_HEIGHT_M  # a 0.85 m table
    planner.add_box("table", (0.9, 2.0, 0.04), pose(0.85, 0.0, top - 0.02, np.eye(3)))
    size = (0.096, 0.064, 0.051)
    for r, liftable in ((0.60, True), (0.65, False)):
        T_arm_obj = pose(r, 0.0, top, np.eye(3))
        G.add_object(planner, "obj", "toy", size, T_arm_obj)
        cands = G.grasps("toy", size)
        ranked = G.rank_grasps(planner, cands, T_arm_obj, object_name="obj", check_approach=True)
        if liftable:
            assert ranked
            for rg in ranked:
                planner.finger_width_m = rg.grasp.width_m
                with planner.allowing("obj"):
                    planner.plan_cartesian(rg.q_grasp, rg.grasp.poses(T_arm_obj)["lift"], escape_start=True)
        else:
            assert ranked == [], [rg.grasp.name for rg in ranked]
            reached = G.rank_grasps(planner, cands, T_arm_obj, object_name="obj")  # IK alone: reachable
            assert reached
            planner.finger_width_m = reached[0].grasp.width_m
            with planner.allowing("obj"), pytest.raises(PlanningFailed):
                planner.plan_cartesian(reached[0].q_grasp, reached[0].grasp.poses(T_arm_obj)["lift"], escape_start=True)
        planner.remove("obj")


def test_a_block_is_grasped_with_the_hand_open_wide_where_the_fingers_are_free(planner):
    """A block's top grasp opens to the hand's widest where that is collision-free (the perceived
    width and pose carry errors: dev tidy-up room 500, a finger came down on a block whose grasp
    opened 11 mm wider than its estimated width), and to its own opening between close neighbours."""
    planner.add_box("table", (0.6, 1.0, 0.04), pose(0.6, 0.0, TABLE_Z - 0.02, np.eye(3)))
    T_arm_obj = pose(0.5, 0.0, TABLE_Z, np.eye(3))
    size = (0.05, 0.05, 0.05)
    G.add_object(planner, "obj", "cube", size, T_arm_obj)
    cands = G.grasps("cube", size)
    assert all(g.wide_first and g.width_m < geometry.GRIPPER_MAX_WIDTH_M for g in cands)
    free = G.rank_grasps(planner, cands, T_arm_obj, object_name="obj", check_approach=True)
    assert len(free) == 4 and all(r.grasp.width_m == geometry.GRIPPER_MAX_WIDTH_M for r in free)
    # walls 4 cm from the block's faces on every side: room for the fingers at 70 mm, not at 80 mm
    for k, (dx, dy) in enumerate(((1, 0), (-1, 0), (0, 1), (0, -1))):
        planner.add_box(f"wall{k}", (0.03, 0.2, 0.06) if dx else (0.2, 0.03, 0.06),
                        pose(0.5 + dx * 0.08, dy * 0.08, TABLE_Z + 0.03, np.eye(3)))
    boxed = G.rank_grasps(planner, cands, T_arm_obj, object_name="obj", check_approach=True)
    assert len(boxed) == 4 and all(r.grasp.width_m == pytest.approx(0.07) for r in boxed)
    # the other categories' grasps keep their openings (a rim or a handle is not the whole object)
    assert not any(g.wide_first for c in ("cup", "mug", "bottle", "plate", "pot") for g in G.grasps(c, SIZES[c]))


def test_place_and_pour_primitives():
    T = G.place_on_top((0.05, 0.05, 0.05), yaw=0.3)
    np.testing.assert_allclose(T[:3, 3], [0, 0, 0.052])
    np.testing.assert_allclose(G.place_inside((0.05, 0.05, 0.05), (0.3, 0.2, 0.15))[:3, 3], [0, 0, 0.015])
    with pytest.raises(ValueError, match="does not fit"):
        G.place_inside((0.3, 0.3, 0.1), (0.2, 0.2, 0.1))
    np.testing.assert_allclose(G.place_on_table((0.5, -0.1), TABLE_Z)[:3, 3], [0.5, -0.1, TABLE_Z + 0.002])
    g = G.grasps("bottle", SIZES["bottle"])[0]
    place = G.place_tcp_poses(G.place_on_table((0.5, 0.0), TABLE_Z), g)
    assert place["preplace"][2, 3] > place["place"][2, 3]

    T_arm_cup = pose(0.55, 0.1, TABLE_Z, np.eye(3))
    cup, held = SIZES["cup"], SIZES["bottle"]
    seq = G.pour_poses(T_arm_cup, cup, held, g.T_obj_tcp, tilt_deg=110, steps=6)
    assert len(seq) == 11
    T_tcp_obj = np.linalg.inv(g.T_obj_tcp)
    lip = np.array([held[0] / 2, 0.0, held[2], 1.0])
    tilts = []
    for T_arm_tcp in seq:
        T_arm_obj = T_arm_tcp @ T_tcp_obj
        p_lip = (np.linalg.inv(T_arm_cup) @ T_arm_obj @ lip)[:3]
        assert np.hypot(p_lip[0], p_lip[1]) < cup[0] / 2  # the lip stays over the cup
        assert p_lip[2] > cup[2]  # above its rim
        tilts.append(math.degrees(math.acos(np.clip(T_arm_obj[2, 2], -1, 1))))
    assert tilts[0] < 1e-6 and abs(max(tilts) - 110) < 1e-6 and tilts[-1] < 1e-6


def test_pour_sequence_is_reachable(planner):
    planner.add_box("table", (0.6, 1.0, 0.04), pose(0.6, 0.0, TABLE_Z - 0.02, np.eye(3)))
    T_arm_cup = pose(0.55, 0.15, TABLE_Z, np.eye(3))
    G.add_object(planner, "cup", "cup", SIZES["cup"], T_arm_cup)
    held = (0.065, 0.065, 0.15)
    shape, T_obj_shape = G.object_shape("bottle", held)
    for g in G.grasps("bottle", held):
        planner.finger_width_m = g.object_width_m
        planner.attach("bottle", np.linalg.inv(g.T_obj_tcp) @ T_obj_shape, shape)
        try:
            q = READY
            for T in G.pour_poses(T_arm_cup, SIZES["cup"], held, g.T_obj_tcp, tilt_deg=100, steps=4,
                                  return_upright=False):
                q = planner.ik(T, q_seed=q)
            break
        except UnreachablePose:
            continue
        finally:
            planner.detach()
    else:
        pytest.fail("no bottle grasp lets the arm pour into the cup")
