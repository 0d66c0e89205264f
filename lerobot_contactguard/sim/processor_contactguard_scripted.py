"""Pre/post processors of ``contactguard_scripted``: lerobot's standard steps with identity normalisation
(the planner reads and writes robot units)."""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_contactguard_scripted import ContactGuardScriptedConfig


def make_contactguard_scripted_pre_post_processors(
    config: ContactGuardScriptedConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """lerobot's default pipeline pair for ``config`` (identity normalisation: no stats needed)."""
    return make_default_pre_post_processors(config, dataset_stats)
