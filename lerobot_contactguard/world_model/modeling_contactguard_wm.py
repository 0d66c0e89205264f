"""ContactGuard world model (policy type ``contactguard_wm``), trained with ``lerobot-train``.

Time indexing. A training sample at dataset frame ``t`` holds C+L observation frames (window frames
``w = 0 .. C+L-1`` = dataset frames ``t+1-C .. t+L``; ``observation_delta_indices = range(1-C, L+1)``)
and L actions (``action_delta_indices = range(L)``: action ``i`` is the one at dataset frame ``t+i``).
Target ``i`` (i = 0 .. L-1) is window frame ``i+C`` (dataset frame ``t+i+1``); it is predicted from the
C real latents of window frames ``i .. i+C-1`` and the single action ``u_i`` = action at window frame
``i+C-1`` = dataset frame ``t+i``, the one that drives the last context frame to the target:

    z_hat_{i+C} = P(z_{i:i+C-1}, u_i).

Teacher forcing runs the L windows as one batch of B*L windows. A rollout slides the same window,
appending each prediction: ``rollout(context, actions)[:, k]`` is the latent after ``actions[:, k]``.
"""

import hashlib
import json
from pathlib import Path
from typing import Any

import draccus
import numpy as np
import torch
import torch.nn.functional as F
from einops import rearrange
from lerobot.configs import PreTrainedConfig
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_STATE
from torch import Tensor, nn

from .configuration_contactguard_wm import ContactGuardWMConfig
from .forecaster import LatentForecaster
from .layers import ActionEmbedder, MultiViewEncoder, Predictor
from .sigreg import SIGReg

# Config fields that say where/how a model runs, not what it computes: left out of the fingerprint.
_RUNTIME_FIELDS = (
    "device",
    "use_amp",
    "push_to_hub",
    "repo_id",
    "private",
    "tags",
    "license",
    "pretrained_path",
    "pretrained_revision",
)
# Fields added after models were first saved, with the value every earlier model implicitly had: left out of
# the fingerprint while they hold it, so that guards saved before the field existed still load.
_LATER_FIELDS = {
    "view_fusion": "mean",
    "forecast_horizon": 0,
    "forecast_landmarks": 0,
    "forecast_plan_residual": False,
    "forecast_segments": 1,
    "frame_stride": 1,
    "contact_weight": 1.0,
    "contact_action_names": None,
    "contact_min_change": 0.5,
}
_NORM_EPS = 1e-8  # lerobot's NormalizerProcessorStep epsilon: (x - mean) / (std + eps)


def _stat(stats: dict | None, key: str, name: str, dim: int, default: float) -> Tensor:
    """The (dim,) ``stats[key][name]`` as float32, or ``default`` where the stats do not have it."""
    if not stats or key not in stats or name not in stats[key]:
        return torch.full((dim,), default)
    value = torch.as_tensor(np.asarray(stats[key][name]), dtype=torch.float32).reshape(-1)
    if value.numel() != dim:
        raise ValueError(f"dataset_stats['{key}']['{name}'] has {value.numel()} values, expected {dim}.")
    return value


