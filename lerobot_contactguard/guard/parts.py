"""The parts of a guard fit together: world model, probe, trigger and the training action range.

Run when a guard is built (``ContactGuard.__init__``) and when a guard directory is read; each check names
what does not fit.
"""

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ..probe import FailureProbe
from ..robots.trigger import GripperTrigger
from ..world_model import ContactGuardWMPolicy

DERIVED_RANGE_STDS = 10.0
"""Without the training min/max, the range is the world model's action mean +- this many std."""


def world_model_action_names(world_model: ContactGuardWMPolicy) -> list[str]:
    """The world model's action names (``config.action_feature_names``), one per action dimension."""
    names = world_model.config.action_feature_names
    if not names or len(names) != world_model.action_dim:
        raise ValueError(
            f"The world model's config.action_feature_names is {names!r}, expected {world_model.action_dim} "
            "names (lerobot's make_policy fills them from the dataset's action feature)."
        )
    return list(names)


def check_probe(probe: FailureProbe, fingerprint: str, k_pre: int, horizon: int, latent_dim: int) -> None:
    """The probe is fit, bound to this world model, and was trained at this k_pre and horizon."""
    if probe.coef is None:
        raise ValueError("The probe is not fitted: fit it or load it with FailureProbe.load(dir).")
    if len(probe.coef) != latent_dim:
        raise ValueError(
            f"The probe reads {len(probe.coef)} features; the world model's latent has {latent_dim}."
        )
    bound = probe.metadata.get("world_model_fingerprint")
    if bound != fingerprint:
        raise ValueError(
            f"The probe was fit on world model {bound!r}, not on this one ({fingerprint!r}): refit it on this "
            "world model's latents (contactguard-fit)."
        )
    for name, value in (("k_pre", k_pre), ("horizon", horizon)):
        trained = probe.metadata.get(name)
        if trained is not None and trained != value:
            raise ValueError(f"The probe was trained at {name}={trained}, the guard is set to {value}.")
    if not (math.isfinite(probe.tau) and 0 <= probe.tau <= 1):
        raise ValueError(f"The probe's tau must be a probability in [0, 1], got {probe.tau!r}.")


def check_forecaster(world_model, horizon: int) -> None:
    """A world model with a forecaster forecasts the guard's K (its z_hat_{t+K} is the guard's feature)."""
    forecaster = world_model.forecaster
    if forecaster is not None and forecaster.horizon != horizon:
        raise ValueError(
            f"The world model's forecaster predicts z_{{t+{forecaster.horizon}}} (forecast_horizon="
            f"{forecaster.horizon}); the guard is set to horizon={horizon}. Use horizon={forecaster.horizon} or "
            "refit the forecaster at this K (contactguard-train-predictor --training.horizon=K)."
        )


def check_trigger(trigger: GripperTrigger, action_names: list[str]) -> None:
    """The trigger's gripper dimensions exist, with the names it was resolved against."""
    too_big = [i for i in trigger.gripper_indices if i >= len(action_names)]
    if too_big:
        raise ValueError(f"Trigger gripper dimensions {too_big} are out of range for actions {action_names}.")
    if trigger.gripper_names is not None:
        actual = tuple(action_names[i] for i in trigger.gripper_indices)
        if actual != trigger.gripper_names:
            raise ValueError(
                f"The trigger reads grippers {list(trigger.gripper_names)} at dimensions "
                f"{list(trigger.gripper_indices)}, where the world model has {list(actual)}."
            )


def checked_action_range(
    action_range: Mapping[str, Sequence[float]] | None, world_model: ContactGuardWMPolicy, names: list[str]
) -> dict[str, list[float]]:
    """The training action range {"min": (A,), "max": (A,)} in robot units, checked; or derived from the
    world model's action mean and std."""
    if action_range is None:
        mean, std = world_model.action_mean.double().cpu(), world_model.action_std.double().cpu()
        action_range = {"min": mean - DERIVED_RANGE_STDS * std, "max": mean + DERIVED_RANGE_STDS * std}
    try:
        low, high = (np.asarray(action_range[k], dtype=np.float64).reshape(-1) for k in ("min", "max"))
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(
            f"`action_range` must be {{'min': [...], 'max': [...]}}, got {action_range!r}."
        ) from err
    if len(low) != len(names) or len(high) != len(names):
        raise ValueError(f"`action_range` has {len(low)} / {len(high)} values, the actions are {len(names)}.")
    if not (np.isfinite(low).all() and np.isfinite(high).all() and (low <= high).all()):
        raise ValueError(f"`action_range` must be finite with min <= max, got {action_range!r}.")
    return {"min": low.tolist(), "max": high.tolist()}
