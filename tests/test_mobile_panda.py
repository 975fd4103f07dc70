"""The mobile Panda robot class without hardware: a fake backend, a fake panda-python, and the fake
Slamware server.

What must hold on the real robot: every arm action is clipped to the URDF's joint limits, the step
limit and the joint velocity limits; base velocities to 1 m/s, 1 rad/s and the fence; a failing arm,
base or camera stops the base, holds the arm and raises one line naming the device; the wrist camera
pose is FK of the measured joints composed with the base pose.
"""

import math
import types

import numpy as np
import pytest

from tamma_lerobot import rig as rigs
from tamma_lerobot.robots.mobile_panda import (
    MobilePandaFault,
    MobilePandaSetupError,
    NavigationGoalFailed,
    TammaMobilePanda,
    TammaMobilePandaConfig,
)
from tamma_lerobot.robots.mobile_panda import geometry
from tamma_lerobot.robots.mobile_panda.assets import ARM_JOINTS, ARM_Q_HIGH, ARM_Q_LOW, ARM_QD_MAX, READY_Q, panda_urdf
from tamma_lerobot.robots.mobile_panda.backends import MobileBackend, MobileState, RealMobileBackend
from tamma_lerobot.robots.mobile_panda.kinematics import PandaKinematics, matrix_to_pose7, pose7_to_matrix
from tamma_lerobot.robots.mobile_panda.mobile_panda import clip_arm_action, clip_base_velocity


@pytest.fixture(autouse=True)
def _clean_rig():
    rigs.clear()
    yield
    rigs.clear()


class FakeCamera:
    """Stands in for a LeRobot camera; fails after ``fail_after`` reads."""

    def __init__(self, fail_after=None):
        self.is_connected = False
        self.reads = 0
        self.fail_after = fail_after

    def connect(self):
        self.is_connected = True

    def disconnect(self):
        self.is_connected = False

    def camera_info(self):
        return {"type": "fake", "intrinsics": geometry.camera_intrinsics(64, 48)}

    def read_latest(self):
        self.reads += 1
        if self.fail_after is not None and self.reads > self.fail_after:
            raise TimeoutError("no frame within 200 ms")
        return np.zeros((48, 64, 3), np.uint8)

    def read_latest_depth(self):
        return np.full((48, 64, 1), 812, np.uint16)  # 0.812 m everywhere


class FakeBackend(MobileBackend):
    kind = "fake"

    def __init__(self, fail_read_after=None):
        self.q = np.asarray(READY_Q, float)
        self.g = 0.04
        self.pose = np.array([1.0, 2.0, 0.5])
        self.arm_cmds, self.base_cmds, self.goals = [], [], []
        self.stops = 0
        self.reads = 0
        self.fail_read_after = fail_read_after
        self._kin = PandaKinematics()

    def read(self):
        self.reads += 1
        if self.fail_read_after is not None and self.reads > self.fail_read_after:
            raise ConnectionError("FCI connection lost")
        return MobileState(self.q.copy(), np.zeros(7), np.zeros(7), self.g, self.pose.copy(), np.zeros(2), "idle")

    def command_arm(self, q, g):
        self.arm_cmds.append((np.array(q), g))
        self.q, self.g = np.array(q), g

    def command_base_velocity(self, v, w):
        self.base_cmds.append((v, w))

    def command_base_goal(self, x, y, yaw):
        self.goals.append((x, y, yaw))

    def T_map_cam(self, st):
        return self._kin.T_map_cam(st.base_pose, st.q)

    def safe_stop(self):
        self.stops += 1


def make_robot(backend=None, camera=None, **cfg):
    from tamma_lerobot.cameras.sim_rgbd import TammaSimRGBDCameraConfig

    config = TammaMobilePandaConfig(backend="real", cameras={"wrist": TammaSimRGBDCameraConfig(width=64, height=48)},
                                    **cfg)
    return TammaMobilePanda(config, backend=backend or FakeBackend(), cameras={"wrist": camera or FakeCamera()})


def test_limits_match_the_urdf():
    import pinocchio as pin

    m = pin.buildModelFromUrdf(str(panda_urdf()))
    ids = [m.getJointId(j) for j in ARM_JOINTS]
    idx = [m.joints[i].idx_q for i in ids]
    np.testing.assert_allclose(m.lowerPositionLimit[idx], ARM_Q_LOW, atol=1e-4)
    np.testing.assert_allclose(m.upperPositionLimit[idx], ARM_Q_HIGH, atol=1e-4)
    np.testing.assert_allclose(m.velocityLimit[[m.joints[i].idx_v for i in ids]], ARM_QD_MAX, atol=1e-4)


