"""The tamma policy's plumbing: the runner thread <-> select_action handshake, the tamma_room env,
the perceived-world runner (fed here with a world copied from ground truth, so that only the
plumbing is under test), and the instruction forms."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from tamma_lerobot.policies.tamma.executor import Observation, RobotLink


def _obs(q=None, g=0.08, base=(0.0, 0.0, 0.0)):
    return Observation(np.zeros(7) if q is None else np.asarray(q, float), g, np.asarray(base, float))


def test_robot_link_hands_over_one_command_per_observation_then_holds():
    seen = []

    def job(robot):
        for k in range(3):
            robot.set_arm_target(np.full(7, 0.1 * (k + 1)))
            robot.set_base_velocity(0.5, 5.0)  # w is clipped to 1 rad/s
            robot.step()
            seen.append(robot.arm_q()[0])
        return {"success": True}

    link = RobotLink(job, control_period_s=0.1)
    actions = [link.exchange(_obs(q=np.full(7, -k))) for k in range(5)]
    assert [round(float(a[0]), 3) for a in actions[:3]] == [0.1, 0.2, 0.3]
    assert actions[0][9] == pytest.approx(1.0) and actions[0][8] == pytest.approx(0.5)
    assert seen == [-1.0, -2.0, -3.0]  # the runner saw each new observation after its step
    assert link.done.is_set() and link.result == {"success": True}
    # done: hold where the arm is, base stopped
    assert np.allclose(actions[4][:7], -4.0) and actions[4][8] == 0 and actions[4][9] == 0
    assert link.proxy.time_s == pytest.approx(0.3)


def test_robot_link_stop_releases_a_waiting_runner_and_reports_errors():
    def forever(robot):
        while True:
            robot.step()

    link = RobotLink(forever, control_period_s=0.1)
    link.exchange(_obs())
    link.stop()
    assert link.done.wait(2.0) and link.error is None

    def broken(robot):
        robot.step()
        raise ValueError("no grasp")

    link = RobotLink(broken, control_period_s=0.1)
    link.exchange(_obs())
    a = link.exchange(_obs(q=np.full(7, 0.2)))
    assert link.done.is_set() and "ValueError: no grasp" in link.error
    assert np.allclose(a[:7], 0.2) and a[8] == 0.0  # the robot holds still
    assert threading.active_count() < 50


def test_instructions_name_objects_in_the_four_forms():
    from tamma_lerobot.envs.tamma_room import instruction
    from tamma_lerobot.sim.tamma_room import objects as O

    specs = O.catalogue()
    assert instruction({"kind": "pick_place", "object": "red_cup", "target": "plate"}, specs) == \
        "Move the red cup to the white plate"
    assert instruction({"kind": "stack", "object": "green_cube", "target": "blue_cube"}, specs) == \
        "Stack the green cube onto the blue cube"
    assert instruction({"kind": "pour", "object": "bottle", "target": "white_mug"}, specs) == \
        "Pour the liquid in the green bottle into the white mug"
    assert instruction({"kind": "tidy_up", "table": "table_1", "into": "basket"}, specs) == \
        "Tidy up table_1 with the brown basket"


def test_map_obstacles_cover_the_room_obstacles_and_walls(room_sim):
    from tamma_lerobot.policies.tamma.world import map_obstacle_shapes
    from tamma_lerobot.sim.tamma_room.base_map import sim_base_map

    with room_sim(seed=1, width=64, height=48) as sim:
        sim.reset(1)
        tables = {t["name"]: t for t in sim.ground_truth_tables()}
        shapes = map_obstacle_shapes(sim_base_map(sim), tables, None)
        walls = [s for s in shapes if s["owner"] == "wall"]
        boxes = [s for s in shapes if s["owner"] == "obstacle"]
        assert len(walls) == 4
        for ob in sim.ground_truth_obstacles():  # every obstacle's centre lies in one box's footprint
            c = np.asarray(ob["centre"][:2])
            inside = []
            for b in boxes:
                T = b["T"]
                local = np.linalg.solve(T, np.r_[c, T[2, 3], 1.0])[:2]
                inside.append(bool(np.all(np.abs(local) <= np.asarray(b["size"][:2]) / 2 + 1e-6)))
            assert any(inside), ob["name"]
        for t in tables.values():  # no box stands on a table
            for b in boxes:
                assert math.dist(b["T"][:2, 3], t["centre"]) > 0.3


def test_env_observation_action_and_ground_truth_success():
    from tamma_lerobot import rig
    from tamma_lerobot.envs.tamma_room import ACTION_DIM, TammaRoomEnv

    env = TammaRoomEnv(task="stack", width=64, height=48, scan_views=0, room_views=0)
    try:
        obs, info = env.reset(seed=2)
        assert obs["pixels"]["wrist"].shape == (48, 64, 3) and obs["wrist_depth"].shape == (48, 64)
        assert obs["agent_pos"].shape == (11,) and obs["wrist_pose"].shape == (7,)
        assert info["instruction"].startswith("Stack the ") and not info["is_success"]
        assert rig.get("default", "base_map") is not None and rig.get("default", "scan")["views"] == []
        a = np.r_[env.sim.arm_q() + 1.0, 0.08, 0.3, 0.0]  # a 1 rad jump is clipped to 0.2 rad
        obs, r, term, trunc, info = env.step(a.astype(np.float32))
        assert len(a) == ACTION_DIM and np.abs(env.sim.arm_target() - obs["agent_pos"][:7]).max() < 0.21
        with pytest.raises(ValueError, match="NaN"):
            env.step(np.full(ACTION_DIM, np.nan, np.float32))
        # success only from the simulator: put the cube on the other one by hand
        T = env.sim.ground_truth_objects()
        objs = {o["name"]: o for o in T}
        a_, b_ = env.task["object"], env.task["target"]
        Tb = objs[b_]["T_map_obj"].copy()
        Tb[2, 3] += objs[b_]["size"][2] + 0.001
        env.sim.teleport_object(a_, Tb)
        hold = np.r_[env.sim.arm_q(), 0.08, 0.0, 0.0].astype(np.float32)
        done = False
        for _ in range(20):
            obs, r, term, trunc, info = env.step(hold)
            if term:
                done = True
                break
        assert done and info["is_success"]
    finally:
        env.close()


def test_the_last_step_is_judged_whatever_its_number_and_a_failure_logs_why(tmp_path):
    """The env judges success twice a second (every 5th step); when the policy says it is done on
    another step, that step is judged too (a finished task was counted a failure before), and a
    failed episode's log line says which part of the test failed."""
    import json

    from tamma_lerobot import rig
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv

    log = tmp_path / "episodes.jsonl"
    env = TammaRoomEnv(task="stack", width=64, height=48, scan_views=0, room_views=0, rig="test_final_judge",
                       episode_log=str(log))
    try:
        env.reset(seed=2)
        env._judge = lambda: {"goal": True, "let_go": True, "still": True}  # the goal holds from now on
        hold = np.r_[env.sim.arm_q(), 0.08, 0.0, 0.0].astype(np.float32)
        for _ in range(2):  # steps 1 and 2: not judged
            assert env.step(hold)[2] is False
        rig.publish("test_final_judge", "policy_done", True)
        # the runner is still executing when the env ends at success: the log asks it for its times now
        rig.publish("test_final_judge", "policy_report", {"stage": None, "timings_s": {"query": 0.1}})
        rig.publish("test_final_judge", "policy_report_now",
                    lambda: {"stage": None, "timings_s": {"query": 0.1, "execution": 12.5}})
        _, _, term, trunc, info = env.step(hold)  # step 3: the policy is done, so it is judged
        assert term and not trunc and info["is_success"]
        assert json.loads(log.read_text().splitlines()[-1])["policy"]["timings_s"]["execution"] == 12.5
        rig.publish("test_final_judge", "policy_report_now", None)
        env.reset(seed=2)
        env._judge = lambda: {"goal": True, "let_go": True, "still": False}
        rig.publish("test_final_judge", "policy_done", True)
        _, _, term, trunc, info = env.step(hold)
        assert trunc and not term and not info["is_success"]
        last = json.loads(log.read_text().splitlines()[-1])
        assert last["success"] is False and last["judge"] == {"goal": True, "let_go": True, "still": False}
    finally:
        env.close()


