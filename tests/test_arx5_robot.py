"""ARX5 follower and leader without hardware: a fake arx5-interface SDK and a fake backend.

What must hold on the real arm: every action is clipped to joint limits, gripper range and
max_relative_target; a failing SDK or camera puts the arm in damping mode and raises one line that
names the device; a missing SDK or CAN interface names the fix.
"""

import types

import numpy as np
import pytest

from tamma_lerobot import rig as rigs
from tamma_lerobot.robots.arx5 import Arx5FaultError, Arx5SetupError, TammaArx5Follower, TammaArx5FollowerConfig
from tamma_lerobot.robots.arx5.arx5_follower import clip_joint_action
from tamma_lerobot.robots.arx5.backends import (
    ArmState,
    Arx5Backend,
    RealArx5Backend,
    _check_can_interface,
    euler_to_matrix,
    matrix_to_euler,
)
from tamma_lerobot.robots.arx5.config_arx5_follower import JOINT_HIGH, JOINT_LOW
from tamma_lerobot.teleoperators.arx5 import LeaderDisconnectedError, TammaArx5Leader, TammaArx5LeaderConfig


@pytest.fixture(autouse=True)
def _clean_rig(tmp_path, monkeypatch):
    rigs.clear()
    yield
    rigs.clear()


class FakeBackend(Arx5Backend):
    kind = "fake"

    def __init__(self, fail_read_after=None, fail_command=False):
        self.q = np.zeros(6)
        self.g = 0.04
        self.commands = []
        self.damped = 0
        self.reads = 0
        self.fail_read_after = fail_read_after
        self.fail_command = fail_command

    def connect(self):
        pass

    def read(self):
        self.reads += 1
        if self.fail_read_after is not None and self.reads > self.fail_read_after:
            raise RuntimeError("CAN bus timeout")
        return ArmState(self.q.copy(), np.zeros(6), np.arange(6.0), self.g, 0.0, 0.1)

    def command_joints(self, q, g):
        if self.fail_command:
            raise RuntimeError("motor 4 over current")
        self.commands.append((np.array(q), g))
        self.q, self.g = np.array(q), g

    def command_eef(self, pose6d, g):
        self.commands.append((np.array(pose6d), g))

    def eef_pose6d(self):
        return np.array([0.3, 0.0, 0.2, 0.0, 0.0, 0.0])

    def damping(self):
        self.damped += 1

    def disconnect(self):
        self.damping()


def follower(backend, **kw):
    cfg = TammaArx5FollowerConfig(backend="real", id="test", **kw)
    robot = TammaArx5Follower(cfg, backend=backend)
    robot.connect()
    return robot


def action(q, g=0.04):
    return {**{f"joint{i + 1}.pos": float(v) for i, v in enumerate(q)}, "gripper.pos": g}


def test_features_match_lerobot_conventions():
    cfg = TammaArx5FollowerConfig(backend="real", observe_velocity=True)
    robot = TammaArx5Follower(cfg, backend=FakeBackend())
    assert list(robot.action_features) == [f"joint{i}.pos" for i in range(1, 7)] + ["gripper.pos"]
    assert "joint3.vel" in robot.observation_features and "joint3.effort" not in robot.observation_features
    eef = TammaArx5Follower(TammaArx5FollowerConfig(backend="real", action_mode="eef"), backend=FakeBackend())
    # lerobot-rollout routes only *.pos / *.vel action keys to the policy
    assert all(k.endswith(".pos") for k in eef.action_features) and "eef_yaw.pos" in eef.action_features


def test_action_clipped_to_step_and_limits():
    be = FakeBackend()
    robot = follower(be, max_relative_target=0.1, max_gripper_step_m=0.01)
    robot.get_observation()
    sent = robot.send_action(action([1.0, -1.0, 0.05, 0.0, 0.0, 0.0], g=0.2))
    q, g = be.commands[-1]
    np.testing.assert_allclose(q, [0.1, -0.05, 0.05, 0, 0, 0])  # joint2's lower limit is -0.05
    assert g == pytest.approx(0.05) and sent["gripper.pos"] == pytest.approx(0.05)
    # without a step limit the joint limits still hold
    clipped = clip_joint_action(np.full(6, 9.0), np.zeros(6), None)
    np.testing.assert_allclose(clipped, JOINT_HIGH)
    clipped = clip_joint_action(np.full(6, -9.0), np.zeros(6), None)
    np.testing.assert_allclose(clipped, JOINT_LOW)