def test_features_and_routing_names():
    robot = make_robot()
    obs = robot.observation_features
    assert [k for k in obs if k.startswith("panda_joint")] == [f"{j}.pos" for j in ARM_JOINTS]
    assert {"gripper.pos", "base_x.pos", "base_y.pos", "base_yaw.pos", "wrist_cam_qw.pos"} <= set(obs)
    assert obs["wrist"] == (48, 64, 3) and obs["wrist_depth"] == (48, 64, 1)
    # lerobot-rollout routes only .pos / .vel actions
    assert all(k.endswith((".pos", ".vel")) for k in robot.action_features)
    assert {"base_x.vel", "base_yaw.vel"} <= set(robot.action_features)
    goal = make_robot(base_action="goal")
    assert {"base_goal_x.pos", "base_goal_y.pos", "base_goal_yaw.pos"} <= set(goal.action_features)


def test_arm_action_clipped_to_limits_step_and_velocity():
    present = np.asarray(READY_Q, float)
    far = present + 5.0
    q = clip_arm_action(far, present, max_step=0.2, period_s=0.1)
    assert np.all(q <= np.asarray(ARM_Q_HIGH) + 1e-12)
    assert np.all(np.abs(q - present) <= np.minimum(0.2, np.asarray(ARM_QD_MAX) * 0.1) + 1e-12)
    # joint 4's upper limit (-0.0698) binds before the step limit
    q = clip_arm_action(present + np.array([0, 0, 0, 3.0, 0, 0, 0]), present, max_step=None, period_s=10.0)
    assert q[3] == pytest.approx(ARM_Q_HIGH[3])


def test_tcp_speed_capped_at_the_papers_0_2_mps():
    from tamma_lerobot.robots.mobile_panda.mobile_panda import limit_tcp_step

    kin = PandaKinematics()
    q0 = np.asarray(READY_Q, float)
    q1 = q0 + np.array([0.2, 0.2, 0.0, 0.2, 0.0, 0.0, 0.0])
    assert np.linalg.norm(kin.T_arm(q1, "panda_hand_tcp")[:3, 3] - kin.T_arm(q0, "panda_hand_tcp")[:3, 3]) > 0.05
    q = limit_tcp_step(kin, q0, q1, 0.02)
    step = np.linalg.norm(kin.T_arm(q, "panda_hand_tcp")[:3, 3] - kin.T_arm(q0, "panda_hand_tcp")[:3, 3])
    assert 0.015 < step <= 0.02
    d = (q - q0) / np.linalg.norm(q - q0)
    assert np.allclose(d, (q1 - q0) / np.linalg.norm(q1 - q0))  # same direction in joint space
    np.testing.assert_array_equal(limit_tcp_step(kin, q0, q0 + 1e-4, 0.02), q0 + 1e-4)  # small steps pass


def test_base_velocity_caps_and_fence():
    v, w, fenced = clip_base_velocity(3.0, -5.0, np.zeros(3), None)
    assert (v, w, fenced) == (geometry.BASE_MAX_LIN_MPS, -geometry.BASE_MAX_ANG_RPS, False)
    fence = [-1.0, -1.0, 1.0, 1.0]
    # facing +x at x=0.8: driving forward leaves the fence within 0.5 s -> stopped; turning still allowed
    assert clip_base_velocity(0.8, 0.3, np.array([0.8, 0.0, 0.0]), fence) == (0.0, 0.3, True)
    # backing away from the fence is fine
    assert clip_base_velocity(-0.5, 0.0, np.array([0.8, 0.0, 0.0]), fence)[0] == -0.5
    # outside the fence: only motions that do not go further out
    assert clip_base_velocity(0.5, 0.0, np.array([1.5, 0.0, math.pi]), fence)[0] == 0.5
    assert clip_base_velocity(0.5, 0.0, np.array([1.5, 0.0, 0.0]), fence)[0] == 0.0


def test_observation_camera_pose_is_fk_composed_with_base():
    robot = make_robot()
    robot.connect()
    obs = robot.get_observation()
    pose7 = [obs[f"wrist_{k}.pos"] for k in ("cam_x", "cam_y", "cam_z", "cam_qw", "cam_qx", "cam_qy", "cam_qz")]
    kin = PandaKinematics()
    T_expected = geometry.base_pose_matrix(1.0, 2.0, 0.5) @ geometry.T_BASE_ARM @ kin.T_arm(READY_Q) \
        @ geometry.T_HAND_CAM
    np.testing.assert_allclose(pose7_to_matrix(pose7), T_expected, atol=1e-9)
    np.testing.assert_allclose(pose7_to_matrix(matrix_to_pose7(T_expected)), T_expected, atol=1e-12)
    assert obs["base_yaw.pos"] == pytest.approx(0.5)
    info = rigs.get("default", "camera/wrist")
    assert np.asarray(info["T_hand_cam"]).shape == (4, 4) and info["mount"] == "panda_hand"
    robot.disconnect()
    assert robot.backend.stops >= 1