def test_after_pouring_the_robot_believes_the_bottle_empty_and_the_cup_full(room_sim):
    """The robot cannot weigh containers: it believes the pour's source full until the pouring
    motion has run, then empty, its content in the target. Believed full after pouring, the bottle
    had to stay upright while put down and carried to the basket (the long task's step 2 found no
    upright way into the basket)."""
    from tamma_lerobot.policies.tamma.world import WorldModel, perceived_runner

    with room_sim(seed=0, width=64, height=48) as sim:
        world = WorldModel(objects={o["name"]: o for o in sim.ground_truth_objects()},
                           tables={t["name"]: t for t in sim.ground_truth_tables()})
        runner = perceived_runner(sim, world, pour_source="bottle")
        assert runner._has_liquid("bottle") and runner._liquid_ml("green_mug") == 0.0
        runner.world.on_poured("bottle", "green_mug")
        assert not runner._has_liquid("bottle") and runner._has_liquid("green_mug")
        assert runner._liquid_ml("green_mug") == 300.0 and runner._liquid_ml("white_mug") == 0.0


def test_a_put_down_object_is_believed_upright_on_its_support(room_sim):
    """Let go over a support, the object is believed standing on it where the hand let go: its
    height in the hand carried the perceived pose's error (and a tilt), the support's height is
    known. A drop (no support named) keeps the pose the hand had."""
    from tamma_lerobot.planning import grasps as G
    from tamma_lerobot.policies.tamma.world import WorldModel, perceived_runner
    from tamma_lerobot.skills import Held

    with room_sim(seed=0, width=64, height=48) as sim:
        world = WorldModel(objects={o["name"]: o for o in sim.ground_truth_objects()},
                           tables={t["name"]: t for t in sim.ground_truth_tables()})
        runner = perceived_runner(sim, world)
        o = world.objects["bottle"]
        g = G.grasps("bottle", o["size"])[0]
        c, s_ = np.cos(0.1), np.sin(0.1)
        tilt = np.array([[1, 0, 0, 0], [0, c, -s_, 0], [0, s_, c, 0.012], [0, 0, 0, 1.0]])  # 6 deg, 12 mm off
        T_tcp_obj = tilt @ np.linalg.inv(g.T_obj_tcp)
        in_hand = sim.T_map_tcp() @ T_tcp_obj
        runner.held = Held("bottle", g, 0.06, T_tcp_obj)
        runner._release(0.7512)
        assert runner.held is None
        T = world.objects["bottle"]["T_map_obj"]
        assert T[2, 3] == pytest.approx(0.7512) and T[2, 2] == pytest.approx(1.0)
        assert np.allclose(T[:2, 3], in_hand[:2, 3]) and "bottle" in world.moved
        assert world.objects["bottle"]["centre"][2] == pytest.approx(0.7512 + o["size"][2] / 2)
        runner.held = Held("bottle", g, 0.06, T_tcp_obj)
        runner._release(None)  # dropped: no support named
        assert np.allclose(world.objects["bottle"]["T_map_obj"], in_hand)


