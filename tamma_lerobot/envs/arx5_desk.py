"""``--env.type=tamma_arx5_desk``: the simulated ARX5 desk tasks as a gym env for ``lerobot-eval``.

The observation is what a policy trained on ``lerobot-record`` demonstrations of the sim robot sees
after ``tamma-add-pointclouds``: ``agent_pos`` = the 6 joint positions (rad) and the gripper opening
(m) in the follower's feature order, and ``pointcloud`` = the D435 depth rendered, rounded to uint16
millimetres as the camera delivers it, and turned into ``n_points`` points in the arm's base frame
by the same ``tamma_depth_to_cloud`` step the dataset conversion and the deployed policy use.
Actions are joint targets + gripper, through the follower's safety clipping.

``info``: ``is_success`` (from simulator state), ``completion_time_s`` (simulated seconds when the
task first succeeded, else None), ``task``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from tamma_lerobot.cameras.sim_rgbd import depth_m_to_mm_u16
from tamma_lerobot.processors.pointcloud_steps import DepthToCloudStep
from tamma_lerobot.robots.arx5.arx5_follower import clip_gripper, clip_joint_action

OBS_POINTCLOUD = "observation.pointcloud"
STATE_DIM = 7
ACTION_DIM = 7
# The seed paper's demo lengths at 10 Hz; evaluation allows 1.5x.
TASK_STEPS = {"bowl": 150, "drawer": 100, "lemon_bowl": 300, "lemon_drawer": 400}


# Workspace crop in the arm's base frame (metres): the desk in front of the arm with every object
# range of robots/arx5/desk_tasks.md inside, the desk plane itself (z = 0) excluded by 5 mm.
DESK_CROP_MIN = (0.05, -0.35, 0.005)
DESK_CROP_MAX = (0.70, 0.45, 0.40)


def desk_crop_box() -> tuple[list[float], list[float]]:
    return list(DESK_CROP_MIN), list(DESK_CROP_MAX)


def cloud_step_for(sim, n_points: int, crop_min=None, crop_max=None, depth_key="observation.images.d435_depth"):
    """The depth -> cloud step for a desk simulator's camera (base frame, desk workspace box)."""
    if crop_min is None or crop_max is None:
        crop_min, crop_max = desk_crop_box()
    intr = sim.camera_intrinsics
    return DepthToCloudStep(fx=intr.fx, fy=intr.fy, cx=intr.cx, cy=intr.cy, width=intr.width, height=intr.height,
                            depth_unit="mm", depth_key=depth_key,
                            T_base_cam=np.asarray(sim.T_base_cam, dtype=float).tolist(),
                            crop_min=list(crop_min), crop_max=list(crop_max), n_points=n_points)


