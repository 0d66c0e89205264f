"""The methods of the paper's comparison tables, each a feature builder + scorer (see `methods.py`).

ContactGuard (the guard's own frozen probe on z_hat_{t+K}), Current latent (probe on z_t), Current latent +
chunk step size (probe on z_t and a hand-made statistic of the chunk), Direct-linear (probe on [z_t, chunk]),
Direct-MLP small / large (`mlp.py`), RND (success-only, `detectors.py`), and the
world-model variants (single view, with state) that need their own checkpoints and their own encodings of the
same attempts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path

from lerobot_contactguard.evaluation.detectors import RNDConfig, RNDDetector
from lerobot_contactguard.evaluation.methods import (
    FrozenScorer,
    Method,
    RecordedRowsScorer,
    current_latent_features,
    direct_features,
    future_latent_features,
    predicted_latent_features,
    step_size_features,
)
from lerobot_contactguard.evaluation.mlp import DirectMLP, MLPSweepConfig
from lerobot_contactguard.probe import FailureProbe, ProbeConfig

GUARD = "ContactGuard"
CURRENT = "Current latent"
STEP_SIZE = "Current latent + chunk step size"
DIRECT_LINEAR = "Direct-linear"
MLP_SMALL = "Direct-MLP small"
MLP_LARGE = "Direct-MLP large"
RND = "RND (success-only)"
ORACLE = "Future latent (oracle: reads z_{t+K})"
SINGLE_VIEW = "World model, single view"
WITH_STATE = "World model + state"
RND_LATENTS = ("current", "predicted")


@dataclass
class BaselineConfig:
    """Which comparison rows to fit (each on the same train split, thresholded on the same validation split)."""

    oracle: bool = True
    """The oracle upper bound: the guard's probe family on the real future latent z_{t+K}, which a monitor
    cannot have; it says how much of the outcome the latent K steps ahead carries (needs the future frames)."""
    current_latent: bool = True
    """Current latent: the guard's probe family on z_t instead of z_hat_{t+K}."""
    chunk_step_size: bool = True
    """Current latent + chunk step size: the probe family on [z_t, mean |a_{k+1} - a_k| of each action
    dimension over the chunk]. No world model: a hand-made reading of the plan (how far and how unevenly it
    moves each joint, sign discarded) that says how much of the outcome the chunk adds to the anchor frame in
    a form a linear probe can read; what the guard's rollout would have to carry to beat it."""
    direct_linear: bool = True
    """Direct-linear: the probe family on [z_t, flattened normalised chunk]."""
    direct_mlp: bool = True
    """Direct-MLP small (1 hidden layer) and large (2 hidden layers), swept over `mlp`."""
    mlp: MLPSweepConfig = field(default_factory=MLPSweepConfig)
    """Grid and schedule of the Direct-MLP sweep (default: the paper's 27-point grid)."""
    mlp_cheap: bool = False
    """Replace `mlp` by MLPSweepConfig.cheap(), a one-point grid with a short schedule, for CI and smoke runs."""
    rnd: bool = True
    """RND, the success-only reference detector."""
    rnd_latent: str = "current"
    """Which latent RND reads: "current" (z_t, the observation at the trigger) or "predicted" (z_hat_{t+K})."""
    rnd_config: RNDConfig = field(default_factory=RNDConfig)
    """Networks and schedule of RND."""
    C_grid: list[float] = field(default_factory=list)
    """C grid of every fitted probe row but the guard's (Current latent, its chunk-step-size variant,
    Direct-linear, the oracle, the world-model variants): each chooses its own C by cross-validated AUC on its
    own training attempts (in each CV fold, on that fold's), so every baseline is compared at its best C while
    the guard stays as contactguard-fit fit it. Empty (default): the guard probe's settings (its C, or its
    grid)."""
    single_view_world_model: Path | None = None
    """A contactguard_wm checkpoint trained on one camera (LeWM in the paper); None: the row is "not run"."""
    state_world_model: Path | None = None
    """A contactguard_wm checkpoint trained with use_state=True; None: the row is "not run"."""

    def __post_init__(self) -> None:
        if self.rnd_latent not in RND_LATENTS:
            raise ValueError(f"rnd_latent must be one of {RND_LATENTS}, got {self.rnd_latent!r}")
        if any(not c > 0 for c in self.C_grid):
            raise ValueError(f"baselines.C_grid values must all be > 0, got {self.C_grid!r}")
        if self.mlp_cheap:
            self.mlp = MLPSweepConfig.cheap()
        for name in ("single_view_world_model", "state_world_model"):
            path = getattr(self, name)
            if path is not None and not Path(path).is_dir():
                raise FileNotFoundError(f"baselines.{name}={path} is not a directory")


