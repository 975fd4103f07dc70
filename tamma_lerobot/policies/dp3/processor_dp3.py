"""Pre/post-processing pipelines for DP3, saved with every checkpoint.

pre:  [depth -> cloud, when trained on clouds made from recorded depth] -> rename -> add batch dim -> device -> min-max normalise state and action ->
      point-cloud normalisation (min-max per xyz(rgb) channel, or identity)
post: unnormalise action -> cpu
"""

from __future__ import annotations

from typing import Any

import torch

from lerobot.configs import FeatureType, NormalizationMode
from lerobot.processor import (
    NormalizerProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)

from .configuration_dp3 import OBS_POINTCLOUD, DP3Config


def make_dp3_pre_post_processors(
    config: DP3Config,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Build DP3's processors. The point cloud is typed STATE by LeRobot's dataset features, so it
    gets its own normaliser step whose mode is ``config.pointcloud_normalization``; the shared
    normaliser skips it."""
    s = make_default_policy_processor_steps(config, dataset_stats)
    features = {**config.input_features, **config.output_features}
    s.normalize.normalize_observation_keys = {k for k in config.input_features if k != OBS_POINTCLOUD}
    pc_mode = (
        NormalizationMode.MIN_MAX if config.pointcloud_normalization == "min_max" else NormalizationMode.IDENTITY
    )
    pc_stats = None
    if dataset_stats is not None and OBS_POINTCLOUD in dataset_stats:
        pc_stats = {OBS_POINTCLOUD: dataset_stats[OBS_POINTCLOUD]}
    normalize_pc = NormalizerProcessorStep(
        features={OBS_POINTCLOUD: features[OBS_POINTCLOUD]},
        norm_map={FeatureType.STATE: pc_mode},
        stats=pc_stats,
        normalize_observation_keys={OBS_POINTCLOUD},
    )
    input_steps = [s.rename_observations, s.add_batch_dim, s.to_device, s.normalize, normalize_pc]
    if config.pointcloud_from_depth:
        from tamma_lerobot.processors.pointcloud_steps import DepthToCloudStep

        # first, on the host: a robot's depth image becomes the cloud the policy was trained on
        input_steps.insert(0, DepthToCloudStep(**config.pointcloud_from_depth))
    return make_policy_processor_pipelines(
        input_steps=input_steps,
        output_steps=[s.unnormalize, s.to_cpu],
    )
