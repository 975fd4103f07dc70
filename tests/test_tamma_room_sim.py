"""TaMMa room simulator: layouts and randomisation, base and arm control, wrist camera geometry,
a physical grasp, the liquid, and the evaluator-only ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tamma_lerobot.robots.mobile_panda import assets, geometry
from tamma_lerobot.sim.tamma_room import LAYOUTS, panda_joint_limits
from tamma_lerobot.sim.tamma_room import scene as S

W, H = 160, 120


@pytest.fixture(scope="module")
def sims(room_sims):
    """The session's simulators (tests/conftest.py); every test here resets the one it uses."""
    return {lay: room_sims.get(lay, seed=0, width=W, height=H) for lay in LAYOUTS}


@pytest.fixture(scope="module")
def ik():
    import pinocchio as pin

    from tamma_lerobot.planning.ik import PinocchioIK

    full = pin.buildModelFromUrdf(str(assets.panda_urdf()))
    model = pin.buildReducedModel(full, [full.getJointId(n) for n in assets.FINGER_JOINTS], pin.neutral(full))
    lo, hi = panda_joint_limits()
    return PinocchioIK(model, "panda_hand_tcp", lo, hi, home=np.array(assets.READY_Q))


def _yaw(T) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def _footprint(sim, o) -> np.ndarray:
    T = o["T_map_obj"]
    return S.place_polygon(sim.object_specs[o["name"]].footprint, T[0, 3], T[1, 3], _yaw(T))


def _solve(sim, ik, T_map_tcp, q0):
    return ik.solve(np.linalg.solve(geometry.T_map_arm(sim.base_pose()), T_map_tcp), q0).q


def _move(sim, q, steps, hold=0):
    q0 = sim.arm_target()
    for k in range(1, steps + 1):
        sim.set_arm_target(q0 + k / steps * (q - q0))
        sim.step()
    for _ in range(hold):
        sim.step()


def _top_down(p, yaw) -> np.ndarray:
    """tcp pose with the fingers pointing down and closing along (cos yaw, sin yaw, 0)."""
    y, z = np.array([math.cos(yaw), math.sin(yaw), 0.0]), np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    T[:3, 3] = p
    return T


def _stage(sim, name: str, seed: int = 0, inward_m: float = 0.13):
    """Reset, move object ``name`` 13 cm inside an edge of its table where nothing else is near, and
    park the base 0.40 m outside that edge facing the table. Returns (object dict, table dict)."""
    sim.reset(seed)
    objs = {o["name"]: o for o in sim.ground_truth_objects()}
    tab = next(t for t in sim.ground_truth_tables() if t["name"] == objs[name]["table"])
    spec = sim.object_specs[name]
    others = [_footprint(sim, o) for o in objs.values() if o["name"] != name]
    (cx, cy), yaw, (lx, ly) = tab["centre"], tab["yaw"], tab["size"]
    for ang, half in ((0.0, lx / 2), (math.pi, lx / 2), (math.pi / 2, ly / 2), (-math.pi / 2, ly / 2)):
        n = np.array([math.cos(yaw + ang), math.sin(yaw + ang)])
        for t in (0.0, 0.2, -0.2):
            edge = np.array([cx, cy]) + half * n + t * np.array([-n[1], n[0]])
            p = edge - inward_m * n
            if min(S.convex_gap(S.place_polygon(spec.footprint, p[0], p[1], 0.0), P) for P in others) < 0.10:
                continue
            pb = edge + 0.40 * n
            sim.teleport_base(pb[0], pb[1], math.atan2(-n[1], -n[0]))
            if sim.base_in_collision():
                continue
            T = np.eye(4)
            T[:3, 3] = (p[0], p[1], tab["height"] + 0.0005)
            sim.teleport_object(name, T)
            for _ in range(3):
                sim.step()
            return {o["name"]: o for o in sim.ground_truth_objects()}[name], tab
    pytest.skip(f"no free table edge for {name} in seed {seed}")


