"""Small datasets and configs made locally for tests (no hub), and a small TaMMa room reset."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot.configs import FeatureType, PolicyFeature


def dp3_features(n_points: int = 64, state_dim: int = 9, action_dim: int = 4, channels: int = 3):
    inputs = {
        "observation.pointcloud": PolicyFeature(FeatureType.STATE, (n_points, channels)),
        "observation.state": PolicyFeature(FeatureType.STATE, (state_dim,)),
    }
    outputs = {"action": PolicyFeature(FeatureType.ACTION, (action_dim,))}
    return inputs, outputs


def make_tiny_pointcloud_dataset(
    root: Path,
    repo_id: str = "local/tiny_pc",
    n_episodes: int = 2,
    n_frames: int = 30,
    n_points: int = 64,
    seed: int = 0,
):
    """A LeRobotDataset v3 whose actions are a smooth function of a moving point cloud, so that a
    policy can overfit it: the cloud is a blob translated along a per-episode line and the action
    is the blob's velocity plus the state."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        "observation.pointcloud": {"dtype": "float32", "shape": (n_points, 3), "names": ["x", "y", "z"]},
        "observation.state": {"dtype": "float32", "shape": (9,), "names": None},
        "action": {"dtype": "float32", "shape": (4,), "names": None},
    }
    ds = LeRobotDataset.create(repo_id, fps=10, features=features, root=root, robot_type="synthetic", use_videos=False)
    rng = np.random.default_rng(seed)
    blob = rng.normal(scale=0.05, size=(n_points, 3)).astype(np.float32)
    for ep in range(n_episodes):
        direction = np.array([np.cos(ep), np.sin(ep), 0.1 * ep], dtype=np.float32)
        for t in range(n_frames):
            centre = direction * (t / n_frames)
            state = np.concatenate([centre, centre * 0.5, -centre]).astype(np.float32)
            action = np.concatenate([direction * 0.5, [np.sin(t / 5.0)]]).astype(np.float32)
            ds.add_frame(
                {
                    "observation.pointcloud": blob + centre,
                    "observation.state": state,
                    "action": action,
                    "task": "move the blob",
                }
            )
        ds.save_episode()
    ds.finalize()
    return ds


class PlannerSnapshot:
    """A ``PandaPlanner``'s state as it is now, to put back later: every attribute (containers copied,
    so the scene, the allowed pairs and the attachment of the moment are kept, not shared), and
    attributes set after the snapshot (a test's stand-in for ``planner.ik``...) removed. Geometry caches
    built later are dropped with them and rebuilt on the next check."""

    def __init__(self, planner):
        self.planner = planner
        self._state = {k: self._copy(v) for k, v in vars(planner).items()}

    @staticmethod
    def _copy(v):
        return type(v)(v) if isinstance(v, (dict, set, list)) else v

    def restore(self) -> None:
        now = vars(self.planner)
        for k in set(now) - set(self._state):
            del now[k]
        now.update({k: self._copy(v) for k, v in self._state.items()})


def reset_small_room(rig: str, seed: int, **env_kw):
    """A 64x48 pick & place room with a 2-view scan per table, reset at ``seed`` with ``env_kw`` and
    closed: ``(observation, info, scan views, scan key, the simulator's true base pose)``."""
    from tamma_lerobot import rig as rigs
    from tamma_lerobot.envs.tamma_room import TammaRoomEnv

    env = TammaRoomEnv(task="pick_place", width=64, height=48, scan_views=2, room_views=0, rig=rig, **env_kw)
    try:
        obs, info = env.reset(seed=seed)
        scan = rigs.get(rig, "scan")
        return obs, info, scan["views"], scan["key"], np.asarray(env.sim.base_pose())
    finally:
        env.close()


def run_policy_episode(env, obs, cfg, instruction: str, stop=None):
    """Run the TaMMa policy's episode job for ``instruction`` against ``env`` (reset, its first
    observation ``obs``) through ``executor.RobotLink``, as ``lerobot-eval`` feeds it, until the env
    ends it, the job is done or ``stop(reports)`` says so, with ``cfg.templates`` as the process's
    templates meanwhile (the catalogue's again after). Returns ``(link, reports)`` (the published
    reports, the last one the latest)."""
    from tamma_lerobot.objects import categories
    from tamma_lerobot.policies.tamma.executor import Observation, RobotLink
    from tamma_lerobot.policies.tamma.pipeline import make_episode_job
    from tamma_lerobot.robots.mobile_panda.kinematics import pose7_to_matrix

    reports: list[dict] = []
    categories.use_templates(cfg.templates)
    try:
        link = RobotLink(make_episode_job(cfg, instruction, reports.append), env.sim.control_period_s)
        for _ in range(env._max_episode_steps):
            a = obs["agent_pos"]
            o = Observation(a[:7], float(a[7]), a[8:11], rgb=obs["pixels"]["wrist"], depth_m=obs["wrist_depth"],
                            T_map_cam=pose7_to_matrix(obs["wrist_pose"].astype(float)))
            obs, _, term, trunc, _ = env.step(link.exchange(o))
            if term or trunc or link.done.is_set() or (stop is not None and stop(reports)):
                break
        link.stop()
    finally:
        categories.use_templates("catalogue")
    return link, reports
