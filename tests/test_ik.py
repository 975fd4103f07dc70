"""pinocchio IK/FK against MuJoCo's kinematics of the same ARX5 model, and eef mode in sim."""

import numpy as np
import pytest

from tamma_lerobot.planning.ik import IKError, arx5_ik
from tamma_lerobot.sim.arx5_desk import HOME_Q, JOINT_HIGH, JOINT_LOW, Arx5DeskSim


@pytest.fixture(scope="module")
def sim():
    s = Arx5DeskSim("bowl", width=64, height=48)
    yield s
    s.close()


def test_fk_equals_mujoco(sim):
    ik = arx5_ik()
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(JOINT_LOW, JOINT_HIGH)
        np.testing.assert_allclose(ik.fk(q), sim.fk(q), atol=1e-9)


def test_ik_round_trip(sim):
    ik = arx5_ik()
    rng = np.random.default_rng(1)
    for _ in range(10):
        T = sim.fk(rng.uniform(0.7 * JOINT_LOW, 0.7 * JOINT_HIGH))
        r = ik.solve(T, HOME_Q)
        T2 = sim.fk(r.q)  # checked on MuJoCo's kinematics, not pinocchio's
        assert np.linalg.norm(T2[:3, 3] - T[:3, 3]) < 1e-3
        cos = np.clip((np.trace(T2[:3, :3].T @ T[:3, :3]) - 1) / 2, -1, 1)
        assert np.degrees(np.arccos(cos)) < 0.5
        assert np.all(r.q >= JOINT_LOW - 1e-9) and np.all(r.q <= JOINT_HIGH + 1e-9)


def test_unreachable_pose_is_a_clear_error():
    T = np.eye(4)
    T[:3, 3] = [2.0, 0.0, 0.5]
    with pytest.raises(IKError, match="out of reach"):
        arx5_ik(restarts=2).solve(T)


def test_follower_eef_mode_in_sim():
    from tamma_lerobot import rig
    from tamma_lerobot.cameras.sim_rgbd import TammaSimRGBDCameraConfig
    from tamma_lerobot.robots.arx5 import TammaArx5Follower, TammaArx5FollowerConfig
    from tamma_lerobot.robots.arx5.backends import matrix_to_pose6d

    rig.clear()
    robot = TammaArx5Follower(TammaArx5FollowerConfig(
        action_mode="eef", max_eef_step_m=0.02, rig="eef",
        cameras={"d435": TammaSimRGBDCameraConfig(width=64, height=48, rig="eef")}))
    robot.connect()
    try:
        start = matrix_to_pose6d(robot.backend.sim.tcp_pose())
        goal = start.copy()
        goal[0] += 0.06
        keys = ["eef_x", "eef_y", "eef_z", "eef_roll", "eef_pitch", "eef_yaw"]
        for _ in range(8):
            robot.get_observation()
            robot.send_action({**{f"{k}.pos": float(v) for k, v in zip(keys, goal)}, "gripper.pos": 0.04})
        end = matrix_to_pose6d(robot.backend.sim.tcp_pose())
        assert np.linalg.norm(end[:3] - goal[:3]) < 0.01  # reached in 0.02 m steps
    finally:
        robot.disconnect()
        rig.clear()