def guard_method(world_model, probe: FailureProbe) -> Method:
    """The guard as deployed: its frozen probe and tau on z_hat_{t+K}."""
    return Method(
        GUARD,
        predicted_latent_features(world_model),
        partial(FrozenScorer, probe),
        trained=False,
        description="guard probe and tau as saved by contactguard-fit, on z_hat_{t+K}",
    )


def probe_family(config: ProbeConfig) -> Callable[[], FailureProbe]:
    """Fresh probes with the guard's settings (its C, or its C grid): every probe row is fit alike."""
    return partial(FailureProbe, config)


def row_probe_config(cfg: BaselineConfig, guard: ProbeConfig) -> ProbeConfig:
    """The settings of the fitted probe rows: the guard probe's, with ``cfg.C_grid`` where one is given."""
    return replace(guard, C_grid=list(cfg.C_grid)) if cfg.C_grid else guard


def refit_guard_method(world_model, config: ProbeConfig, fit_on: str = "forecast") -> Method:
    """The guard's recipe with a fresh probe (for cross-validation): fit, as ``contactguard-fit --fit_on``
    fit the guard's, on z_hat_{t+K} (``forecast``) or on the real z_{t+K} (``future``; its held-out attempts
    must then be scored on their forecasts, ``cross_validate``'s ``score_features``)."""
    if fit_on == "future":
        return Method(
            GUARD,
            future_latent_features,
            lambda: RecordedRowsScorer(FailureProbe(config)),
            description="probe fit on the real z_{t+K}, scoring z_hat_{t+K}",
        )
    return Method(
        GUARD,
        predicted_latent_features(world_model),
        probe_family(config),
        description="probe on z_hat_{t+K}",
    )


def world_model_method(name: str, world_model, config: ProbeConfig) -> Method:
    """A world-model variant: the guard's recipe on another checkpoint's rollouts (fit on its own encodings)."""
    return Method(
        name,
        predicted_latent_features(world_model),
        probe_family(config),
        description="probe on its z_hat_{t+K}",
    )


def baseline_methods(cfg: BaselineConfig, world_model, config: ProbeConfig) -> list[Method]:
    """The enabled rows that read the guard's own world model's encodings; the probe rows with the guard
    probe's settings ``config``."""
    probe = probe_family(config)
    methods = []
    if cfg.current_latent:
        methods.append(Method(CURRENT, current_latent_features, probe, description="probe on z_t"))
    if cfg.chunk_step_size:
        methods.append(
            Method(
                STEP_SIZE,
                step_size_features,
                probe,
                description="probe on [z_t, mean |a_{k+1} - a_k| of each action dimension of the chunk]",
            )
        )
    if cfg.direct_linear:
        methods.append(Method(DIRECT_LINEAR, direct_features, probe, description="probe on [z_t, chunk]"))
    if cfg.direct_mlp:
        methods += [
            Method(
                MLP_SMALL, direct_features, partial(DirectMLP, 1, cfg.mlp), description="1-hidden-layer MLP"
            ),
            Method(
                MLP_LARGE, direct_features, partial(DirectMLP, 2, cfg.mlp), description="2-hidden-layer MLP"
            ),
        ]
    if cfg.rnd:
        latent = (
            current_latent_features if cfg.rnd_latent == "current" else predicted_latent_features(world_model)
        )
        methods.append(
            Method(
                RND,
                latent,
                partial(RNDDetector, cfg.rnd_config),
                description=f"RND on the {cfg.rnd_latent} latent",
            )
        )
    if cfg.oracle:
        methods.append(
            Method(
                ORACLE,
                future_latent_features,
                probe,
                description="upper bound, not a monitor: probe on the real latent K frames ahead",
            )
        )
    return methods