def test_send_action_clips_and_routes_base():
    be = FakeBackend()
    robot = make_robot(be, fence=[-3.0, -3.0, 3.0, 3.0])
    robot.connect()
    act = {f"{j}.pos": q + 1.0 for j, q in zip(ARM_JOINTS, READY_Q, strict=True)}
    act.update({"gripper.pos": 0.5, "base_x.vel": 2.0, "base_yaw.vel": 0.1})
    sent = robot.send_action(act)
    assert sent["gripper.pos"] <= 0.04 + robot.config.max_gripper_step_m + 1e-12
    assert sent["base_x.vel"] == geometry.BASE_MAX_LIN_MPS and be.base_cmds[-1] == (1.0, 0.1)
    assert np.all(np.abs(be.arm_cmds[-1][0] - np.asarray(READY_Q)) <= robot.config.max_relative_target + 1e-12)


def test_goal_outside_fence_refused_and_stops():
    be = FakeBackend()
    robot = make_robot(be, base_action="goal", fence=[-3.0, -3.0, 3.0, 3.0])
    robot.connect()
    act = {f"{j}.pos": q for j, q in zip(ARM_JOINTS, READY_Q, strict=True)}
    act.update({"gripper.pos": 0.04, "base_goal_x.pos": 1.0, "base_goal_y.pos": 1.0, "base_goal_yaw.pos": 0.0})
    robot.send_action(act)
    assert be.goals == [(1.0, 1.0, 0.0)]
    act["base_goal_x.pos"] = 9.0
    with pytest.raises(NavigationGoalFailed, match="outside the base fence"):
        robot.send_action(act)
    assert be.stops >= 1


def test_nan_action_stops_the_robot():
    be = FakeBackend()
    robot = make_robot(be)
    robot.connect()
    act = {k: 0.0 for k in robot.action_features}
    act["panda_joint3.pos"] = float("nan")
    with pytest.raises(MobilePandaFault, match="non-finite"):
        robot.send_action(act)
    assert be.stops == 1 and not be.arm_cmds


def test_arm_failure_mid_episode_stops_and_names_device():
    be = FakeBackend(fail_read_after=3)
    robot = make_robot(be)
    robot.connect()
    robot.get_observation()
    robot.get_observation()
    with pytest.raises(MobilePandaFault, match=r"mobile Panda \(fake\) failed \(ConnectionError: FCI"):
        robot.get_observation()
    assert be.stops == 1


def test_camera_failure_mid_episode_stops_and_names_camera():
    be = FakeBackend()
    robot = make_robot(be, camera=FakeCamera(fail_after=1))
    robot.connect()
    robot.get_observation()
    with pytest.raises(MobilePandaFault, match="camera 'wrist'"):
        robot.get_observation()
    assert be.stops == 1


# ---- real backend with a fake panda-python ---------------------------------------------------------


def fake_panda_py(fail_connect=False):
    calls = types.SimpleNamespace(controls=[], moves=[], grasps=[], stopped=0, q=np.asarray(READY_Q, float))

    class Panda:
        def __init__(self, host):
            if fail_connect:
                raise RuntimeError(f"libfranka: Connection to FCI failed ({host})")

        def start_controller(self, ctrl):
            calls.ctrl = ctrl

        def stop_controller(self):
            calls.stopped += 1

        def get_state(self):
            return types.SimpleNamespace(q=calls.q.copy(), dq=np.zeros(7), tau_J=np.zeros(7))

    class JointPosition:
        def set_control(self, q):
            calls.controls.append(np.asarray(q))
            calls.q = np.asarray(q, float)

    class Gripper:
        def __init__(self, host):
            self.width = 0.08

        def move(self, width, speed):
            calls.moves.append(width)
            self.width = width
            return True

        def grasp(self, width, speed, force, eps_in, eps_out):
            calls.grasps.append((width, force))
            self.width = width
            return True

        def read_once(self):
            return types.SimpleNamespace(width=self.width)

    mod = types.SimpleNamespace(Panda=Panda, controllers=types.SimpleNamespace(JointPosition=JointPosition),
                                libfranka=types.SimpleNamespace(Gripper=Gripper))
    return mod, calls