def test_the_judge_waits_for_objects_not_for_spilled_liquid():
    """"Nothing moves" is about the objects: a bead of liquid rolling on the floor is no unfinished
    task (the liquid counts through the goal, the amount in the target), a moving object is."""
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv

    env = TammaRoomEnv(task="long", width=64, height=48, scan_views=0, room_views=0, rig="test_still")
    try:
        env.reset(seed=0)
        sim = env.sim
        judge = env._judge()  # a long task's judge names each step's goal
        assert judge["still"] and sim.is_stable()
        assert {k: judge[k] for k in ("goal", "step1", "step2", "step3")} == dict.fromkeys(("goal", "step1", "step2", "step3"), False)
        sim.data.qvel[sim._liq_dofs[:3]] = (0.3, 0.0, 0.0)  # one bead rolls at 30 cm/s
        assert not sim.is_stable() and sim.is_stable(liquid=False) and env._judge()["still"]
        sim.data.qvel[sim._obj_dofs[:6]] = (0.3, 0, 0, 0, 0, 0)  # an object slides
        assert not env._judge()["still"]
    finally:
        env.close()


def test_perceived_runner_on_a_copied_world_solves_a_stack_through_the_policy_link():
    """The runner sees only the WorldModel (copied from ground truth here) and the robot's
    observations, through the same RobotLink the policy uses; the env judges."""
    from tamma_lerobot import rig
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv
    from tamma_lerobot.policies.tamma.world import WorldModel, perceived_runner

    env = TammaRoomEnv(task="stack", width=64, height=48, scan_views=0, room_views=0)
    try:
        obs, info = env.reset(seed=2)
        world = WorldModel(objects={o["name"]: o for o in env.sim.ground_truth_objects()},
                           tables={t["name"]: t for t in env.sim.ground_truth_tables()},
                           base_map=rig.get("default", "base_map"))
        task = env.task
        link = RobotLink(lambda robot: perceived_runner(robot, world).run(task), env.sim.control_period_s)
        for _ in range(env._max_episode_steps):
            a = obs["agent_pos"]
            obs, r, term, trunc, info = env.step(link.exchange(Observation(a[:7], float(a[7]), a[8:11])))
            if term or link.done.is_set():
                break
        link.stop()
        assert link.error is None, link.error
        if not term:  # the runner finished before the env saw success (it ends an episode at success)
            assert link.result is not None and link.result["stage"] is None, link.result
        for _ in range(20):  # let it settle: the env judges twice a second
            if info["is_success"]:
                break
            obs, r, term, trunc, info = env.step(link.proxy.hold_action())
        assert info["is_success"]
    finally:
        env.close()


