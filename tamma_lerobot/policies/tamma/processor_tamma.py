"""TaMMa's processors: LeRobot's rename, batch dimension and device steps in; CPU out. Nothing is
normalised: the policy works in metres, radians and pixels."""

from __future__ import annotations

from typing import Any

import torch

from lerobot.processor import PolicyAction, PolicyProcessorPipeline
from lerobot.processor.factory import make_default_policy_processor_steps, make_policy_processor_pipelines

from .configuration_tamma import TammaConfig


def make_tamma_pre_post_processors(
    config: TammaConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    s = make_default_policy_processor_steps(config, dataset_stats)
    return make_policy_processor_pipelines(input_steps=[s.rename_observations, s.add_batch_dim, s.to_device],
                                           output_steps=[s.to_cpu])
