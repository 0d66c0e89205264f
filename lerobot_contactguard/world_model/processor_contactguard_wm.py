"""Pre/post processors of ``contactguard_wm``: lerobot's standard steps.

Preprocessor: rename observations -> add batch dim -> device -> normalise (``action`` and
``observation.state`` MEAN_STD from the dataset stats; images pass through as float in [0, 1]).
The encoder resizes images to ``image_size`` itself, so no resizing step is needed here.
Postprocessor: unnormalise -> cpu (the world model emits no actions; kept for lerobot's tools).
"""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline, make_default_pre_post_processors

from .configuration_contactguard_wm import ContactGuardWMConfig


def make_contactguard_wm_pre_post_processors(
    config: ContactGuardWMConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """lerobot's default pipeline pair for ``config`` (normalisation stats from ``dataset_stats``)."""
    return make_default_pre_post_processors(config, dataset_stats)