@pytest.mark.timeout(1200)  # its lerobot-eval may take 900 s on a loaded 2-core machine
def test_lerobot_eval_runs_the_tamma_policy_on_perception_only(tmp_path, room_sim):
    """lerobot-eval --policy.type=tamma: the episode's scan -> semantics -> scene memory -> query ->
    refinement -> depth pose -> the perceived-world runner; eval_info.json from LeRobot, the stage
    report in the env's episode log. Success is not asserted (a one-episode smoke run); the report
    must show the instruction resolved to perceived instances and refined poses near the truth."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    log = tmp_path / "episodes.jsonl"
    cmd = [str(Path(sys.executable).parent / "lerobot-eval"), "--policy.type=tamma", "--env.type=tamma_room",
           "--env.task=stack", "--env.width=160", "--env.height=120", "--env.scan_views=8", "--env.room_views=0",
           f"--env.episode_log={log}", "--env.episode_length=900", "--policy.refine_iters=5", "--policy.imagine=false",
           f"--policy.cache_dir={tmp_path / 'cache'}", "--eval.n_episodes=1", "--eval.batch_size=1",
           "--eval.use_async_envs=false", "--policy.device=cpu", f"--output_dir={tmp_path / 'eval'}", "--seed=2"]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert info["per_group"]["tamma_room"]["n_episodes"] == 1
    rec = json.loads(log.read_text().splitlines()[0])
    rep = rec["policy"]
    assert rep["world"] == "perception" and rep["instruction"] == rec["instruction"]
    assert rep["task"]["kind"] == "stack" and rep["task"]["object"].endswith(tuple("0123456789"))
    assert {"memory", "query", "refinement", "navigation"} <= set(rep["timings_s"])
    # the episode's cost from the instruction on: process CPU (all threads) and wall time
    assert rec["wall_s"] > 0 and rec["cpu_s"] > 0
    assert rec["wall_s"] >= rep["timings_s"]["query"]
    with room_sim(seed=rec["room_seed"], width=64, height=48) as sim:
        gt = {o["name"]: o for o in sim.ground_truth_objects()}
    refined = rep["perception"]["refined"]
    for key, gt_name in (("object", rec["task"]["object"]), ("target", rec["task"]["target"])):
        est = refined[rep["task"][key]]
        assert "centre" in est, est
        assert np.linalg.norm(np.asarray(est["centre"]) - gt[gt_name]["centre"]) < 0.02, (key, est)
    # the closed loop looked at the object before grasping it; with exact poses (no localisation
    # error in this env) the look finds it where the refined pose said, within the depth noise
    looks = rep["looks"]
    assert looks and looks[0]["object"] == rep["task"]["object"] and looks[0]["why"] == "grasp", looks
    assert rep["looks_summary"]["n"] == len(looks)
    for x in looks:
        assert not x["found"] or x["moved_mm"] < 20.0, x


def test_perception_stage_resolves_instructions_and_records_a_rerun_view(tmp_path, room_sim, room_scan):
    """Perception on a small scan: the instruction's phrases become perceived instances near their
    true positions, unknown objects abort with the room's content listed, and the rerun recording
    holds the memory, instances, tables, scan cameras and coarse positions."""
    from tamma_lerobot.policies.tamma.configuration_tamma import TammaConfig
    from tamma_lerobot.policies.tamma.perceive import Perception
    from tamma_lerobot.policies.tamma.pipeline import TaskAborted
    from tamma_lerobot.sim.tamma_room.base_map import sim_base_map
    from tamma_lerobot.viz.rrd import summarize_rrd
    from tamma_lerobot.policies.tamma.rerun_record import record_perception_rrd

    views = room_scan(seed=2, width=160, height=120, n_views=8, room_views=0)
    sim = room_sim(seed=2, width=160, height=120)
    gt = {o["name"]: o for o in sim.ground_truth_objects()}
    base_map = sim_base_map(sim)
    p = Perception(TammaConfig(cache_dir=str(tmp_path / "cache")))
    p.load_scan({"key": "t", "views": views})
    world, task = p.coarse_world({"kind": "stack", "object": "red cube", "target": "yellow cube"}, base_map)
    for key, name in (("object", "red_cube"), ("target", "yellow_cube")):
        o = world.objects[task[key]]
        assert o["category"] == "cube" and o["table"] == gt[name]["table"]
        assert np.linalg.norm(np.asarray(o["centre"]) - gt[name]["centre"]) < 0.02
    with pytest.raises(TaskAborted, match="purple"):
        p.coarse_world({"kind": "stack", "object": "purple cube", "target": "yellow cube"}, base_map)
    # as if the scan had seen the red cube in one view only: a tentative instance, in the world
    # when the task names it, out of it otherwise
    red = next(i for i in p.semantics.instances if p.names[i.id] == task["object"])
    p.semantics.instances.remove(red)
    p.semantics.tentative.append(red)
    w2, t2 = p.coarse_world({"kind": "stack", "object": "red cube", "target": "yellow cube"}, base_map)
    assert t2["object"] == task["object"] and w2.objects[t2["object"]]["tentative"]
    w3, _ = p.coarse_world({"kind": "stack", "object": "yellow cube", "target": "white plate"}, base_map)
    assert task["object"] not in w3.objects and len(w3.objects) == len(world.objects) - 1
    p.semantics.tentative.remove(red)
    p.semantics.instances.append(red)
    out = record_perception_rrd(tmp_path / "ep.rrd", p, world, task, {"instruction": "stack"})
    ents = summarize_rrd(out)
    assert {"/memory/gaussians", "/memory/instances", "/task/query"} <= set(ents), sorted(ents)
    assert sum(e.startswith("/tables/") for e in ents) == 3 and sum(e.startswith("/scan/") for e in ents) == len(views)


def test_the_timer_counts_a_stage_that_is_still_running():
    """The env ends an episode at success while the runner's execution stage still runs: the
    report's times then include that stage up to now (the successful rows had no execution time)."""
    import threading
    import time as _time

    from tamma_lerobot.policies.tamma.pipeline import Timer

    timer = Timer()
    with timer.stage("query"):
        pass
    started, release = threading.Event(), threading.Event()

    def execute():
        with timer.stage("execution"):
            started.set()
            release.wait(5)

    th = threading.Thread(target=execute)
    th.start()
    started.wait(5)
    _time.sleep(0.05)
    now = timer.current()
    assert "execution" not in timer.timings and now["execution"] >= 0.05 and "query" in now
    release.set()
    th.join()
    assert timer.timings["execution"] >= now["execution"] and "execution" not in timer._open