class ContactGuardWMPolicy(PreTrainedPolicy):
    """Latent world model: encode multi-view observations, predict latents under actions.

    Inference API (tensors on the policy's device; images float in [0, 1], any size; actions and state in
    the model's normalised space, see ``normalize_actions``): ``encode``, ``encode_observation``,
    ``predict_next``, ``rollout``. ``forward`` is the training loss lerobot-train calls.
    """

    config_class = ContactGuardWMConfig
    name = "contactguard_wm"

    def __init__(
        self,
        config: ContactGuardWMConfig,
        dataset_stats: dict[str, dict[str, Any]] | None = None,
        dataset_meta: Any = None,
        **kwargs: Any,
    ):
        super().__init__(config)
        config.validate_features()
        self.config: ContactGuardWMConfig = config
        self.camera_keys: list[str] = config.resolved_camera_keys()
        self.action_dim: int = int(config.action_feature.shape[0])
        self.state_dim: int = int(config.robot_state_feature.shape[0]) if config.use_state else 0
        if dataset_meta is not None:
            self._check_episode_lengths(dataset_meta)

        dim = config.latent_dim
        self.encoder = MultiViewEncoder(
            config.encoder_name,
            config.image_size,
            dim,
            config.encoder_kwargs,
            n_views=len(self.camera_keys),
            view_fusion=config.view_fusion,
        )
        self.action_embedder = ActionEmbedder(self.action_dim, dim)
        self.predictor = Predictor(
            dim,
            config.n_context,
            config.depth,
            config.heads,
            config.head_dim,
            config.ffn_dim,
            config.head_hidden_mult,
        )
        self.forecaster = (
            LatentForecaster(
                dim,
                self.action_dim,
                config.forecast_horizon,
                config.forecast_landmarks,
                config.forecast_plan_residual,
                config.forecast_segments,
            )
            if config.forecast_horizon
            else None
        )
        self.contact_index: list[int] | None = (
            config.contact_action_indices() if config.contact_weight != 1.0 else None
        )
        if config.use_state:
            self.state_embedder = nn.Linear(self.state_dim, dim)
            self.state_head = nn.Sequential(nn.Linear(dim, dim), nn.GELU(), nn.Linear(dim, self.state_dim))
        self.sigreg = SIGReg(
            config.sigreg_directions, config.sigreg_knots, config.sigreg_t_max, config.sigreg_seed
        )
        self.register_buffer("action_mean", _stat(dataset_stats, ACTION, "mean", self.action_dim, 0.0))
        self.register_buffer("action_std", _stat(dataset_stats, ACTION, "std", self.action_dim, 1.0))
        if config.use_state:
            self.register_buffer("state_mean", _stat(dataset_stats, OBS_STATE, "mean", self.state_dim, 0.0))
            self.register_buffer("state_std", _stat(dataset_stats, OBS_STATE, "std", self.state_dim, 1.0))

    def _check_episode_lengths(self, dataset_meta: Any) -> None:
        """A dataset whose every episode is shorter than C+1 frames gives no target at all."""
        episodes = getattr(dataset_meta, "episodes", None)
        if episodes is None or "length" not in getattr(episodes, "column_names", []):
            return
        longest = max(int(n) for n in episodes["length"])
        needed = self.config.n_context + 1
        if longest < needed:
            raise ValueError(
                f"n_context={self.config.n_context} needs episodes of at least {needed} frames "
                f"(C context frames + 1 target); the longest episode has {longest}."
            )

    # ----- lerobot's policy API ----------------------------------------------------------------------
    def get_optim_params(self) -> dict:
        return self.parameters()

    def reset(self) -> None:
        """No per-episode state: the guard keeps the rolling latent history."""

    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        raise NotImplementedError(
            "contactguard_wm is a world model, not a control policy: it predicts latents, not actions. "
            "Use it through ContactGuard (contactguard_guarded) to monitor a chunked policy."
        )

    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        return self.select_action(batch)

    # ----- normalisation -------------------------------------------------------------------------------
    def normalize_actions(self, actions: Tensor) -> Tensor:
        """Raw robot-unit actions (..., A) -> the model's normalised space (MEAN_STD, dataset stats)."""
        if actions.shape[-1] != self.action_dim:
            raise ValueError(
                f"actions have {actions.shape[-1]} values in the last axis, expected {self.action_dim}."
            )
        return (actions - self.action_mean) / (self.action_std + _NORM_EPS)

    def normalization_stats(self) -> dict[str, dict[str, Tensor]]:
        """The dataset stats the model normalises with (its buffers, on the CPU), as lerobot's processors
        take them."""
        stats = {ACTION: {"mean": self.action_mean.cpu(), "std": self.action_std.cpu()}}
        if self.config.use_state:
            stats[OBS_STATE] = {"mean": self.state_mean.cpu(), "std": self.state_std.cpu()}
        return stats

    def normalize_state(self, state: Tensor) -> Tensor:
        """Raw ``observation.state`` (..., S) -> normalised (only for a model with ``use_state``)."""
        if not self.config.use_state:
            raise ValueError("normalize_state: this world model was trained without state (use_state=False).")
        if state.shape[-1] != self.state_dim:
            raise ValueError(
                f"state has {state.shape[-1]} values in the last axis, expected {self.state_dim}."
            )
        return (state - self.state_mean) / (self.state_std + _NORM_EPS)

    # ----- inference API -------------------------------------------------------------------------------
    def encode(self, images: Tensor) -> Tensor:
        """images: (B, T, V, 3, H, W) float in [0, 1] -> latents (B, T, D)."""
        if images.ndim != 6 or images.shape[2] != len(self.camera_keys) or images.shape[3] != 3:
            raise ValueError(
                f"encode expects images (B, T, V={len(self.camera_keys)}, 3, H, W) for views "
                f"{self.camera_keys}, got {tuple(images.shape)}."
            )
        batch, time = images.shape[:2]
        z = self.encoder(rearrange(images, "b t v c h w -> (b t) v c h w"))  # (B*T, D)
        return rearrange(z, "(b t) d -> b t d", b=batch, t=time)

    def stack_views(self, obs: dict[str, Tensor]) -> Tensor:
        """Camera keys -> (B, T, V, 3, H, W); each view is (B, 3, H, W) (T = 1) or (B, T, 3, H, W)."""
        missing = [key for key in self.camera_keys if key not in obs]
        if missing:
            raise KeyError(
                f"observation lacks camera keys {missing}; the world model uses {self.camera_keys}."
            )
        views = []
        for key in self.camera_keys:
            image = obs[key]
            if image.ndim == 4:
                image = image.unsqueeze(1)
            if image.ndim != 5 or image.shape[2] != 3:
                raise ValueError(
                    f"'{key}' must be (B, 3, H, W) or (B, T, 3, H, W), got {tuple(obs[key].shape)}."
                )
            views.append(image)
        return torch.stack(views, dim=2)  # (B, T, V, 3, H, W)

    def encode_observation(self, obs: dict[str, Tensor]) -> Tensor:
        """Camera keys -> (B, 3, H, W) or (B, T, 3, H, W); returns (B, D) or (B, T, D)."""
        z = self.encode(self.stack_views(obs))  # (B, T, D)
        single = obs[self.camera_keys[0]].ndim == 4
        return z[:, 0] if single else z

    def _check_context(self, context: Tensor, actions: Tensor, action_axes: int) -> None:
        c, d = self.config.n_context, self.config.latent_dim
        if context.ndim != 3 or context.shape[1:] != (c, d):
            raise ValueError(f"context must be (B, C={c}, D={d}), got {tuple(context.shape)}.")
        if actions.ndim != action_axes or actions.shape[-1] != self.action_dim:
            shape = "(B, A)" if action_axes == 2 else "(B, K, A)"
            raise ValueError(f"actions must be {shape} with A={self.action_dim}, got {tuple(actions.shape)}.")

    def _tokens(self, z: Tensor, state: Tensor | None) -> Tensor:
        """Context tokens (N, C, D): latents, plus the state embedding when the model uses state."""
        if not self.config.use_state:
            return z
        if state is None:
            raise ValueError("this world model uses state (use_state=True): pass `state` (B, C, S).")
        return z + self.state_embedder(state)

    def _step(self, z: Tensor, state: Tensor | None, mod: Tensor) -> tuple[Tensor, Tensor | None]:
        """One prediction: window (N, C, D) [+ state (N, C, S)], modulation (depth, N, 6, D)."""
        h = self.predictor.hidden(self._tokens(z, state), mod)  # (N, D)
        next_state = self.state_head(h) if self.config.use_state else None  # (N, S)
        out = self.predictor.head(h)  # (N, D)
        return (z[:, -1] + out if self.config.residual else out), next_state

    def predict_next(self, context: Tensor, action: Tensor, state: Tensor | None = None) -> Tensor:
        """context (B, C, D) latents, action (B, A) normalised -> predicted next latent (B, D)."""
        self._check_context(context, action, action_axes=2)
        cond = self.action_embedder(action.unsqueeze(1))[:, 0]  # (B, D)
        return self._step(context, state, self.predictor.modulation(cond))[0]

    def rollout(
        self,
        context: Tensor,
        actions: Tensor,
        state: Tensor | None = None,
        return_state: bool = False,
        dtype: torch.dtype | None = None,
    ) -> Tensor | tuple[Tensor, Tensor]:
        """Autoregressive K-step rollout with a sliding context of C latents.

        context (B, C, D), actions (B, K, A) normalised -> (B, K, D); ``[:, k]`` follows ``actions[:, k]``.
        The action embeddings and every block's AdaLN modulation are computed for all K actions in one
        batched call before the loop; the loop then runs ``Predictor.rollout_hidden`` / ``rollout_head``
        (the predictor's math on its flattened weights, without module calls or einops). With ``use_state`` pass ``state``
        (B, C, S); predicted states are fed back, and ``return_state`` also returns them (B, K, S).

        ``dtype``: None (default) computes in the weights' dtype (float32) and is exact: bit-for-bit
        ``predict_next`` applied K times. ``torch.bfloat16`` runs the predictor's blocks and head in
        bfloat16 (weights cast once and cached until they change; action embedding, modulation and the
        state embedder/head stay float32): an approximation whose error grows along the rollout (a few
        percent of the latent's norm on average at K=30 for the paper's predictor, up to ~20% for the
        worst sequence; a probe's P(fail) moved by up to ~0.13); on a 2-core AVX-512/AMX CPU at B=1 it is
        also slower than float32 (bfloat16 GEMMs with 3 rows do not reach AMX). Outputs are float32.
        """
        self._check_context(context, actions, action_axes=3)
        pred = self.predictor
        weights = self._rollout_weights(dtype)
        step_dtype = weights.pos.dtype
        batch, horizon = actions.shape[:2]
        cond = self.action_embedder(actions).reshape(batch * horizon, -1)  # (B*K, D), b-major
        mods = pred.rollout_modulation(pred.modulation(cond))  # (depth, 6, B*K, 1, D)
        mods = mods.unflatten(2, (batch, horizon)).permute(3, 0, 1, 2, 4, 5)  # (K, depth, 6, B, 1, D)
        mods = mods.to(step_dtype).contiguous()
        use_state, cast = self.config.use_state, step_dtype != context.dtype
        if use_state and state is None:
            raise ValueError("this world model uses state (use_state=True): pass `state` (B, C, S).")
        window, states = context, state
        latents, next_states = [], []
        for k in range(horizon):
            tokens = window + self.state_embedder(states) if use_state else window  # (B, C, D)
            h = pred.rollout_hidden(tokens.to(step_dtype) if cast else tokens, mods[k], weights)  # (B, D)
            z_next = pred.rollout_head(h, weights)  # (B, D)
            if cast:
                h, z_next = h.to(context.dtype), z_next.to(context.dtype)
            if self.config.residual:
                z_next = window[:, -1] + z_next
            if use_state:
                s_next = self.state_head(h)  # (B, S)
                next_states.append(s_next)
                states = torch.cat([states[:, 1:], s_next.unsqueeze(1)], dim=1)  # (B, C, S)
            latents.append(z_next)
            window = torch.cat([window[:, 1:], z_next.unsqueeze(1)], dim=1)  # (B, C, D)
        z = torch.stack(latents, dim=1)  # (B, K, D)
        if return_state:
            if not use_state:
                raise ValueError("return_state=True needs a world model with use_state=True.")
            return z, torch.stack(next_states, dim=1)
        return z

    def future_latent(
        self, context: Tensor, actions: Tensor, state: Tensor | None = None, rollout=None
    ) -> Tensor:
        """z_hat_{t+K} (B, D), the guard's feature: the forecaster's forecast when the model has one
        (``forecast_horizon`` > 0), else the last latent of the K-step rollout (``rollout``, default
        ``self.rollout``: a ``world_model.fast`` path) of context (B, C, D) under actions (B, K, A)."""
        if self.forecaster is not None:
            self._check_context(context, actions, action_axes=3)
            return self.forecaster(context[:, -1], actions)
        if self.config.frame_stride != 1:
            raise ValueError(
                f"this world model's predictor steps frame_stride={self.config.frame_stride} frames per action "
                "(lerobot-train's sampling), a rollout of the chunk one: run contactguard-train-predictor on it, "
                "which trains the predictor at one frame per action."
            )
        rollout = self.rollout if rollout is None else rollout
        return (rollout(context, actions) if state is None else rollout(context, actions, state))[:, -1]

    def _rollout_weights(self, dtype: torch.dtype | None):
        """The predictor's weights for ``rollout``: the parameters themselves in their own dtype; otherwise
        a cast copy, cached and rebuilt when a parameter changes (moved, reloaded or updated in place)."""
        if dtype is None or dtype == self.predictor.pos.dtype:
            return self.predictor.rollout_weights()
        if dtype not in (torch.bfloat16, torch.float16):
            raise ValueError(f"rollout dtype must be None, torch.bfloat16 or torch.float16, got {dtype}.")
        key = (dtype, tuple((p.data_ptr(), p._version, p.device) for p in self.predictor.parameters()))
        cached = self.__dict__.get("_rollout_cache")
        if cached is None or cached[0] != key:
            with torch.inference_mode(False), torch.no_grad():  # plain tensors, usable in any mode
                cached = (key, self.predictor.rollout_weights(dtype))
            self.__dict__["_rollout_cache"] = cached
        return cached[1]

    def predict_teacher_forced(
        self, z: Tensor, actions: Tensor, state: Tensor | None = None
    ) -> tuple[Tensor, Tensor | None]:
        """One-step predictions from real latents: z (B, C+L, D), actions (B, L, A) -> (B, L, D).

        Output ``[:, i]`` predicts window frame ``i+C`` from frames ``i .. i+C-1`` and ``actions[:, i]``;
        the L windows run as one batch of B*L. With ``use_state`` also returns predicted states (B, L, S).
        """
        batch, c = z.shape[0], self.config.n_context
        windows = rearrange(z[:, :-1].unfold(1, c, 1), "b l d c -> (b l) c d")  # (B*L, C, D)
        states = None
        if self.config.use_state:
            states = rearrange(state[:, :-1].unfold(1, c, 1), "b l s c -> (b l) c s")  # (B*L, C, S)
        cond = rearrange(self.action_embedder(actions), "b l d -> (b l) d")  # (B*L, D)
        pred, pred_state = self._step(windows, states, self.predictor.modulation(cond))  # (B*L, D)
        pred = rearrange(pred, "(b l) d -> b l d", b=batch)
        if pred_state is not None:
            pred_state = rearrange(pred_state, "(b l) s -> b l s", b=batch)
        return pred, pred_state

    def predict_open_loop(
        self, z: Tensor, actions: Tensor, state: Tensor | None = None
    ) -> tuple[Tensor, Tensor | None]:
        """Open-loop predictions: z (B, C+L, D), actions (B, L, A) -> (B, L, D), differentiable.

        Only the first C latents (and states) are read, so z may also be just the context (B, C, D): output ``[:, i]`` predicts frame ``i+C`` from the
        window that slid over the earlier predictions, as ``rollout`` does at run time. With ``use_state``
        also returns the predicted states (B, L, S).
        """
        c = self.config.n_context
        mods = self.predictor.modulation(rearrange(self.action_embedder(actions), "b l d -> (b l) d"))
        mods = rearrange(mods, "depth (b l) six d -> l depth b six d", b=z.shape[0])  # per step
        window = z[:, :c]  # (B, C, D)
        states = state[:, :c] if self.config.use_state else None  # (B, C, S)
        latents, next_states = [], []
        for mod in mods:
            z_next, s_next = self._step(window, states, mod)  # (B, D), (B, S) | None
            latents.append(z_next)
            window = torch.cat([window[:, 1:], z_next.unsqueeze(1)], dim=1)
            if s_next is not None:
                next_states.append(s_next)
                states = torch.cat([states[:, 1:], s_next.unsqueeze(1)], dim=1)
        pred_state = torch.stack(next_states, dim=1) if next_states else None
        return torch.stack(latents, dim=1), pred_state

    # ----- training ------------------------------------------------------------------------------------
    def _check_batch(self, batch: dict[str, Tensor]) -> None:
        frames = self.config.n_frames
        keys = [*self.camera_keys, ACTION] + ([OBS_STATE] if self.config.use_state else [])
        for key in keys:
            if key not in batch:
                raise KeyError(f"batch lacks '{key}'; contactguard_wm needs {keys}.")
            if torch.isnan(batch[key]).any():
                raise ValueError(f"batch['{key}'] contains NaN values.")
        for key in [*self.camera_keys] + ([OBS_STATE] if self.config.use_state else []):
            if batch[key].ndim < 3 or batch[key].shape[1] != frames:
                raise ValueError(
                    f"batch['{key}'] has shape {tuple(batch[key].shape)}; expected {frames} frames on axis 1 "
                    f"(n_context={self.config.n_context} + n_targets={self.config.n_targets}, from "
                    "observation_delta_indices)."
                )
        action = batch[ACTION]
        if action.ndim != 3 or action.shape[1] != self.config.n_targets:
            raise ValueError(
                f"batch['{ACTION}'] has shape {tuple(action.shape)}; expected (B, {self.config.n_targets}, "
                f"{self.action_dim}) (action_delta_indices)."
            )
        if action.shape[-1] != self.action_dim:
            raise ValueError(
                f"batch['{ACTION}'] has action dimension {action.shape[-1]}; expected {self.action_dim} "
                "(the model's action feature)."
            )

    def _target_mask(self, batch: dict[str, Tensor]) -> Tensor:
        """(B, L) bool: targets whose frame and driving action are both inside the episode."""
        c = self.config.n_context
        valid = torch.ones(batch[ACTION].shape[:2], dtype=torch.bool, device=batch[ACTION].device)
        for key in [*self.camera_keys] + ([OBS_STATE] if self.config.use_state else []):
            if f"{key}_is_pad" in batch:
                valid &= ~batch[f"{key}_is_pad"][:, c:].bool()
        if f"{ACTION}_is_pad" in batch:
            valid &= ~batch[f"{ACTION}_is_pad"].bool()
        return valid

    def contact_windows(self, actions: Tensor) -> Tensor:
        """actions (B, L, A), normalised -> (B,) bool: samples whose gripper actions move by more than
        ``contact_min_change`` (max - min over the L steps) in any gripper dimension."""
        grip = actions[..., self.contact_index]  # (B, L, G)
        return (grip.amax(1) - grip.amin(1)).amax(-1) > self.config.contact_min_change

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """Next-latent MSE over L targets (teacher-forced, or open-loop with ``open_loop_training``; contact
        windows weighted by ``contact_weight``) + sigreg_weight * SIGReg (+ next-state MSE)."""
        self._check_batch(batch)
        c = self.config.n_context
        z = self.encode(self.stack_views(batch))  # (B, C+L, D)
        predict = self.predict_open_loop if self.config.open_loop_training else self.predict_teacher_forced
        pred, pred_state = predict(z, batch[ACTION], batch.get(OBS_STATE))  # (B, L, D)

        valid = self._target_mask(batch).to(z.dtype)  # (B, L)
        n_valid = valid.sum().clamp(min=1.0)
        weight = valid
        if self.contact_index is not None:
            contact = self.contact_windows(batch[ACTION])  # (B,)
            weight = valid * (1.0 + (self.config.contact_weight - 1.0) * contact.to(z.dtype))[:, None]
        loss_pred = (
            F.mse_loss(pred, z[:, c:], reduction="none").mean(-1) * weight
        ).sum() / weight.sum().clamp(min=1e-6)  # every target padded: 0
        loss_sigreg = self.sigreg(rearrange(z, "b t d -> t b d"))
        loss = loss_pred + self.config.sigreg_weight * loss_sigreg
        info = {
            "loss_pred": loss_pred.item(),
            "loss_sigreg": loss_sigreg.item(),
            "latent_std": z.detach().flatten(0, 1).std(dim=0).mean().item(),
            "valid_targets": valid.mean().item(),
        }
        if self.contact_index is not None:
            info["contact_windows"] = contact.float().mean().item()
        if pred_state is not None:
            target_state = batch[OBS_STATE][:, c:]  # (B, L, S)
            loss_state = (
                F.mse_loss(pred_state, target_state, reduction="none").mean(-1) * valid
            ).sum() / n_valid
            loss = loss + self.config.state_loss_weight * loss_state
            info["loss_state"] = loss_state.item()
        return loss, info

    # ----- identity ------------------------------------------------------------------------------------
    def fingerprint(self) -> str:
        """sha256 over the config (without runtime fields such as device) and every weight and buffer."""
        config = draccus.encode(self.config, PreTrainedConfig)
        for key in _RUNTIME_FIELDS:
            config.pop(key, None)
        for key, value in _LATER_FIELDS.items():
            if config.get(key) == value:
                config.pop(key)
        digest = hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode())
        for name, tensor in sorted(self.state_dict().items()):
            digest.update(name.encode())
            digest.update(tensor.detach().to("cpu", torch.float32).contiguous().numpy().tobytes())
        return digest.hexdigest()


