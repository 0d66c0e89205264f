"""Configuration of the ContactGuard world model (policy type ``contactguard_wm``).

The defaults are the paper's settings (``docs/architecture.md``, ``../shared/notes/method.md``).
"""

from dataclasses import dataclass, field
from typing import Any

from lerobot.configs import NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig, CosineDecayWithWarmupSchedulerConfig
from lerobot.utils.constants import ACTION, OBS_STATE

from lerobot_contactguard.robots.trigger import action_indices

VIEW_FUSIONS = ("mean", "concat")
"""How ``view_fusion`` may combine the per-view embeddings."""


@PreTrainedConfig.register_subclass("contactguard_wm")
@dataclass
class ContactGuardWMConfig(PreTrainedConfig):
    """JEPA-style latent world model: multi-view ViT encoder + action-conditioned causal predictor.

    Sample layout (lerobot's delta indices, in frames relative to the sample's frame ``t``):
    observations at ``t + (1-C) ... t + L`` (C context frames, then L targets), actions at ``t ... t+L-1``.
    Action ``t + i`` drives frame ``t + i`` to ``t + i + 1``.

    Attributes:
        n_context: C, latents in the predictor's context window (frames). Default 3.
        n_targets: L, one-step targets per training sample (frames). Default 5.
        frame_stride: s, dataset frames between consecutive latents of a ``lerobot-train`` sample: its
            observations are at ``t + s (1-C) ... t + s L`` and each step's action is the last of the s it spans
            (``t + s i + s - 1``), so the L targets reach ``s L`` frames ahead at the cost of L. A rollout
            steps one frame per action: ``contactguard-train-predictor`` trains the predictor so and saves the
            model with 1; until then only a forecaster reads the model. Default 1 (the paper).
        latent_dim: D, size of the latent z_t (features). Default 192.
        encoder_name: timm backbone name, built with ``pretrained=False``. Default ``vit_tiny_patch16_224``.
        image_size: side of the square image the encoder sees (pixels); inputs are resized to it. Default 224.
        encoder_kwargs: extra keyword arguments for ``timm.create_model`` (e.g. ``{"depth": 2,
            "patch_size": 8}`` to shrink the ViT). Default ``{}``.
        camera_keys: visual features used as views, in this order; None: every visual input feature, in
            dataset order. Default None.
        view_fusion: how the V view embeddings become one latent: ``mean`` (averaged, then projected to D:
            the paper) or ``concat`` (side by side, then projected to D: the view where the contact is
            visible keeps its own features; the CPU config uses it, see docs/results.md, "Why the views are
            concatenated"). Default ``mean``.
        use_state: feed ``observation.state`` into the predictor and predict the next state. Default False.
        state_loss_weight: weight of the next-state MSE when ``use_state`` (unitless). Default 1.0.
        depth: predictor Transformer blocks. Default 4.
        heads: attention heads per block. Default 8.
        head_dim: features per attention head. Default 64.
        ffn_dim: hidden features of each block's feed-forward layer. Default 1024.
        head_hidden_mult: hidden width of the projection head, in multiples of D. Default 4.
        residual: the head predicts the change z_{i+C} - z_{i+C-1}, added to the last context latent
            (staying put is the zero output), instead of the next latent itself. Default False (the paper).
        open_loop_training: predict the L targets of a sample autoregressively from its C real latents, each
            prediction fed back into the window as in a rollout, instead of teacher-forced from real
            latents (the paper); trains the model on its own compounding errors. Default False.
        forecast_horizon: K of the model's forecaster of z_{t+K} (``world_model/forecaster.py``), or 0 for
            none (the paper). Set by ``contactguard-train-predictor --forecaster.fit=true``, which fits it on
            the unlabelled latents; the guard then reads the forecast as its z_hat_{t+K} instead of the
            rollout's last latent. ``lerobot-train`` never trains it (frames). Default 0.
        forecast_landmarks: R, landmark windows of that forecaster's kernel ridge regression, or 0 for its
            linear form (what every model saved before 2026-12-19 has). Set with ``forecast_horizon``
            (``contactguard-train-predictor --forecaster.landmarks``). Default 0.
        forecast_plan_residual: that forecaster also reads how far the chunk's summary lies from the plan
            the scene predicts (``contactguard-train-predictor --forecaster.plan_residual``). Default False
            (what every model saved before 2026-12-22 has).
        forecast_segments: S, the consecutive parts of the chunk whose mean actions that forecaster reads
            (``contactguard-train-predictor --forecaster.segments``; 1: the whole chunk's mean, what every
            model saved before 2026-12-23 has). Default 1.
        contact_weight: weight of the next-latent loss of a *contact window*, a sample whose L driving
            actions move a gripper (``contact_action_names``) by more than ``contact_min_change``, against 1 for
            every other sample (unitless); the few frames where a grasp is decided then weigh as much as the
            many where the arm only travels. 1 weighs every sample alike (the paper). Default 1.0: on the
            benchmark 5 made the guard read less (docs/results.md, "Contact-weighted first stage").
        contact_action_names: the gripper action names whose change marks a contact window; None: every
            action name that contains "gripper" (case-insensitive). Used only when ``contact_weight`` != 1.
            Default None.
        contact_min_change: how far (max - min over the window, in normalised action units, i.e. dataset
            standard deviations) a gripper action must move for a contact window. Default 0.5.
        sigreg_weight: lambda, weight of SIGReg in the loss (unitless). Default 0.09.
        sigreg_directions: M, random unit directions per SIGReg call. Default 512.
        sigreg_knots: trapezoid knots over t in [0, sigreg_t_max]. Default 17.
        sigreg_t_max: upper end of the SIGReg integration range (unitless). Default 3.0.
        sigreg_seed: base seed of the SIGReg directions (same on every rank). Default 0.
        optimizer_lr: AdamW learning rate (peak of the cosine schedule). Default 5e-5.
        optimizer_weight_decay: AdamW weight decay. Default 1e-3.
        optimizer_betas: AdamW betas. Default (0.9, 0.999).
        optimizer_grad_clip_norm: gradient clipping max norm. Default 1.0.
        scheduler_warmup_steps: linear warm-up (optimiser steps). Default 1000.
        scheduler_decay_steps: cosine decay length (optimiser steps; shortened to the run). Default 100000.
        scheduler_decay_lr: learning rate at the end of the cosine decay. Default 5e-7.
        action_feature_names: names of the action dimensions (filled by lerobot's make_policy). Default None.
    """

    n_context: int = 3
    n_targets: int = 5
    frame_stride: int = 1
    latent_dim: int = 192

    encoder_name: str = "vit_tiny_patch16_224"
    image_size: int = 224
    encoder_kwargs: dict[str, Any] = field(default_factory=dict)
    camera_keys: list[str] | None = None
    view_fusion: str = "mean"

    use_state: bool = False
    state_loss_weight: float = 1.0

    depth: int = 4
    heads: int = 8
    head_dim: int = 64
    ffn_dim: int = 1024
    head_hidden_mult: int = 4
    residual: bool = False
    open_loop_training: bool = False
    forecast_horizon: int = 0
    forecast_landmarks: int = 0
    forecast_plan_residual: bool = False
    forecast_segments: int = 1

    contact_weight: float = 1.0
    contact_action_names: list[str] | None = None
    contact_min_change: float = 0.5

    sigreg_weight: float = 0.09
    sigreg_directions: int = 512
    sigreg_knots: int = 17
    sigreg_t_max: float = 3.0
    sigreg_seed: int = 0

    optimizer_lr: float = 5e-5
    optimizer_weight_decay: float = 1e-3
    optimizer_betas: tuple[float, float] = (0.9, 0.999)
    optimizer_grad_clip_norm: float = 1.0
    scheduler_warmup_steps: int = 1000
    scheduler_decay_steps: int = 100_000
    scheduler_decay_lr: float = 5e-7

    action_feature_names: list[str] | None = None

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        positive = {
            "n_context": self.n_context,
            "n_targets": self.n_targets,
            "frame_stride": self.frame_stride,
            "latent_dim": self.latent_dim,
            "image_size": self.image_size,
            "depth": self.depth,
            "heads": self.heads,
            "head_dim": self.head_dim,
            "ffn_dim": self.ffn_dim,
            "head_hidden_mult": self.head_hidden_mult,
            "sigreg_directions": self.sigreg_directions,
            "scheduler_decay_steps": self.scheduler_decay_steps,
        }
        for name, value in positive.items():
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"`{name}` must be a positive integer, got {value!r}.")
        if not isinstance(self.forecast_horizon, int) or self.forecast_horizon < 0:
            raise ValueError(
                f"`forecast_horizon` must be an integer >= 0 (0: no forecaster), got {self.forecast_horizon!r}."
            )
        if not isinstance(self.forecast_landmarks, int) or self.forecast_landmarks < 0:
            raise ValueError(
                "`forecast_landmarks` must be an integer >= 0 (0: the linear forecaster), got "
                f"{self.forecast_landmarks!r}."
            )
        if not isinstance(self.forecast_plan_residual, bool):
            raise ValueError(
                f"`forecast_plan_residual` must be true or false, got {self.forecast_plan_residual!r}."
            )
        if not isinstance(self.forecast_segments, int) or self.forecast_segments < 1:
            raise ValueError(
                "`forecast_segments` must be an integer >= 1 (parts of the forecaster's chunk), got "
                f"{self.forecast_segments!r}."
            )
        if not self.contact_weight > 0:
            raise ValueError(
                f"`contact_weight` must be > 0 (1: every sample weighs alike), got {self.contact_weight!r}."
            )
        if not self.contact_min_change > 0:
            raise ValueError(
                "`contact_min_change` must be > 0 (normalised action units), got "
                f"{self.contact_min_change!r}."
            )
        if self.contact_action_names is not None and len(self.contact_action_names) == 0:
            raise ValueError(
                "`contact_action_names` must name at least one gripper action, or be None for every action "
                "name containing 'gripper'; got []."
            )
        if self.sigreg_knots < 2:
            raise ValueError(f"`sigreg_knots` must be >= 2 (trapezoid rule), got {self.sigreg_knots}.")
        nonneg = {
            "sigreg_weight": self.sigreg_weight,
            "sigreg_t_max": self.sigreg_t_max,
            "state_loss_weight": self.state_loss_weight,
            "optimizer_weight_decay": self.optimizer_weight_decay,
            "optimizer_grad_clip_norm": self.optimizer_grad_clip_norm,
            "scheduler_warmup_steps": self.scheduler_warmup_steps,
            "scheduler_decay_lr": self.scheduler_decay_lr,
        }
        for name, value in nonneg.items():
            if value < 0:
                raise ValueError(f"`{name}` must be >= 0, got {value!r}.")
        if self.sigreg_t_max <= 0:
            raise ValueError(f"`sigreg_t_max` must be > 0, got {self.sigreg_t_max}.")
        if self.optimizer_lr <= 0:
            raise ValueError(f"`optimizer_lr` must be > 0, got {self.optimizer_lr}.")
        if self.camera_keys is not None and len(self.camera_keys) == 0:
            raise ValueError("`camera_keys` must name at least one view, or be None for all; got [].")
        if self.view_fusion not in VIEW_FUSIONS:
            raise ValueError(f"`view_fusion` must be one of {VIEW_FUSIONS}, got {self.view_fusion!r}.")
        if not isinstance(self.encoder_kwargs, dict):
            raise ValueError(f"`encoder_kwargs` must be a dict, got {self.encoder_kwargs!r}.")

    def contact_action_indices(self) -> list[int]:
        """Indices into the action of the gripper dimensions that mark a contact window (see
        ``contact_weight``); raises if the action names are unknown or none matches."""
        names = self.action_feature_names
        if not names:
            raise ValueError(
                f"contact_weight={self.contact_weight} needs the action names (`action_feature_names`, filled "
                "from the dataset by lerobot's make_policy) to find the gripper; none are set."
            )
        if self.contact_action_names is None:
            indices = [i for i, name in enumerate(names) if "gripper" in name.lower()]
            if not indices:
                raise ValueError(
                    f"contact_weight={self.contact_weight}: no action name contains 'gripper' ({list(names)}); "
                    "name the gripper actions with --policy.contact_action_names."
                )
            return indices
        fix = "name the gripper actions with --policy.contact_action_names."
        return action_indices(self.contact_action_names, names, "contact_action_names", fix)

    # ----- lerobot's data contract -------------------------------------------------------------------
    @property
    def observation_delta_indices(self) -> list[int]:
        """C context frames then L targets, s frames apart: frames t+s(1-C) ... t+sL."""
        return [self.frame_stride * i for i in range(1 - self.n_context, self.n_targets + 1)]

    @property
    def action_delta_indices(self) -> list[int]:
        """The last action of each step: t+s-1 ... t+sL-1; action t+si+s-1 ends the step from frame t+si to
        t+s(i+1)."""
        s = self.frame_stride
        return [s * i + s - 1 for i in range(self.n_targets)]

    @property
    def reward_delta_indices(self) -> None:
        return None

    @property
    def n_frames(self) -> int:
        """C + L observation frames per training sample."""
        return self.n_context + self.n_targets

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            betas=self.optimizer_betas,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig:
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=self.scheduler_warmup_steps,
            num_decay_steps=self.scheduler_decay_steps,
            peak_lr=self.optimizer_lr,
            decay_lr=self.scheduler_decay_lr,
        )

    # ----- features ------------------------------------------------------------------------------------
    def resolved_camera_keys(self) -> list[str]:
        """The views the encoder sees, in order (``camera_keys`` or every visual input feature)."""
        available = list(self.image_features)
        if self.camera_keys is None:
            return available
        unknown = [key for key in self.camera_keys if key not in available]
        if unknown:
            raise ValueError(
                f"camera_keys {unknown} are not image features of the input; available: {available}."
            )
        return list(self.camera_keys)

    def validate_features(self) -> None:
        """Check that the input has image features, the chosen views exist, and an action feature."""
        if not self.image_features:
            found = {key: ft.type.name for key, ft in (self.input_features or {}).items()}
            raise ValueError(
                "contactguard_wm needs at least one image feature (FeatureType.VISUAL, e.g. "
                f"'observation.images.top'); the input features are {found}."
            )
        self.resolved_camera_keys()
        if self.action_feature is None:
            raise ValueError(
                f"contactguard_wm needs an '{ACTION}' output feature; output features are "
                f"{list(self.output_features or {})}."
            )
        if self.use_state and self.robot_state_feature is None:
            raise ValueError(
                f"use_state=True needs an '{OBS_STATE}' input feature; input features are "
                f"{list(self.input_features or {})}."
            )