def _assert_same_semantics(a, b):
    """Field by field: arrays equal with their dtype and shape, everything else equal and of the same type
    (numpy scalars count as the Python ones they equal)."""
    import dataclasses

    def same(x, y, where):
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert isinstance(x, np.ndarray) and isinstance(y, np.ndarray), where
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y), where
        elif dataclasses.is_dataclass(x):
            assert type(x) is type(y), where
            for f in dataclasses.fields(x):
                same(getattr(x, f.name), getattr(y, f.name), f"{where}.{f.name}")
        elif isinstance(x, dict):
            assert isinstance(y, dict) and list(x) == list(y), where
            for k in x:
                same(x[k], y[k], f"{where}[{k!r}]")
        elif isinstance(x, (list, tuple)):
            assert type(x) is type(y) and len(x) == len(y), where
            for i, (u, v) in enumerate(zip(x, y, strict=True)):
                same(u, v, f"{where}[{i}]")
        else:
            u, v = (z.item() if isinstance(z, np.generic) else z for z in (x, y))
            assert type(u) is type(v) and u == v, (where, x, y)

    same(a, b, "semantics")


def test_semantics_cache_round_trips_every_field(tmp_path):
    """Arrays + JSON (no pickle): what loads equals what was saved, the optional fields (None colours,
    support, kind, subscene centre), tentative instances and depth fills included."""
    from tamma_lerobot.perception.semantics import ObjectInstance, SceneSemantics
    from tamma_lerobot.policies.tamma.perceive import load_semantics, save_semantics

    rng = np.random.default_rng(0)

    def inst(i, full):
        scores = {"category": {"mug": np.float64(0.9), "bowl": 0.1}, "confidence": 0.8,
                  "shape": {"height": 0.12, "n": 50.0}}
        return ObjectInstance(
            i, "mug", "green", rng.normal(size=3), rng.normal(size=(50, 3)).astype(np.float32),
            np.array([0.1, 0.1, 0.12]), "table_1" if full else None, 3, scores,
            kind="duck" if full else None, yaw=0.3, support_height=0.75 if full else None,
            point_colours=rng.integers(0, 255, (50, 3), dtype=np.uint8) if full else None, views=[0, 2, 5])

    sem = SceneSemantics(
        instances=[inst(0, True), inst(1, False)],
        instance_images=[rng.integers(-1, 3, (12, 16)).astype(np.int16) for _ in range(3)],
        segmentations=[],
        subscenes={"table_1": {"centre": (1.0, 2.0, 0.75), "n_views": 2},
                   "room": {"centre": None, "n_views": 0}},
        depth_fills=[(1, np.array([3, 7], np.int32), np.array([0.5, 0.6], np.float32))],
        tentative=[inst(2, True)],
        registration={"stations": 3, "median_before_mm": 48.7, "skipped": "x",
                      "corrections_T": [[[1000, -200, 393], np.eye(4).tolist()]]},
    )
    path = save_semantics(tmp_path / "semantics.npz", sem)
    _assert_same_semantics(load_semantics(path), sem)
    with np.load(path, allow_pickle=False):  # readable without pickle
        pass
    sem.segmentations = [object()]
    with pytest.raises(ValueError, match="keep_segmentations"):
        save_semantics(tmp_path / "other.npz", sem)