class FakeSlamwareClient:
    def __init__(self):
        self.pose = (0.5, -0.2, 0.1)
        self.moves, self.cancels = [], 0

    def get_pose(self):
        return self.pose

    def move_to(self, x, y, yaw=None, precise=True):
        self.moves.append((x, y, yaw))
        return len(self.moves)

    def rotate(self, angle):
        self.moves.append(("rotate", angle))
        return len(self.moves)

    def action_status(self, action_id):
        return types.SimpleNamespace(done=True, succeeded=True)

    def cancel(self):
        self.cancels += 1


def test_real_backend_with_fake_sdks():
    mod, calls = fake_panda_py()
    client = FakeSlamwareClient()
    be = RealMobileBackend("172.16.0.2", "127.0.0.1", 1448, 1.0, panda_py_module=mod, slamware_client=client)
    be.connect()
    st = be.read()
    np.testing.assert_allclose(st.base_pose, client.pose)
    be.command_arm(np.asarray(READY_Q) + 0.01, 0.02)  # closing: a 5 N grasp, off the control loop
    be._gripper_worker.wait_idle()
    be.command_arm(np.asarray(READY_Q) + 0.01, 0.06)
    be._gripper_worker.wait_idle()
    assert calls.grasps and calls.grasps[0][1] == geometry.GRIPPER_FORCE_N
    assert calls.moves[-1] == 0.06
    be.command_base_goal(1.0, 2.0, 0.3)
    be.command_base_goal(1.0, 2.0, 0.3)  # the same goal is not sent twice
    assert client.moves == [(1.0, 2.0, 0.3)]
    be.command_base_velocity(0.5, 0.0)  # becomes a short MoveTo ahead
    x, y, _ = client.moves[-1]
    assert x == pytest.approx(0.5 + 0.25 * math.cos(0.1)) and y == pytest.approx(-0.2 + 0.25 * math.sin(0.1))
    be.safe_stop()
    assert calls.stopped == 1 and client.cancels == 1


def test_real_backend_errors_name_the_fix(monkeypatch):
    mod, _ = fake_panda_py(fail_connect=True)
    be = RealMobileBackend("10.0.0.9", "127.0.0.1", 1448, 1.0, panda_py_module=mod,
                           slamware_client=FakeSlamwareClient())
    with pytest.raises(MobilePandaSetupError, match="FCI at 10.0.0.9.*enable FCI"):
        be.connect()
    import builtins

    real_import = builtins.__import__

    def no_panda(name, *a, **k):
        if name.startswith("panda_py"):
            raise ImportError("No module named 'panda_py'")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_panda)
    be = RealMobileBackend("10.0.0.9", "127.0.0.1", 1448, 1.0, slamware_client=FakeSlamwareClient())
    with pytest.raises(MobilePandaSetupError, match=r"lerobot_policy_tamma\[franka\]"):
        be.connect()


def test_real_robot_against_fake_slamware_server():
    """The whole robot on the real backend: fake panda-python, our Slamware client, the fake REST
    agent on 127.0.0.1. A goal is driven to; a refused action stops the robot with the endpoint named."""
    import time

    from tamma_lerobot.robots.mobile_panda.fake_slamware import FakeSlamware
    from tamma_lerobot.robots.mobile_panda.slamware import SlamwareClient

    mod, calls = fake_panda_py()
    grid = np.zeros((40, 60), np.uint8)
    grid[10:20, 30:45] = 100  # a table
    pois = [{"id": "1", "pose": {"x": 0.9, "y": -0.2, "yaw": 0.0}, "metadata": {"display_name": "table_a", "z": 0.72}}]
    with FakeSlamware(pose=(0.0, 0.0, 0.0), linear_speed_mps=5.0, angular_speed_radps=10.0, grid=grid,
                      map_origin_m=(-1.0, -1.0), pois=pois) as fake:
        client = SlamwareClient("127.0.0.1", fake.port, timeout_s=1.0, retries=1, backoff_s=0.01)
        be = RealMobileBackend("172.16.0.2", "127.0.0.1", fake.port, 1.0, panda_py_module=mod, slamware_client=client)
        robot = make_robot(be, base_action="goal", fence=[-2.0, -2.0, 2.0, 2.0])
        robot.connect()
        assert be.pois() == [{"name": "table_a", "x": 0.9, "y": -0.2, "z": 0.72}]
        occ = be.base_map()
        assert occ.occupied.sum() == 150 and occ.origin_xy == (-1.0, -1.0)
        assert occ.occupied[occ.world_to_cell((0.5 + 0.025, -0.5 + 0.025))[0], occ.world_to_cell((0.525, -0.475))[1]]
        act = {f"{j}.pos": q for j, q in zip(ARM_JOINTS, READY_Q, strict=True)}
        act.update({"gripper.pos": 0.08, "base_goal_x.pos": 0.5, "base_goal_y.pos": 0.2, "base_goal_yaw.pos": 0.0})
        robot.send_action(act)
        deadline = time.monotonic() + 5.0
        while be.read().goal_status != "reached" and time.monotonic() < deadline:
            time.sleep(0.02)
        obs = robot.get_observation()
        assert be.read().goal_status == "reached"
        assert obs["base_x.pos"] == pytest.approx(0.5, abs=1e-3) and obs["base_y.pos"] == pytest.approx(0.2, abs=1e-3)
        assert fake.request_count("POST", "/api/core/motion/v1/actions") == 1
        fake.fail_next_action = "blocked by an obstacle"
        act["base_goal_x.pos"] = 0.0
        robot.send_action(act)
        deadline = time.monotonic() + 5.0
        while be.read().goal_status == "moving" and time.monotonic() < deadline:
            time.sleep(0.02)
        with pytest.raises(NavigationGoalFailed, match="blocked by an obstacle"):
            robot.send_action(act)
        assert calls.stopped == 1
        be.panda.start_controller(be.ctrl)  # the operator restarts
        be._goal_status = "idle"
        fake.refuse_actions = 503
        act["base_goal_x.pos"] = -0.5
        with pytest.raises(MobilePandaFault, match="/api/core/motion/v1/actions"):
            robot.send_action(act)
        assert calls.stopped == 2  # the arm controller was stopped
        robot.disconnect()