# ---- layouts and randomisation --------------------------------------------------------------
@pytest.mark.parametrize("layout", LAYOUTS)
def test_layouts_compile_and_randomise(sims, layout):
    sim = sims[layout]
    spec = S.LAYOUT_SPECS[layout]
    poses = []
    for seed in (0, 1, 2):
        sim.reset(seed)
        assert sim.is_stable(), "objects still moving after the settle phase"
        gaps = S.subscene_gaps(layout, sim.room.subscenes)
        g = np.array(list(gaps.values()))
        if layout == "three_tables":
            assert np.all((g > 0.7) & (g < 1.3)), gaps  # every pair about 1 m apart
        else:
            G = {n: min(v for k, v in gaps.items() if n in k) for n in sim.room.subscenes}
            assert all(0.7 < v < 1.3 for v in G.values()), G  # each subscene's nearest neighbour
            assert g.min() > 0.7
        for name, (x, y, yaw) in sim.room.subscenes.items():  # jitter around the nominal pose
            x0, y0, a0 = spec.nominal[name]
            assert math.hypot(x - x0, y - y0) <= 0.15 * math.sqrt(2) + 1e-9
            assert abs(yaw - a0) <= math.radians(10) + 1e-9
        objs = sim.ground_truth_objects()
        assert [o["name"] for o in objs] == list(spec.objects)
        surfaces = {(t["name"], s["name"]): s for t in sim.ground_truth_tables() for s in t["surfaces"]}
        for o in objs:
            assert o["table"] is not None, o["name"]
            s = surfaces[(o["table"], o["surface"])]
            assert abs(o["T_map_obj"][2, 3] - s["height"]) < 0.005, o["name"]  # resting on the top
            assert o["T_map_obj"][2, 2] > 0.999, o["name"]  # upright
            assert (o["table"], o["surface"]) == (sim.room.objects[o["name"]].subscene,
                                                  sim.room.objects[o["name"]].surface)
        for name, (sub, surf) in spec.anchors.items():
            assert (sim.room.objects[name].subscene, sim.room.objects[name].surface) == (sub, surf)
        for i, a in enumerate(objs):
            for b in objs[i + 1:]:
                if a["table"] == b["table"] and a["surface"] == b["surface"]:
                    assert S.convex_gap(_footprint(sim, a), _footprint(sim, b)) > 0.0, (a["name"], b["name"])
        obst = sim.ground_truth_obstacles()
        kinds = [o["kind"] for o in obst]
        assert 2 <= kinds.count("box") <= 3 and 1 <= kinds.count("chair") <= 2
        reach = S.base_reachability(spec, sim.room.subscenes, sim.room.obstacles)
        assert reach.pop("start_free") and min(reach.values()) >= S.MIN_REACHABLE_FRACTION
        assert not sim.base_in_collision()
        poses.append({n: (round(p.x, 6), round(p.y, 6)) for n, p in sim.room.objects.items()})
    assert poses[0] != poses[1] != poses[2]
    sim.reset(1)
    again = {n: (round(p.x, 6), round(p.y, 6)) for n, p in sim.room.objects.items()}
    assert again == poses[1]  # same seed, same room


def _inside_geom(g, p) -> bool:
    import mujoco

    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(g.quat, float))
    q = R.reshape(3, 3).T @ (np.asarray(p) - g.pos)
    if g.type == "box":
        return bool(np.all(np.abs(q) < g.size))
    if g.type == "cylinder":
        return bool(math.hypot(q[0], q[1]) < g.size[0] and abs(q[2]) < g.size[1])
    return bool(np.linalg.norm(q) < g.size[0])


def test_containers_are_really_hollow(sims):
    """Along a container's axis, from just above its bottom to its rim, every point is inside its
    interior and inside none of its geoms: things (and liquid) can go in."""
    sim = sims["three_tables"]
    hollow = {"cup", "mug", "bowl", "pot", "basket", "bottle", "plate"}
    for name, spec in sim.object_specs.items():
        assert spec.mass_kg > 0 and all(v > 0 for v in spec.size)
        if spec.category not in hollow:
            continue
        it = spec.interior
        z0, z1 = (it.profile[0][0], it.profile[-1][0]) if it.kind == "revolved" else it.dims[2:]
        pts = np.array([[0.0, 0.0, z] for z in np.linspace(z0 + 0.001, z1 - 0.001, 8)])
        assert it.contains(pts).all(), name
        assert not any(_inside_geom(g, p) for g in spec.geoms for p in pts), name
        assert _inside_geom(spec.geoms[0], [0.0, 0.0, z0 / 2]), name  # it has a bottom