class _RunsCode:
    """A pickle that creates a file when it is loaded: what a writable cache directory could hold."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_perception_caches_semantics_as_data_and_ignores_an_old_pickle(tmp_path):
    """load_scan caches the scan's semantics (.npz) and loads the same semantics from it; a pickle at the
    old cache name is never unpickled: the semantics are rebuilt."""
    import pickle

    from tamma_lerobot.policies.tamma.configuration_tamma import TammaConfig
    from tamma_lerobot.policies.tamma.perceive import Perception
    from tamma_lerobot.sim.tamma_room import TammaRoomSim
    from tamma_lerobot.sim.tamma_room.scan import sim_scan

    with TammaRoomSim(seed=2, width=96, height=72) as sim:
        sim.reset(2)
        views = sim_scan(sim, n_views=4, room_views=0)
    cache = tmp_path / "cache"
    first = Perception(TammaConfig(cache_dir=str(cache)))
    first.load_scan({"views": views})
    (npz,) = cache.glob("semantics_*.npz")
    assert first.report["semantics_cached"] is False and len(first.semantics.instances) > 0
    # the report says how big the scan was and what building from it took
    assert first.report["scan"] == {"views": len(views), "pixels": len(views) * 96 * 72,
                                    "mb": round(len(views) * 96 * 72 * (3 + 4) / 2**20, 1)}
    assert first.report["build_s"]["semantics"] > 0 and first.report["peak_rss_mb"] > 100
    again = Perception(TammaConfig(cache_dir=str(cache)))
    again.load_scan({"views": views})
    assert again.report["semantics_cached"] is True
    _assert_same_semantics(again.semantics, first.semantics)

    marker = tmp_path / "code_ran"
    npz.unlink()
    npz.with_suffix(".pkl").write_bytes(pickle.dumps(_RunsCode(marker)))
    rebuilt = Perception(TammaConfig(cache_dir=str(cache)))
    rebuilt.load_scan({"views": views})
    assert not marker.exists() and rebuilt.report["semantics_cached"] is False
    _assert_same_semantics(rebuilt.semantics, first.semantics)
