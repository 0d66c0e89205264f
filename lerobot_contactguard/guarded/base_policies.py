"""What the guarded policy knows of lerobot base policies beyond the ``PreTrainedPolicy`` API: the one place
a lerobot upgrade touches.

The facts relied on (lerobot 0.6.1, ``policies/act`` and ``policies/diffusion``):

- A chunked policy's ``select_action`` plans through ``self.predict_action_chunk``, so wrapping that method
  on the instance sees every new chunk (lerobot's rollout wraps it the same way for torch.compile), and the
  policy's queues and ensembling stay untouched.
- ``n_action_steps``: the actions of a chunk that ``select_action`` executes before it plans again.
- ACT with ``temporal_ensemble_coeff`` set plans a whole chunk every tick and executes one blended action.
- Diffusion: ``diffusion.conditional_sample`` returns ``horizon`` actions from the oldest of its
  ``n_obs_steps`` observations, and ``predict_action_chunk`` keeps ``n_action_steps`` of them. Its
  ``select_action`` adds the stacked-images key to the batch before planning, and ``predict_action_chunk``
  reads its observation queues for the keys of the batch it is given.
- A trained policy directory holds ``config.json`` (with ``type``), its weights and, from ``lerobot-train``,
  ``train_config.json`` naming the training dataset's ``root``.
"""

import json
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from lerobot.configs import PreTrainedConfig
from lerobot.policies import get_policy_class
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor

logger = logging.getLogger(__name__)

ChunkCallback = Callable[[Tensor, dict[str, Tensor]], None]
"""Called with every chunk (1, T, A) a base policy plans in ``select_action``, and the batch it planned from."""


class BasePolicyAdapter:
    """A base policy's planning, as the guarded policy needs it; one per base policy instance.

    Wraps ``policy.predict_action_chunk`` on the instance: every chunk the policy plans (in its normalised
    action space) is passed to ``on_chunk`` and returned unchanged.

    Args:
        policy: a chunked lerobot policy (ACT, with or without temporal ensembling; Diffusion).
        on_chunk: called with each planned chunk (1, T, A) and the batch it was planned from.

    Attributes:
        ensembling: True under ACT's temporal ensembling (``temporal_ensemble_coeff`` set): a chunk is
            planned every tick and only its first action, blended, is executed.
    """

    def __init__(self, policy: PreTrainedPolicy, on_chunk: ChunkCallback):
        self.ensembling: bool = getattr(policy.config, "temporal_ensemble_coeff", None) is not None
        self._n_action_steps: int | None = getattr(policy.config, "n_action_steps", None)
        self._on_chunk = on_chunk
        self._predict = policy.predict_action_chunk  # the policy's own, unwrapped
        self._full_horizon = _full_horizon_hook(policy)
        self._planned_keys: dict[str, Tensor] = {}
        policy.predict_action_chunk = self._planned_chunk

    def reset(self) -> None:
        """New episode: forgets the batch of the last planned chunk."""
        self._planned_keys = {}

    def sample(self, batch: dict[str, Tensor]) -> Tensor:
        """A new chunk (1, T, A) normalised, not passed to ``on_chunk`` (e.g. a re-planning candidate).

        ``batch``: this tick's preprocessed observation; the keys the policy added to the batch of its last
        plan (Diffusion's stacked images) are filled in, so that Diffusion reads this tick's queues."""
        return self._predict({**self._planned_keys, **batch})

    def full_horizon(self, chunk: Tensor) -> Tensor:
        """The whole predicted horizon (1, T_full, A) from the current step of a chunk (1, T, A) just planned:
        Diffusion's ``horizon - n_obs_steps + 1`` steps, not only its ``n_action_steps``; other policies'
        chunks as they are."""
        return self._full_horizon(chunk)

    def executed_steps(self, chunk_length: int) -> int:
        """Actions of a new chunk of ``chunk_length`` steps that the policy executes before it plans again:
        1 under temporal ensembling, else ``n_action_steps`` (at most the chunk)."""
        if self.ensembling:
            return 1
        return min(self._n_action_steps or chunk_length, chunk_length)

    def remaining_end(self, plan_length: int, executed: int) -> int:
        """End (exclusive) of what the policy would still have executed of a plan of ``plan_length`` steps
        of which it executes ``executed``: the whole plan under temporal ensembling (its actions blend into
        the next ticks' actions), else the executed part."""
        return plan_length if self.ensembling else executed

    def _planned_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        chunk = self._predict(batch, **kwargs)  # (1, T, A) normalised
        self._planned_keys = batch
        self._on_chunk(chunk, batch)
        return chunk


def load_base_policy(directory: str | Path, device: str | None = None) -> PreTrainedPolicy:
    """A trained lerobot policy directory, loaded strictly (a missing weight is an error, not a log line);
    ``device`` overrides the saved one (None: keep it)."""
    config = PreTrainedConfig.from_pretrained(directory)
    if device is not None:
        config.device = device
    return get_policy_class(config.type).from_pretrained(directory, config=config, strict=True)


def base_action_names(base_dir: Path, base_config: PreTrainedConfig) -> list[str] | None:
    """A base policy's action names: its config's, else its training dataset's (when stored locally)."""
    names = getattr(base_config, "action_feature_names", None)
    if names:
        return list(names)
    train_config = base_dir / "train_config.json"
    if not train_config.is_file():
        return None
    root = json.loads(train_config.read_text()).get("dataset", {}).get("root")
    info = Path(root) / "meta" / "info.json" if root else None
    if info is None or not info.is_file():
        return None
    return json.loads(info.read_text())["features"]["action"].get("names")


def _full_horizon_hook(policy: PreTrainedPolicy) -> Callable[[Tensor], Tensor]:
    """``full(chunk) -> (1, T_full, A)``: the policy's whole predicted horizon from the current step.

    Diffusion samples ``horizon`` actions from the oldest observation and queues only ``n_action_steps`` of
    them (``generate_actions``); its ``conditional_sample`` is wrapped on the instance to keep the rest.
    Other policies' chunks are their full horizon already.
    """
    model = getattr(policy, "diffusion", None)
    sample = getattr(model, "conditional_sample", None)
    n_obs_steps = getattr(policy.config, "n_obs_steps", None)
    if sample is None or n_obs_steps is None:
        return lambda chunk: chunk
    captured: dict[str, Tensor] = {}

    def conditional_sample(*args: Any, **kwargs: Any) -> Tensor:
        captured["horizon"] = sampled = sample(*args, **kwargs)  # (B, horizon, A)
        return sampled

    def full(chunk: Tensor) -> Tensor:
        sampled = captured.pop("horizon", None)
        if sampled is None:
            return chunk
        horizon = sampled[:, n_obs_steps - 1 :]  # (B, horizon - n_obs_steps + 1, A)
        if not torch.equal(horizon[:, : chunk.shape[1]], chunk):
            logger.warning(
                "ContactGuard: the sampled horizon does not extend the chunk; judging the chunk only."
            )
            return chunk
        return horizon

    model.conditional_sample = conditional_sample
    return full
