"""MetaWorldPointCloudEnv: camera geometry truth, observation contract, seeding, LeRobot wiring."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from tamma_lerobot.envs.metaworld_pc import (  # noqa: E402
    OBS_POINTCLOUD,
    MetaWorldPointCloudEnv,
    MetaWorldPointCloudEnvConfig,
    MetaWorldTaskError,
    expert_policy,
)

TASK = "door-open-v3"
# Geom groups MuJoCo renders by default (0, 1, 2): mj_ray must see what the renderer sees.
VISIBLE_GROUPS = np.array([1, 1, 1, 0, 0, 0], dtype=np.uint8)


@pytest.fixture(scope="module")
def env():
    e = MetaWorldPointCloudEnv(TASK)
    e.reset(seed=0)
    yield e
    e.close()


def _pixel_ray_world(env, u: float, v: float) -> tuple[np.ndarray, np.ndarray]:
    K, T = env.intrinsics, env.T_world_cam
    ray_cam = np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
    return T[:3, 3], T[:3, :3] @ ray_cam, ray_cam


def test_T_world_cam_is_a_rigid_transform(env):
    R = env.T_world_cam[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_depth_pixels_unproject_onto_mujoco_raycast_hits(env):
    """Ground truth independent of the renderer: MuJoCo's own ray cast through each pixel
    centre (using our intrinsics and T_world_cam) must hit where the rendered depth says."""
    model, data = env.unwrapped_metaworld.model, env.unwrapped_metaworld.data
    env.reset(seed=0)
    depth_m = env.render_depth_m()
    errs = []
    geom_id = np.zeros(1, dtype=np.int32)
    for v in range(4, env.depth_hw[0], 10):
        for u in range(4, env.depth_hw[1], 10):
            origin, dir_world, ray_cam = _pixel_ray_world(env, u, v)
            norm = np.linalg.norm(dir_world)
            dist = mujoco.mj_ray(model, data, origin, dir_world / norm, VISIBLE_GROUPS, 1, -1, geom_id)
            if dist < 0 or depth_m[v, u] >= env.far_m:
                continue
            hit = origin + dist * dir_world / norm
            p_world = env.T_world_cam[:3, :3] @ (ray_cam * depth_m[v, u]) + origin
            errs.append(np.linalg.norm(hit - p_world))
    errs = np.array(errs)
    assert errs.size > 100
    # Pixel centres on silhouette edges may differ; the bulk must agree to the millimetre.
    assert np.median(errs) < 1e-3
    assert np.mean(errs < 0.01) > 0.95


@pytest.mark.parametrize("p_world", [(0.3, 0.9, 0.0), (-0.3, 0.5, 0.0), (0.2, 0.45, 0.0), (0.4, 0.6, 0.0)])
def test_table_point_projects_and_unprojects_back(env, p_world):
    """Project a table-top point (MetaWorld's table top is z = 0) into the depth image, read the
    depth there and unproject: it must land on the table, within a pixel footprint (~1 cm)."""
    env.reset(seed=0)
    K, T = env.intrinsics, env.T_world_cam
    p_cam = np.linalg.inv(T) @ np.array([*p_world, 1.0])
    u, v = K.fx * p_cam[0] / p_cam[2] + K.cx, K.fy * p_cam[1] / p_cam[2] + K.cy
    ui, vi = int(round(u)), int(round(v))
    assert 0 <= ui < K.width and 0 <= vi < K.height
    depth_m = env.render_depth_m()[vi, ui]
    _, _, ray_cam = _pixel_ray_world(env, ui, vi)
    back = T[:3, :3] @ (ray_cam * depth_m) + T[:3, 3]
    assert abs(back[2]) < 2e-3, f"table pixel unprojects to z={back[2]:.4f} m, expected 0"
    assert np.linalg.norm(back - np.array(p_world)) < 0.012


def test_observation_shapes_dtypes_and_crop(env):
    obs, info = env.reset(seed=1)
    assert info["is_success"] is False
    assert obs["pointcloud"].shape == (512, 3) and obs["pointcloud"].dtype == np.float32
    assert obs["agent_pos"].shape == (9,) and obs["agent_pos"].dtype == np.float32
    assert env.observation_space.contains(obs)
    pc = obs["pointcloud"]
    assert (pc >= np.array(env.crop_min) - 1e-6).all() and (pc <= np.array(env.crop_max) + 1e-6).all()
    mw = env.unwrapped_metaworld
    np.testing.assert_allclose(obs["agent_pos"][:3], mw.tcp_center, atol=1e-6)
    np.testing.assert_allclose(obs["agent_pos"][3:6], mw.get_body_com("rightpad"), atol=1e-6)


def test_color_cloud_has_rgb_in_unit_range():
    e = MetaWorldPointCloudEnv(TASK, n_points=256, use_pc_color=True)
    try:
        obs, _ = e.reset(seed=0)
        assert obs["pointcloud"].shape == (256, 6)
        rgb = obs["pointcloud"][:, 3:]
        assert rgb.min() >= 0.0 and rgb.max() <= 1.0 and rgb.std() > 0.01
    finally:
        e.close()


def test_same_seed_same_scene_across_instances(env):
    other = MetaWorldPointCloudEnv(TASK)
    try:
        a, _ = env.reset(seed=7)
        rand_a = env.unwrapped_metaworld._last_rand_vec.copy()
        b, _ = other.reset(seed=7)
        np.testing.assert_array_equal(a["pointcloud"], b["pointcloud"])
        np.testing.assert_array_equal(a["agent_pos"], b["agent_pos"])
        np.testing.assert_array_equal(rand_a, other.unwrapped_metaworld._last_rand_vec)
        c, _ = env.reset(seed=8)
        assert not np.array_equal(rand_a, env.unwrapped_metaworld._last_rand_vec)
        assert not np.array_equal(a["pointcloud"], c["pointcloud"])
    finally:
        other.close()


def test_actions_are_clipped(env):
    env.reset(seed=3)
    big, *_ = env.step(np.array([7.0, -7.0, 5.0, 3.0]))
    env.reset(seed=3)
    unit, *_ = env.step(np.array([1.0, -1.0, 1.0, 1.0]))
    np.testing.assert_array_equal(big["agent_pos"], unit["agent_pos"])


def test_truncates_at_episode_length():
    e = MetaWorldPointCloudEnv("reach-v3", episode_length=5, n_points=64)
    try:
        e.reset(seed=0)
        flags = [e.step(np.zeros(4))[2:4] for _ in range(5)]
        assert [tr for _, tr in flags] == [False] * 4 + [True]
        assert not any(te for te, _ in flags)
        assert e._max_episode_steps == 5
    finally:
        e.close()


def test_expert_solves_door_open(env):
    policy = expert_policy(TASK)
    env.reset(seed=0)
    for _ in range(200):
        _, _, terminated, truncated, info = env.step(policy.get_action(env.last_raw_obs.copy()))
        assert "is_success" in info
        if terminated or truncated:
            break
    assert info["is_success"] and terminated


def test_render_is_rgb_uint8(env):
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8 and frame.std() > 5


def test_clear_errors():
    with pytest.raises(MetaWorldTaskError, match="door-open-v3"):
        MetaWorldPointCloudEnv("door-opne-v3")
    with pytest.raises(MetaWorldTaskError, match="n_points"):
        MetaWorldPointCloudEnv(TASK, n_points=0)
    with pytest.raises(MetaWorldTaskError, match="unknown MetaWorld task"):
        MetaWorldPointCloudEnvConfig(task="nope-v3")


def test_config_features_and_vector_env_feed_lerobot():
    from lerobot.envs.configs import EnvConfig
    from lerobot.envs.factory import make_env, make_env_config
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation

    assert EnvConfig.get_choice_class("metaworld_pc") is MetaWorldPointCloudEnvConfig
    cfg = make_env_config("metaworld_pc", task=TASK, n_points=128, episode_length=20)
    feats = env_to_policy_features(cfg)
    assert feats["observation.state"].shape == (9,)
    assert feats[OBS_POINTCLOUD].shape == (128, 3)
    assert feats["action"].shape == (4,)

    envs = make_env(cfg, n_envs=1)
    vec = envs["metaworld_pc"][0]
    try:
        assert isinstance(vec, gym.vector.SyncVectorEnv)
        obs, _ = vec.reset(seed=[0])
        batch = preprocess_observation(obs)
        assert batch[OBS_POINTCLOUD].shape == (1, 128, 3) and batch[OBS_POINTCLOUD].dtype == torch.float32
        state = batch["observation.state"]
        assert state.shape == (1, 9) and state.dtype == torch.float32
        assert list(vec.call("task_description"))[0] == "Open a door with a revolving joint"
        assert vec.call("_max_episode_steps")[0] == 20
        assert vec.unwrapped.metadata["render_fps"] == 80
        _, _, _, _, info = vec.step(np.zeros((1, 4), dtype=np.float32))
        assert "is_success" in info
    finally:
        vec.close()


def test_pixels_for_image_policies_are_the_recorded_video_frames():
    """--env.include_pixels=true feeds LeRobot's image policies the frame the recorder stores as
    observation.images.corner2 (env.render()), rendered once per step."""
    from lerobot.envs.utils import env_to_policy_features, preprocess_observation

    env = MetaWorldPointCloudEnv(TASK, include_pixels=True)
    try:
        obs, _ = env.reset(seed=3)
        frame = obs["pixels"]["corner2"]
        assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
        assert env.render() is frame
        plain = MetaWorldPointCloudEnv(TASK)
        plain.reset(seed=3)
        assert np.array_equal(plain.render(), frame)
        plain.close()
        batch = preprocess_observation({k: (v if k != "pixels" else {"corner2": v["corner2"][None]})
                                        for k, v in obs.items()})
        assert batch["observation.images.corner2"].shape == (1, 3, 256, 256)
    finally:
        env.close()
    cfg = MetaWorldPointCloudEnvConfig(task=TASK, include_pixels=True)
    assert env_to_policy_features(cfg)["observation.images.corner2"].shape == (3, 256, 256)