def load_world_model(path: str | Path, device: str = "cpu") -> ContactGuardWMPolicy:
    """Load a saved ``contactguard_wm`` (a ``pretrained_model`` directory, or a lerobot-train output
    directory, whose ``checkpoints/last/pretrained_model`` is used) strictly, in eval mode, on ``device``."""
    path = Path(path)
    if not (path / "config.json").is_file() and (path / "checkpoints/last/pretrained_model").is_dir():
        path = path / "checkpoints/last/pretrained_model"
    if not (path / "config.json").is_file() or not (path / "model.safetensors").is_file():
        raise FileNotFoundError(
            f"{path} is not a saved world model: expected config.json and model.safetensors."
        )
    config = PreTrainedConfig.from_pretrained(path)
    if not isinstance(config, ContactGuardWMConfig):
        raise ValueError(f"{path / 'config.json'} is a '{config.type}' policy, expected 'contactguard_wm'.")
    config.device = device
    return ContactGuardWMPolicy.from_pretrained(path, config=config, strict=True)


def save_world_model(world_model: ContactGuardWMPolicy, directory: str | Path) -> None:
    """config.json, model.safetensors and the pre/post processors into ``directory``, as lerobot-train writes
    a checkpoint's ``pretrained_model``."""
    from .processor_contactguard_wm import make_contactguard_wm_pre_post_processors

    world_model.save_pretrained(directory)
    for pipeline in make_contactguard_wm_pre_post_processors(
        world_model.config, world_model.normalization_stats()
    ):
        pipeline.save_pretrained(directory)