def test_nan_action_is_a_fault_with_damping():
    be = FakeBackend()
    robot = follower(be)
    robot.get_observation()
    with pytest.raises(Arx5FaultError, match="damping"):
        robot.send_action(action([np.nan, 0, 0, 0, 0, 0]))
    assert be.damped == 1 and not be.commands


def test_sdk_failure_mid_episode_damps_and_names_device():
    be = FakeBackend(fail_read_after=3)
    robot = follower(be)
    robot.get_observation()
    robot.get_observation()
    with pytest.raises(Arx5FaultError, match=r"ARX5 arm .*CAN bus timeout.*damping mode"):
        robot.get_observation()
    assert be.damped == 1
    robot.disconnect()  # still possible after a fault, and ends in damping
    assert be.damped == 2


def test_command_failure_damps():
    be = FakeBackend(fail_command=True)
    robot = follower(be)
    robot.get_observation()
    with pytest.raises(Arx5FaultError, match="over current"):
        robot.send_action(action(np.zeros(6)))
    assert be.damped == 1


def test_eef_step_limited():
    be = FakeBackend()
    robot = follower(be, action_mode="eef", max_eef_step_m=0.02)
    robot.get_observation()
    a = {"eef_x.pos": 0.5, "eef_y.pos": 0.0, "eef_z.pos": 0.2, "eef_roll.pos": 0.0, "eef_pitch.pos": 0.0,
         "eef_yaw.pos": 0.0, "gripper.pos": 0.04}
    robot.send_action(a)
    pose, _ = be.commands[-1]
    np.testing.assert_allclose(pose[:3], [0.32, 0.0, 0.2])


def test_euler_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        rpy = rng.uniform([-3, -1.5, -3], [3, 1.5, 3])
        R = euler_to_matrix(rpy)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(euler_to_matrix(matrix_to_euler(R)), R, atol=1e-9)


# ---- the real backend against a fake SDK ---------------------------------------------------------------


def fake_sdk(fail_on_construct=False, fail_state_after=None):
    calls = []

    class JointState:
        def __init__(self, pos, vel=None, torque=None, gripper_pos=0.0):
            self._p = np.asarray(pos, float) if not isinstance(pos, int) else np.zeros(pos)
            self._v = np.zeros(6) if vel is None else np.asarray(vel, float)
            self._t = np.zeros(6) if torque is None else np.asarray(torque, float)
            self.gripper_pos, self.gripper_vel, self.gripper_torque = float(gripper_pos), 0.0, 0.0

        def pos(self):
            return self._p

        def vel(self):
            return self._v

        def torque(self):
            return self._t

    class Controller:
        def __init__(self, model, interface):
            if fail_on_construct:
                raise RuntimeError(f"Failed to open USB-CAN adapter with interface name {interface}")
            self.model, self.interface, self.n = model, interface, 0
            calls.append(("init", model, interface))

        def get_joint_state(self):
            self.n += 1
            if fail_state_after is not None and self.n > fail_state_after:
                raise RuntimeError("receive timeout")
            return JointState(np.full(6, 0.1), np.zeros(6), np.ones(6), 0.03)

        def set_joint_cmd(self, js):
            calls.append(("cmd", js.pos().copy(), js.gripper_pos, js.torque().copy()))

        def set_gain(self, gain):
            calls.append(("gain", gain))

        def set_to_damping(self):
            calls.append(("damping",))

        def reset_to_home(self):
            calls.append(("home",))

    sdk = types.SimpleNamespace(Arx5JointController=Controller, Arx5CartesianController=Controller,
                                JointState=JointState, EEFState=None,
                                Gain=lambda kp, kd, gkp, gkd: ("Gain", tuple(kp), tuple(kd), gkp, gkd))
    return sdk, calls


