"""Where along the horizon the outcome becomes readable, in the real frames and in the rollout.

A probe with the guard's settings is cross-validated (the paper's protocol, on the pool of every split) on the
real latent z_{t+k} and on the rollout's z_hat_{t+k}, for steps k of the guard's horizon. The real curve says
from which frame on the recordings show the outcome (before contact for an offset approach, at closure for a
pinch, after the lift for a slip); the rollout curve says how much of it the world model predicts from the
anchor and the chunk. Where the rollout curve stays at the current latent's level while the real one rises,
the predictor misses that stretch of the future. Both curves read futures the monitor never sees at run time:
diagnostics, not methods. The rollout's value at k = K is the guard's own cross-validated AUC.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lerobot_contactguard.evaluation.cross_validation import CVConfig, out_of_fold_scores, per_seed_auc
from lerobot_contactguard.evaluation.held_out import Splits
from lerobot_contactguard.evaluation.methods import Scorer


@dataclass(frozen=True)
class ReadoutCurve:
    """Cross-validated AUC per rollout step (means over the CV seeds).

    Attributes:
        steps: the steps k (frames ahead of the anchor), ascending.
        real: AUC of the probe on the real z_{t+k}, one per step.
        rollout: AUC of the probe on the rollout's z_hat_{t+k}, one per step.
        attempts: attempts counted at each step (those with a recorded frame k steps ahead).
        current: AUC of the probe on z_t (k = 0), over all ``pool`` attempts.
        pool: attempts in the pool.
    """

    steps: list[int]
    real: list[float]
    rollout: list[float]
    attempts: list[int]
    current: float
    pool: int


def readout_steps(horizon: int, every: int) -> list[int]:
    """Steps 1, every, 2 * every, ... and K = ``horizon`` (each once, ascending)."""
    if horizon < 1 or every < 1:
        raise ValueError(f"readout steps need horizon >= 1 and every >= 1, got {horizon} and {every}.")
    return sorted({1, *range(every, horizon + 1, every), horizon})


def _cv_auc(make_scorer: Callable[[], Scorer], x, y, groups, cfg: CVConfig, desc: str) -> float:
    return float(per_seed_auc(y, out_of_fold_scores(make_scorer, x, y, groups, cfg, desc=desc)).mean())


def readout_along_horizon(
    world_model, make_scorer: Callable[[], Scorer], splits: Splits, cfg: CVConfig, every: int
) -> ReadoutCurve | None:
    """The ``ReadoutCurve`` over the pool of every present split, at ``readout_steps(K, every)``.

    None when some split was encoded without its future frames, or the pool has fewer attempts of a class than
    folds. A step where attempts end before it counts only those with a recorded frame there; a step with too
    few of them for the folds reads NaN.
    """
    present = splits.present()
    if any(f.future is None for f in present.values()):
        return None
    y, groups = splits.pooled_labels(), splits.pooled_groups()  # (N,), (N,)
    if np.bincount(y, minlength=2).min() < cfg.n_folds:
        return None
    real = np.concatenate([f.future for f in present.values()]).astype(np.float64)  # (N, K, D)
    rollout = np.concatenate([f.predicted_trajectory(world_model) for f in present.values()])  # (N, K, D)
    current = np.concatenate([f.current_latent() for f in present.values()]).astype(np.float64)  # (N, D)
    curve = ReadoutCurve([], [], [], [], _cv_auc(make_scorer, current, y, groups, cfg, "readout z_t"), len(y))
    for k in readout_steps(real.shape[1], every):
        keep = ~np.isnan(real[:, k - 1]).any(axis=1)  # (N,) attempts with a frame k steps ahead
        curve.steps.append(k)
        curve.attempts.append(int(keep.sum()))
        if np.bincount(y[keep], minlength=2).min() < cfg.n_folds:
            curve.real.append(float("nan"))
            curve.rollout.append(float("nan"))
            continue
        for values, out, name in ((real, curve.real, "real"), (rollout, curve.rollout, "rollout")):
            x = values[keep, k - 1].astype(np.float64)  # (N', D)
            out.append(_cv_auc(make_scorer, x, y[keep], groups[keep], cfg, f"readout {name} k={k}"))
    return curve