def test_the_robot_is_a_mobile_manipulator_for_the_task_runner():
    """``RobotManipulator`` gives ``skills.TaskRunner`` a connected robot of any backend: a step sends
    the pending command through ``send_action`` (its safety clipping included) and reads the new
    state; a backend that fails mid-step stops the robot and says which device failed."""
    from tamma_lerobot.robots.mobile_panda.manipulator import RobotManipulator
    from tamma_lerobot.robots.mobile_panda.mobile_panda import MobilePandaFault
    from tamma_lerobot.skills import MobileManipulator

    backend = FakeBackend()
    robot = make_robot(backend=backend)
    robot.connect()
    try:
        m = RobotManipulator(robot, realtime=False)
        assert isinstance(m, MobileManipulator) and m.control_period_s == pytest.approx(robot.period_s)
        q0 = m.arm_q()
        m.set_arm_target(q0 + 0.005)
        m.set_gripper(0.035)
        m.set_base_velocity(0.3, -0.2)
        m.step()
        assert np.allclose(m.arm_q(), q0 + 0.005) and backend.base_cmds[-1] == pytest.approx((0.3, -0.2))
        assert m.gripper_width() == pytest.approx(0.035) and m.time_s == pytest.approx(robot.period_s)
        kin = PandaKinematics()
        assert np.allclose(m.T_map_tcp(), kin.T_map_tcp(tuple(backend.pose), q0 + 0.005))
        q1, p1 = m.arm_q(), m.T_map_tcp()[:3, 3]
        m.set_arm_target(q1 + 1.0)  # far: send_action holds the TCP to 0.2 m/s (2 cm per period)
        m.step()
        moved = np.linalg.norm(m.T_map_tcp()[:3, 3] - p1)
        assert 0 < moved <= robot.config.max_tcp_speed_mps * robot.period_s + 1e-6
        assert np.abs(m.arm_q() - q1).max() < 1.0 and not m.is_stable()
        m.set_arm_target(m.arm_q())
        m.step()
        assert m.is_stable()
        # the closed loop's look: one wrist frame, depth in metres, posed where the observation says
        assert m.has_wrist_depth  # the wrist camera records depth (its config says so; nothing read)
        f = m.wrist_view()
        obs = robot.get_observation()
        assert f.rgb.shape == (48, 64, 3) and f.depth.shape == (48, 64) and f.depth.dtype == np.float32
        assert np.allclose(f.depth, 0.812)
        assert f.intrinsics.width == 64 and f.intrinsics.fx == pytest.approx(geometry.camera_intrinsics(64, 48)["fx"])
        from tamma_lerobot.robots.mobile_panda.kinematics import pose7_to_matrix

        assert np.allclose(f.T_map_cam, pose7_to_matrix([obs[k] for k in robot._cam_pose_names]))
        backend.fail_read_after = backend.reads
        stops = backend.stops
        with pytest.raises(MobilePandaFault, match="FCI connection lost"):
            m.step()
        assert backend.stops > stops
    finally:
        robot.disconnect()
