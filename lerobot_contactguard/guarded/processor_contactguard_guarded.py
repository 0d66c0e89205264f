"""Processors of a guarded policy: the base policy's, passed through, plus the two views the guard needs.

The guarded policy runs inside the base policy's pipelines (lerobot-eval / lerobot-rollout load them from the
composed directory's top level). Between them it sees normalised tensors; the guard wants robot units and
camera frames in [0, 1]. ``BaseActionSpace`` and ``RawObservationView`` undo the base policy's normalisation
with its own stats, through lerobot's normaliser steps.
"""

from pathlib import Path
from typing import Any

from lerobot.configs import PreTrainedConfig
from lerobot.policies import make_pre_post_processors
from lerobot.processor import (
    NormalizerProcessorStep,
    PolicyProcessorPipeline,
    TransitionKey,
    UnnormalizerProcessorStep,
    create_transition,
)
from torch import Tensor

from lerobot_contactguard.guard.frames import CAMERA_PREFIX

from .configuration_contactguard_guarded import BASE_POLICY_DIR, ContactGuardGuardedConfig


def make_contactguard_guarded_pre_post_processors(
    config: ContactGuardGuardedConfig, dataset_stats: dict[str, dict[str, Tensor]] | None = None
) -> tuple[PolicyProcessorPipeline, PolicyProcessorPipeline]:
    """The base policy's processors, loaded from the composed directory ``config.pretrained_path``.

    lerobot calls this only without a pretrained path; a guarded policy always has one (its base policy's
    processors are saved in it), so ``dataset_stats`` cannot replace them and must be None.
    """
    if config.pretrained_path is None:
        raise ValueError(
            "contactguard_guarded has no processors of its own: load a composed directory "
            "(contactguard-compose) with --policy.path=DIR, or build GuardedPolicy(base, guard, "
            "preprocessor=..., postprocessor=...) from the base policy's processors."
        )
    if dataset_stats is not None:
        raise ValueError(
            "contactguard_guarded uses the base policy's saved stats; do not pass dataset_stats."
        )
    return load_base_processors(Path(config.pretrained_path))


def load_base_processors(directory: Path) -> tuple[PolicyProcessorPipeline, PolicyProcessorPipeline]:
    """The base policy's processors saved in ``directory`` (the composed dir or the base policy's own)."""
    base_config = PreTrainedConfig.from_pretrained(directory / BASE_POLICY_DIR)
    return make_pre_post_processors(base_config, pretrained_path=str(directory))


def _find_step(pipeline: PolicyProcessorPipeline, step_type: type) -> Any | None:
    return next((step for step in pipeline.steps if isinstance(step, step_type)), None)


class BaseActionSpace:
    """The base policy's normalised action space <-> robot units, with its postprocessor's stats.

    A postprocessor without an unnormaliser (a policy that outputs robot units) gives the identity.
    """

    def __init__(self, postprocessor: PolicyProcessorPipeline):
        unnormalizer = _find_step(postprocessor, UnnormalizerProcessorStep)
        self._unnormalize = unnormalizer
        self._normalize = None
        if unnormalizer is not None:
            self._normalize = NormalizerProcessorStep(
                features=unnormalizer.features, norm_map=unnormalizer.norm_map, stats=unnormalizer.stats
            )

    def to_robot(self, actions: Tensor) -> Tensor:
        """(..., A) normalised -> (..., A) robot units."""
        return self._apply(self._unnormalize, actions)

    def to_policy(self, actions: Tensor) -> Tensor:
        """(..., A) robot units -> (..., A) the base policy's normalised space."""
        return self._apply(self._normalize, actions)

    @staticmethod
    def _apply(step: Any | None, actions: Tensor) -> Tensor:
        if step is None:
            return actions
        return step(create_transition(action=actions))[TransitionKey.ACTION]


class RawObservationView:
    """Camera frames (and state) of a preprocessed batch, with the base preprocessor's normalisation undone.

    ACT and Diffusion normalise images with MEAN_STD dataset stats, so the batch the policy sees is not the
    [0, 1] frame the world model was trained on. Frames are clamped to [0, 1] after inversion (float error).
    """

    def __init__(self, preprocessor: PolicyProcessorPipeline, keys: list[str]):
        normalizer = _find_step(preprocessor, NormalizerProcessorStep)
        self.keys = list(keys)
        self._unnormalize = None
        if normalizer is not None:
            self._unnormalize = UnnormalizerProcessorStep(
                features=normalizer.features, norm_map=normalizer.norm_map, stats=normalizer.stats
            )

    def __call__(self, batch: dict[str, Any]) -> dict[str, Tensor]:
        """Preprocessed batch -> {key: (B, 3, H, W) in [0, 1] for cameras, (B, S) for state}."""
        observation = {key: batch[key] for key in self.keys if key in batch}
        if self._unnormalize is not None:
            observation = self._unnormalize(create_transition(observation=observation))[
                TransitionKey.OBSERVATION
            ]
        return {
            key: value.clamp(0.0, 1.0) if key.startswith(CAMERA_PREFIX) else value
            for key, value in observation.items()
        }


__all__ = [
    "BaseActionSpace",
    "RawObservationView",
    "load_base_processors",
    "make_contactguard_guarded_pre_post_processors",
]