class Arx5DeskEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str = "bowl", episode_length: int | None = None, n_points: int = 1024,
                 width: int = 640, height: int = 480, noise: bool = False, control_hz: float = 10.0,
                 crop_min=None, crop_max=None, max_relative_target: float | None = 0.25,
                 max_gripper_step_m: float | None = 0.03, terminate_on_success: bool = True,
                 episode_log: str | None = None):
        from tamma_lerobot.sim.arx5_desk import Arx5DeskSim

        super().__init__()
        self.task = task
        self._max_episode_steps = int(episode_length or int(1.5 * TASK_STEPS[task]))
        self.n_points = n_points
        self.sim = Arx5DeskSim(task, control_hz=control_hz, width=width, height=height, noise=noise)
        self.cloud_step = cloud_step_for(self.sim, n_points, crop_min, crop_max)
        self.max_relative_target, self.max_gripper_step_m = max_relative_target, max_gripper_step_m
        self.terminate_on_success = terminate_on_success
        self.render_mode = "rgb_array"
        self.observation_space = spaces.Dict({
            "pointcloud": spaces.Box(-np.inf, np.inf, (n_points, 3), np.float32),
            "agent_pos": spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32),
        })
        self.action_space = spaces.Box(-np.inf, np.inf, (ACTION_DIM,), np.float32)
        self._steps = 0
        self._completion: float | None = None
        self._last_rgb: np.ndarray | None = None
        self.episode_log = episode_log
        self._seed: int | None = None

    def _state(self) -> tuple[np.ndarray, float]:
        js = self.sim.joint_state()
        return np.asarray(js["pos"], dtype=np.float64), float(js["gripper_pos"])

    def _observation(self) -> dict:
        q, g = self._state()
        rgb, depth_m = self.sim.render_rgbd()
        self._last_rgb = rgb
        cloud = self.cloud_step.frame_to_cloud(depth_m_to_mm_u16(depth_m))
        return {"pointcloud": cloud.astype(np.float32), "agent_pos": np.array([*q, g], dtype=np.float32)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.sim.reset(seed)
        self._seed = seed
        self._steps = 0
        self._completion = None
        return self._observation(), {"is_success": False, "task": self.task, "completion_time_s": None}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(ACTION_DIM)
        q, g = self._state()
        target = clip_joint_action(a[:6], q, self.max_relative_target)
        grip = clip_gripper(float(a[6]), g, self.max_gripper_step_m)
        self.sim.step(target, grip)
        self._steps += 1
        success = bool(self.sim.is_success())
        if success and self._completion is None:
            self._completion = float(self.sim.time_s)
        terminated = self.terminate_on_success and success
        truncated = self._steps >= self._max_episode_steps and not terminated
        info = {"is_success": success, "task": self.task, "completion_time_s": self._completion}
        if (terminated or truncated) and self.episode_log:
            self._log_episode(success)
        return self._observation(), float(success), terminated, truncated, info

    def _log_episode(self, success: bool) -> None:
        """One JSON line per finished episode (lerobot-eval keeps only success and rewards)."""
        import json

        with open(self.episode_log, "a") as f:
            f.write(json.dumps({"task": self.task, "seed": self._seed, "success": success, "steps": self._steps,
                                "completion_time_s": self._completion, "noise": bool(self.sim.noise)}) + "\n")

    def render(self) -> np.ndarray:
        return self._last_rgb if self._last_rgb is not None else self.sim.render_rgb()

    def close(self):
        self.sim.close()


@EnvConfig.register_subclass("tamma_arx5_desk")
@dataclass
class Arx5DeskEnvConfig(EnvConfig):
    """The simulated ARX5 desk: ``task`` in bowl, drawer, lemon_bowl, lemon_drawer; ``noise`` turns
    on the D435-like depth noise; ``n_points`` and the crop box must match the training clouds
    (``tamma-add-pointclouds`` uses the same defaults)."""

    task: str = "bowl"
    fps: int = 10
    episode_length: int | None = None
    n_points: int = 1024
    width: int = 640
    height: int = 480
    noise: bool = False
    crop_min: list[float] | None = None
    crop_max: list[float] | None = None
    episode_log: str | None = None  # JSON lines: seed, success, completion_time_s per finished episode
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(
        default_factory=lambda: {ACTION: ACTION, "agent_pos": OBS_STATE, "pointcloud": OBS_POINTCLOUD}
    )

    def __post_init__(self):
        if self.task not in TASK_STEPS:
            raise ValueError(f"env.task={self.task!r}: use one of {sorted(TASK_STEPS)}")
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,)),
            "pointcloud": PolicyFeature(type=FeatureType.STATE, shape=(self.n_points, 3)),
        }

    @property
    def gym_kwargs(self) -> dict:
        return {"task": self.task, "episode_length": self.episode_length, "n_points": self.n_points,
                "width": self.width, "height": self.height, "noise": self.noise,
                "control_hz": float(self.fps), "crop_min": self.crop_min, "crop_max": self.crop_max,
                "episode_log": self.episode_log}

    def create_envs(self, n_envs: int, use_async_envs: bool = False) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        fns = [functools.partial(Arx5DeskEnv, **self.gym_kwargs) for _ in range(n_envs)]
        kwargs: dict[str, Any] = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
        if use_async_envs and n_envs > 1:
            return {self.type: {0: gym.vector.AsyncVectorEnv(fns, context="forkserver", **kwargs)}}
        return {self.type: {0: gym.vector.SyncVectorEnv(fns, **kwargs)}}