# ---- robot control ----------------------------------------------------------------------------
def test_base_velocity_is_clipped_and_along_heading(sims):
    sim = sims["three_tables"]
    sim.reset(0)
    x0, y0, yaw0 = sim.base_pose()
    assert sim.set_base_velocity(2.5, 0.0) == (geometry.BASE_MAX_LIN_MPS, 0.0)
    for _ in range(10):  # 1 s
        sim.step()
    x1, y1, yaw1 = sim.base_pose()
    d = np.array([x1 - x0, y1 - y0])
    heading = np.array([math.cos(yaw0), math.sin(yaw0)])
    assert d @ heading == pytest.approx(1.0 * geometry.BASE_MAX_LIN_MPS, abs=1e-6)
    assert abs(d @ [-heading[1], heading[0]]) < 1e-9  # no sideways drift
    assert yaw1 == pytest.approx(yaw0, abs=1e-12)
    assert sim.set_base_velocity(0.5, -4.0) == (0.5, -geometry.BASE_MAX_ANG_RPS)
    for _ in range(5):
        sim.step()
    x2, y2, yaw2 = sim.base_pose()
    assert math.remainder(yaw2 - yaw1 + 0.5, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    # exact arc of radius v / w = 0.5 m
    chord = math.hypot(x2 - x1, y2 - y1)
    assert chord == pytest.approx(2 * 0.5 * math.sin(0.25), abs=1e-9)
    sim.set_base_velocity(0.0, 0.0)
    T = sim.T_map_base()
    assert np.allclose(T[:2, 3], sim.base_pose()[:2])


def test_arm_tracks_joint_target(sims):
    sim = sims["three_tables"]
    sim.reset(0)
    target = np.array(assets.READY_Q) + [0.3, 0.2, -0.2, 0.3, 0.4, -0.3, 0.5]
    _move(sim, target, 10, hold=10)
    assert np.abs(sim.arm_q() - target).max() < 1e-2
    assert np.abs(sim.arm_qd()).max() < 1e-2
    assert np.isfinite(sim.arm_effort()).all() and np.abs(sim.arm_effort()).max() > 1.0  # holds the arm up
    _, hi = panda_joint_limits()
    assert np.allclose(sim.set_arm_target(hi + 1.0), hi)  # clipped to the URDF limits
    sim.set_arm_target(target)
    # a moving target (0.3 rad sine, 0.25 Hz) is followed closely too: velocity feed-forward
    errs = []
    for k in range(1, 21):
        q = target + 0.3 * math.sin(2 * math.pi * 0.25 * k * sim.control_period_s)
        sim.set_arm_target(q)
        sim.step()
        errs.append(np.abs(sim.arm_q() - q).max())
    assert max(errs) < 1e-2
    assert sim.set_gripper(0.5) == geometry.GRIPPER_MAX_WIDTH_M
    for width in (0.03, 0.0, geometry.GRIPPER_MAX_WIDTH_M):
        sim.set_gripper(width)
        for _ in range(5):
            sim.step()
        assert sim.gripper_width() == pytest.approx(width, abs=1e-3)


def test_kinematics_match_pinocchio(sims, ik):
    import mujoco

    sim = sims["three_tables"]
    sim.reset(0)
    lo, hi = panda_joint_limits()
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(lo, hi)
        sim.data.qpos[sim._arm_q] = q
        mujoco.mj_forward(sim.model, sim.data)
        T_pin = geometry.T_map_arm(sim.base_pose()) @ ik.fk(q)
        assert np.abs(sim.T_map_tcp() - T_pin).max() < 1e-6
        assert np.abs(sim.T_map_cam() - sim.T_map_hand() @ geometry.T_HAND_CAM).max() < 1e-9
    sim.reset(0)


# ---- cameras ------------------------------------------------------------------------------------
def test_wrist_depth_unprojects_onto_table_and_projects_into_mask(sims, ik):
    sim = sims["three_tables"]
    obj, tab = _stage(sim, "red_cube")
    centre = obj["centre"]
    # camera 0.30 m above the cube, looking straight down (OpenCV axes: z forward, y down)
    sols = []
    for k in range(4):
        a = sim.base_pose()[2] + k * math.pi / 2
        T_cam = np.eye(4)
        c, s = math.cos(a), math.sin(a)
        T_cam[:3, :3] = np.column_stack([[c, s, 0], [s, -c, 0], [0, 0, -1]])
        T_cam[:3, 3] = centre + [0.03, 0.02, 0.30]
        T_tcp = T_cam @ np.linalg.inv(geometry.T_HAND_CAM) @ S.T_hand_tcp()
        try:
            q = _solve(sim, ik, T_tcp, np.array(assets.READY_Q))
        except Exception:
            continue
        sols.append((np.abs(q - np.array(assets.READY_Q)).max(), k, q, T_cam))
    _, _, q, T_cam = min(sols, key=lambda t: t[0])
    _move(sim, q, 15, hold=5)
    frame = sim.render_wrist()
    assert set(frame) == {"rgb", "depth", "T_map_cam", "intrinsics"}
    assert frame["rgb"].shape == (H, W, 3) and frame["rgb"].dtype == np.uint8
    assert frame["depth"].shape == (H, W) and frame["depth"].dtype == np.float32
    K = frame["intrinsics"]
    assert K == geometry.camera_intrinsics(W, H)
    T = frame["T_map_cam"]
    assert np.abs(T - sim.T_map_cam()).max() < 1e-12
    assert np.abs(T[:3, 3] - T_cam[:3, 3]).max() < 0.01

    seg = sim.segmentation()
    top = sim.model.geom(f"{tab['name']}/top").id
    v, u = np.nonzero((seg["geom_ids"] == top) & (frame["depth"] > 0))
    z = frame["depth"][v, u]
    p_cam = np.stack([(u - K["cx"]) * z / K["fx"], (v - K["cy"]) * z / K["fy"], z], 1)
    p = p_cam @ T[:3, :3].T + T[:3, 3]
    c, s = math.cos(tab["yaw"]), math.sin(tab["yaw"])
    dx, dy = p[:, 0] - tab["centre"][0], p[:, 1] - tab["centre"][1]
    hx, hy = tab["size"][0] / 2 - 0.01, tab["size"][1] / 2 - 0.01
    inside = (np.abs(c * dx + s * dy) < hx) & (np.abs(-s * dx + c * dy) < hy)
    assert inside.sum() > 0.2 * W * H
    assert np.abs(p[inside, 2] - tab["height"]).max() < 0.005

    pc = np.linalg.solve(T, np.r_[centre, 1.0])[:3]
    uc, vc = K["fx"] * pc[0] / pc[2] + K["cx"], K["fy"] * pc[1] / pc[2] + K["cy"]
    label = seg["label_names"].index("red_cube")
    assert seg["labels"][int(round(vc)), int(round(uc))] == label
    assert (seg["labels"] == label).sum() > 20


@pytest.mark.parametrize("sim_size, size", [((640, 480), None), ((160, 120), (320, 240))])
def test_view_camera_matches_the_intrinsics_to_a_fraction_of_a_pixel(room_sim, sim_size, size):
    """At 640x480 the D435's principal point is half a pixel off MuJoCo's image centre; the camera
    model shifts it: a square face seen head-on has its mask centroid where the intrinsics put it.
    The same holds for a view rendered at another size than the wrist camera's (a hi-res scan)."""
    with room_sim("three_tables", seed=0, width=sim_size[0], height=sim_size[1], max_render_size=size) as sim:
        o = next(o for o in sim.ground_truth_objects() if o["name"] == "blue_cube")
        top = o["T_map_obj"][:3, :3] @ [0, 0, o["size"][2]] + o["T_map_obj"][:3, 3]
        T = np.eye(4)
        T[:3, :3] = np.column_stack([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
        T[:3, 3] = top + [0.011, -0.007, 0.40]
        frame = sim.render_view(T, size=size)
        seg = sim.segmentation(T, size=size)
        w, h = size or sim_size
        assert frame["depth"].shape == seg["labels"].shape == (h, w) and frame["rgb"].shape == (h, w, 3)
        assert frame["intrinsics"] == geometry.camera_intrinsics(w, h)
        assert np.abs(frame["T_map_cam"] - T).max() < 1e-9
        face = (seg["labels"] == seg["label_names"].index("blue_cube")) & (
            np.abs(frame["depth"] - 0.40) < 0.002)
        v, u = np.nonzero(face)
        K = frame["intrinsics"]
        pc = np.linalg.solve(T, np.r_[top, 1.0])[:3]
        assert abs(u.mean() - (K["fx"] * pc[0] / pc[2] + K["cx"])) < 0.15
        assert abs(v.mean() - (K["fy"] * pc[1] / pc[2] + K["cy"])) < 0.15
        assert frame["depth"][v, u] == pytest.approx(0.40, abs=1e-3)
        if size is not None:  # the wrist camera keeps its own size; a size beyond the buffer is refused
            assert sim.render_wrist()["depth"].shape == (sim_size[1], sim_size[0])
            with pytest.raises(ValueError, match="offscreen buffer"):
                sim.render_view(T, size=(size[0] * 4, size[1] * 4))


# ---- grasping and liquid ---------------------------------------------------------------------
@pytest.mark.parametrize("name, grasp_z", [("red_cube", None), ("bottle", 0.19)])
def test_gripper_grasps_and_lifts(sims, ik, name, grasp_z):
    """Friction only (no weld): the fingers close on the object and carry it 10 cm up; the bottle's
    neck is grasped from above with its 300 ml inside."""
    sim = sims["three_tables"]
    obj, _ = _stage(sim, name)
    T_obj = obj["T_map_obj"]
    pc = obj["centre"] if grasp_z is None else T_obj[:3, 3] + [0, 0, grasp_z]
    options = []
    for k in range(4):
        try:
            T_pre = _top_down(pc + [0, 0, 0.12], _yaw(T_obj) + k * math.pi / 2)
            q = _solve(sim, ik, T_pre, np.array(assets.READY_Q))
            options.append((np.abs(q - sim.arm_q()).max(), k, q))
        except Exception:
            continue
    _, k, q = min(options, key=lambda t: t[0])
    gyaw = _yaw(T_obj) + k * math.pi / 2
    _move(sim, q, 15, hold=3)
    for z in np.linspace(0.12, 0.0, 5)[1:]:  # straight down
        q = _solve(sim, ik, _top_down(pc + [0, 0, z], gyaw), q)
        _move(sim, q, 2)
    _move(sim, q, 1, hold=2)
    assert not sim.arm_contacts() and not sim.objects_touching_robot()
    z0 = sim.data.xpos[sim._obj_body[name]][2]
    sim.set_gripper(0.0)
    for _ in range(8):
        sim.step()
    w = sim.gripper_width()
    assert 0.02 < w < 0.075 and sim.gripper_force() == pytest.approx(-geometry.GRIPPER_FORCE_N)
    for z in np.linspace(0.0, 0.10, 6)[1:]:
        q = _solve(sim, ik, _top_down(pc + [0, 0, z], gyaw), q)
        _move(sim, q, 2)
    _move(sim, q, 1, hold=5)
    b = sim._obj_body[name]
    assert sim.data.xpos[b][2] - z0 == pytest.approx(0.10, abs=0.01)  # carried, not dropped
    assert sim.data.xmat[b][8] > 0.99  # still upright
    assert abs(sim.gripper_width() - w) < 0.003  # nothing slipped out
    assert sim.objects_touching_robot() == {name}  # what the env's success test reads as "not let go"
    if name == "bottle":
        assert sim.liquid_in("bottle") == 300.0


def test_liquid_stays_in_the_upright_bottle(sims):
    sim = sims["four_subscenes"]
    sim.reset(2)
    assert sim.liquid_in("bottle") == 300.0
    assert sim.room.objects["bottle"].subscene == "shelf"
    for _ in range(10):
        sim.step()
    assert sim.liquid_in("bottle") == 300.0
    assert sim.liquid_in("pot") == 0.0
    z_bottom = next(o for o in sim.ground_truth_objects() if o["name"] == "bottle")["T_map_obj"][2, 3]
    assert (sim.liquid_positions()[:, 2] > z_bottom).all()
    with pytest.raises(KeyError):
        sim.liquid_in("red_cube")


def test_liquid_pours_out_of_a_tilted_bottle(sims):
    """The particles slide on container walls without friction (else they jam in the bottle): a
    bottle held still and tilted neck-down over the cup empties into it."""
    import mujoco

    sim = sims["three_tables"]
    sim.reset(0)
    m, d = sim.model, sim.data
    b, a, dv = sim._obj_body["bottle"], sim._obj_q["bottle"], sim._obj_d["bottle"]
    saved = m.body_mass[b], m.body_inertia[b].copy(), m.body_gravcomp[b]
    m.body_mass[b] *= 1e3  # held like a mocap body: heavy, gravity-compensated, pose written every step
    m.body_inertia[b] *= 1e3
    m.body_gravcomp[b] = 1.0
    try:
        cup = next(o for o in sim.ground_truth_objects() if o["name"] == "red_cup")["T_map_obj"][:3, 3]
        p = cup + [-0.19, 0.0, 0.217]  # at 2.1 rad of tilt about y the neck is above the cup
        sim.teleport_object("bottle", np.block([[np.eye(3), p[:, None]], [0, 0, 0, 1]]))
        assert sim.liquid_in("bottle") == 300.0
        for k in range(40):
            ang = min(2.1, 0.08 * k)
            R = np.array([[math.cos(ang), 0, math.sin(ang)], [0, 1, 0], [-math.sin(ang), 0, math.cos(ang)]])
            for _ in range(sim._n_sub):
                d.qpos[a:a + 3] = p
                d.qpos[a + 3:a + 7] = S.mat_to_quat(R)
                d.qvel[dv:dv + 6] = 0.0
                sim._substep()
        mujoco.mj_forward(m, d)
        # it empties: 8 mm beads arched over the shoulder and kept 100-150 ml in (neck 27 mm)
        assert sim.liquid_in("bottle") <= 30.0
        assert sim.liquid_in("red_cup") >= 50.0
    finally:
        m.body_mass[b], m.body_inertia[b], m.body_gravcomp[b] = saved


def test_liquid_thrown_at_a_container_wall_stays_inside(sims):
    """A bead sliding at 1.5 m/s across the pot's floor into its 4 mm wall bounces back in: at
    MuJoCo's default contact time constant (20 ms) it sank ~2 cm into the wall and came out on the
    other side (poured beads ended on the floor metres away)."""
    import mujoco

    sim = sims["four_subscenes"]
    sim.reset(0)
    m, d = sim.model, sim.data
    pot = next(o for o in sim.ground_truth_objects() if o["name"] == "pot")
    T = np.asarray(pot["T_map_obj"])
    qa = sim._liq_q[0]
    dofs = sim._liq_dofs[:3]
    for speed in (1.5, 3.0):
        for k, ang in enumerate(np.linspace(0, 2 * math.pi, 6, endpoint=False)):
            u = np.array([math.cos(ang), math.sin(ang), 0.0])
            start = T[:3, :3] @ (-0.05 * u + [0, 0, 0.015]) + T[:3, 3]
            d.qpos[qa:qa + 3] = start
            d.qvel[dofs] = T[:3, :3] @ (speed * u)
            mujoco.mj_forward(m, d)
            for _ in range(int(0.3 / m.opt.timestep)):
                mujoco.mj_step(m, d)
            local = np.linalg.inv(T) @ np.r_[d.qpos[qa:qa + 3], 1.0]  # a bead's slides are its map position
            assert math.hypot(local[0], local[1]) < 0.096, (speed, k, local[:3])
        sim.reset(0)


# ---- ground truth for evaluators ----------------------------------------------------------------
def test_ground_truth_and_collision_world(sims):
    sim = sims["four_subscenes"]
    sim.reset(0)
    tabs = {t["name"]: t for t in sim.ground_truth_tables()}
    assert {t["kind"] for t in tabs.values()} == {"table", "shelf", "sink"}
    assert [s["name"] for s in tabs["shelf"]["surfaces"]] == ["level_0", "level_1"]
    assert "basin" in tabs["sink"]
    for t in tabs.values():
        assert 0.4 < t["height"] < 0.9
    world = sim.collision_world()
    owners = {e["owner"] for e in world}
    assert owners == {*sim.room.subscenes, *sim.room.obstacles, *sim.object_specs, "wall", "floor"}
    assert {e["type"] for e in world} <= {"box", "cylinder", "sphere", "plane"}
    assert all(e["T"].shape == (4, 4) and not e["name"].startswith(("panda", "base")) for e in world)
    assert len(sim.collision_world(include_liquid=True)) == len(world) + 30
    cube = next(e for e in world if e["owner"] == "red_cube")
    assert cube["size"] == pytest.approx((0.05, 0.05, 0.05)) and cube["dynamic"]
    seg = sim.segmentation()
    assert seg["labels"].shape == (H, W) and seg["labels"].min() >= 0
    assert seg["label_names"][0] == "none" and "robot" in seg["label_names"]


def test_the_long_task_env_and_its_instruction():
    """env.task=long runs in the four-subscene room; its sentence parses back into its three steps on
    the objects the task names; a three-table room is refused with the fix."""
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv, TammaRoomEnvConfig, describe
    from tamma_lerobot.perception.query import parse_instruction

    assert TammaRoomEnvConfig(task="long").layout == "four_subscenes"
    assert TammaRoomEnvConfig(task="pour").layout == "three_tables"
    with pytest.raises(ValueError, match="four_subscenes"):
        TammaRoomEnvConfig(task="long", layout="three_tables")
    env = TammaRoomEnv(task="long", width=64, height=48, scan_views=0, room_views=0, rig="test_long")
    try:
        _, info = env.reset(seed=0)
        steps = env.task["steps"]
        assert [s["kind"] for s in steps] == ["pour", "pick_place", "pick_place"]
        parsed = parse_instruction(info["instruction"])["steps"]
        specs = env.sim.object_specs
        for st, p in zip(steps, parsed, strict=True):
            assert p["kind"] == st["kind"]
            assert p["object"].startswith(describe(specs[st["object"]])) and p["target"] == describe(specs[st["target"]])
        assert env._max_episode_steps == 9000
    finally:
        env.close()


def test_a_long_task_stops_at_the_failing_step_and_names_it():
    from tamma_lerobot.sim.tamma_room import TammaRoomSim
    from tamma_lerobot.sim.tamma_room.oracle import oracle_runner

    sim = TammaRoomSim(layout="four_subscenes", seed=0, width=64, height=48)
    try:
        out = oracle_runner(sim).run({"kind": "long", "steps": [
            {"kind": "pick_place", "object": "no_such_thing", "target": "basket"},
            {"kind": "pick_place", "object": "sponge", "target": "pot"}]})
        assert not out["success"] and out["stage"] == "step1/pick" and "no_such_thing" in out["message"]
        assert out["steps"] == []
    finally:
        sim.close()


@pytest.mark.slow
def test_the_oracle_does_the_long_task():
    """Upper bound of the long task on ground-truth poses (seed 0: ~80 s on 2 cores)."""
    import numpy as np

    from tamma_lerobot.sim.tamma_room import TammaRoomSim
    from tamma_lerobot.sim.tamma_room.oracle import oracle_runner, sample_tasks, task_success

    sim = TammaRoomSim(layout="four_subscenes", seed=0, width=160, height=120)
    try:
        task = sample_tasks(sim, np.random.default_rng(0), "long")[0]
        out = oracle_runner(sim).run(task)
        assert out["success"] and task_success(sim, task), out
        assert [s["success"] for s in out["steps"]] == [True, True, True]
    finally:
        sim.close()


def test_a_placed_view_can_leave_the_robot_out_and_the_scan_does(room_sim):
    """``sim_scan`` places the camera without driving there: the robot still stands at its start, where
    a robot recording the view would not be, so its views are rendered (and labelled) without it; the
    robot's geoms still collide."""
    from tamma_lerobot.sim.tamma_room.scan import sim_scan
    from tamma_lerobot.teleoperators.scanner.scan_plan import look_at

    with room_sim("three_tables", seed=0, width=160, height=120) as sim:
        x, y, _ = sim.base_pose()
        T = look_at(np.array([x + 1.5, y, 1.2]), np.array([x, y, 0.5]))  # 1.5 m away, looking at the robot
        robot = sim.label_names.index("robot")
        seen, hidden = sim.render_view(T), sim.render_view(T, hide_robot=True)
        lab, lab_h = sim.segmentation(T)["labels"], sim.segmentation(T, hide_robot=True)["labels"]
        mask = lab == robot
        assert mask.sum() > 200 and not (lab_h == robot).any()
        assert (seen["depth"][mask] < hidden["depth"][mask] - 0.1).mean() > 0.9  # what is behind it now
        assert np.array_equal(seen["depth"][~mask], hidden["depth"][~mask])
        assert int(sim.model.geom_contype[sim._robot_geoms].max()) > 0  # a visual group only
        views = sim_scan(sim, n_views=4, room_views=1, subscenes=["table_1"])
        assert all(v.meta["robot_hidden"] for v in views)
        assert not any((sim.view_segmentation(v)["labels"] == robot).any() for v in views)
