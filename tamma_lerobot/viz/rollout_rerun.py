"""Rerun recording of one DP3 rollout on MetaWorld: point clouds, predicted action chunks as 3-D
trajectories of the gripper, the executed path, and the camera frustum. Saved as an ``.rrd`` file
that ``rerun FILE`` opens later.

Entity paths (timeline ``step``):
    world/pointcloud          Points3D, coloured by height
    world/camera              Transform3D + Pinhole (the point-cloud camera)
    world/predicted_chunk     LineStrips3D: gripper targets of the latest predicted chunk
    world/executed            LineStrips3D: the gripper path so far
    world/gripper             Points3D: current tool centre point
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch


def height_colors(points: np.ndarray) -> np.ndarray:
    """uint8 RGB by height (blue low, yellow high) so depth structure reads at a glance."""
    z = points[:, 2]
    t = (z - z.min()) / max(float(np.ptp(z)), 1e-6)
    return (np.stack([t, 0.3 + 0.5 * t, 1.0 - t], axis=1) * 255).astype(np.uint8)


def chunk_to_gripper_targets(tcp_m: np.ndarray, chunk: np.ndarray, action_scale: float) -> np.ndarray:
    """MetaWorld actions are end-effector displacements scaled by ``action_scale`` (metres per unit):
    integrate a chunk (K, 4) from the current tool centre point into K+1 positions."""
    deltas = np.clip(chunk[:, :3], -1.0, 1.0) * action_scale
    return np.vstack([tcp_m[None], tcp_m[None] + np.cumsum(deltas, axis=0)])


def record_rollout_rrd(
    checkpoint: Path | str,
    task: str,
    path: Path | str,
    *,
    n_points: int = 512,
    seed: int = 1000,
    max_steps: int = 200,
    device: str = "cpu",
) -> Path:
    import rerun as rr

    from lerobot.envs.utils import preprocess_observation
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.utils.constants import ACTION
    from tamma_lerobot.envs.metaworld_pc import MetaWorldPointCloudEnv
    from tamma_lerobot.policies.dp3 import DP3Policy

    checkpoint = Path(checkpoint)
    path = Path(path)
    policy = DP3Policy.from_pretrained(checkpoint).to(device).eval()
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(checkpoint))
    env = MetaWorldPointCloudEnv(task, n_points=n_points)

    rr.init("tamma_dp3_rollout", spawn=False)
    rr.save(str(path))
    obs, _ = env.reset(seed=seed)
    intr = env.intrinsics
    rr.log(
        "world/camera",
        rr.Transform3D(translation=env.T_world_cam[:3, 3], mat3x3=env.T_world_cam[:3, :3]),
        static=True,
    )
    rr.log(
        "world/camera",
        rr.Pinhole(
            focal_length=[intr.fx, intr.fy],
            principal_point=[intr.cx, intr.cy],
            resolution=[intr.width, intr.height],
            camera_xyz=rr.ViewCoordinates.RDF,
        ),
        static=True,
    )
    action_scale = float(getattr(env.unwrapped_metaworld, "action_scale", 0.01))
    executed = []
    policy.reset()
    success = False
    for step in range(max_steps):
        rr.set_time("step", sequence=step)
        pc = obs["pointcloud"]
        rr.log("world/pointcloud", rr.Points3D(pc[:, :3], colors=height_colors(pc[:, :3]), radii=0.004))
        tcp = obs["agent_pos"][:3].astype(np.float64)
        executed.append(tcp)
        rr.log("world/gripper", rr.Points3D([tcp], radii=0.012, colors=[[255, 80, 80]]))
        rr.log("world/executed", rr.LineStrips3D([np.asarray(executed)], colors=[[255, 80, 80]]))
        batch = {k: v[None] for k, v in obs.items()}
        with torch.inference_mode():
            action = policy.select_action(pre(preprocess_observation(batch)))
            if len(policy._queues[ACTION]) == policy.config.n_action_steps - 1:
                chunk = torch.stack([action, *policy._queues[ACTION]], dim=1)  # (1, K, A), normalised
                chunk = post(chunk)[0].numpy()
                targets = chunk_to_gripper_targets(tcp, chunk, action_scale)
                rr.log("world/predicted_chunk", rr.LineStrips3D([targets], colors=[[80, 200, 255]]))
            action = post(action)[0].numpy()
        obs, _, terminated, truncated, info = env.step(action)
        success = success or bool(info["is_success"])
        if terminated or truncated:
            break
    rr.log("summary", rr.TextDocument(f"task {task}, seed {seed}: success={success}, steps={step + 1}"), static=True)
    env.close()
    rr.disconnect()
    return path
