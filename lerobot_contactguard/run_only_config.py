"""lerobot's training half of the policy contract for policies that are run, never trained.

``PreTrainedConfig`` asks every policy type for the frames a training batch needs and for its optimiser and
scheduler; the scripted benchmark policy and the guarded policy have none. Mixed in before ``PreTrainedConfig``.
"""

from __future__ import annotations

from lerobot.optim import AdamWConfig


class RunOnlyConfig:
    """No delta indices (a batch is one frame), no scheduler; ``get_optimizer_preset`` raises ``NOT_TRAINED``."""

    NOT_TRAINED: str = "this policy type is not trained."
    """Why ``lerobot-train`` cannot train the type, and what to do instead (set by each subclass)."""

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> AdamWConfig:
        raise NotImplementedError(self.NOT_TRAINED)

    def get_scheduler_preset(self) -> None:
        return None