def test_real_backend_with_fake_sdk(tmp_path):
    (tmp_path / "vcan0").mkdir()
    (tmp_path / "vcan0" / "operstate").write_text("unknown\n")
    sdk, calls = fake_sdk()
    be = RealArx5Backend("X5", "vcan0", sdk=sdk, sys_net=str(tmp_path))
    robot = follower(be)
    obs = robot.get_observation()
    assert obs["joint1.pos"] == pytest.approx(0.1) and obs["gripper.pos"] == pytest.approx(0.03)
    robot.send_action(action(np.full(6, 0.15), g=0.03))
    cmd = [c for c in calls if c[0] == "cmd"][-1]
    np.testing.assert_allclose(cmd[1], np.full(6, 0.15))
    robot.disconnect()
    assert calls[-1] == ("damping",)


def test_real_backend_errors_name_the_fix(tmp_path, monkeypatch):
    with pytest.raises(Arx5SetupError, match=r"not found: plug in the USB-CAN adapter.*ip link set can7 up"):
        _check_can_interface("can7", str(tmp_path))
    (tmp_path / "can0").mkdir()
    (tmp_path / "can0" / "operstate").write_text("down\n")
    with pytest.raises(Arx5SetupError, match="is down"):
        _check_can_interface("can0", str(tmp_path))
    sdk, _ = fake_sdk(fail_on_construct=True)
    (tmp_path / "vcan1").mkdir()
    be = RealArx5Backend("X5", "vcan1", sdk=sdk, sys_net=str(tmp_path))
    with pytest.raises(Arx5SetupError, match="did not answer"):
        be.connect()
    import tamma_lerobot.robots.arx5.backends as backends

    def no_sdk(name):
        raise ImportError(name)

    monkeypatch.setattr(backends.importlib, "import_module", no_sdk)
    with pytest.raises(Arx5SetupError, match=r"lerobot_policy_tamma\[arx5\]"):
        RealArx5Backend("X5", "vcan1", sys_net=str(tmp_path)).connect()


def test_leader_real_back_drivable_and_bilateral(tmp_path):
    (tmp_path / "vcan0").mkdir()
    sdk, calls = fake_sdk()
    be = RealArx5Backend("X5", "vcan0", sdk=sdk, sys_net=str(tmp_path))
    leader = TammaArx5Leader(TammaArx5LeaderConfig(backend="real", interface="vcan0"), backend=be)
    leader.connect()
    gain = [c for c in calls if c[0] == "gain"][0][1]
    assert gain[1] == (0.0,) * 6 and gain[3] == 0.0  # zero stiffness: back-drivable
    rigs.publish("default", "follower_effort", {f"joint{i}.effort": 10.0 for i in range(1, 7)})
    act = leader.get_action()
    assert act["joint2.pos"] == pytest.approx(0.1) and act["gripper.pos"] == pytest.approx(0.03)
    torque = [c for c in calls if c[0] == "cmd"][-1][3]
    np.testing.assert_allclose(torque, np.full(6, -2.0))  # -0.3 * 10 clipped to the 2 N m cap
    leader.disconnect()


def test_leader_disconnect_mid_episode_stops_follower(tmp_path):
    (tmp_path / "vcan0").mkdir()
    sdk, _ = fake_sdk(fail_state_after=1)
    leader = TammaArx5Leader(TammaArx5LeaderConfig(backend="real", interface="vcan0", bilateral=False),
                             backend=RealArx5Backend("X5", "vcan0", sdk=sdk, sys_net=str(tmp_path)))
    fb = FakeBackend()
    follower(fb)  # publishes itself on the default rig
    leader.connect()
    leader.get_action()
    with pytest.raises(LeaderDisconnectedError, match="stopped answering.*damping"):
        leader.get_action()
    assert fb.damped == 1
