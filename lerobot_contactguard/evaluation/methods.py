"""A monitor under evaluation = a feature builder + a scorer; baselines and ablations are all of this form.

A feature builder turns labelled attempts (an `AttemptFeatures`) and optional replacement actions into a feature
matrix X (N, F). A scorer fits (`fit(X, y)`), scores (`predict_proba(X)`) and carries its threshold (`tau`).
Evaluation then runs the same procedure for every method: fit on train, threshold its validation scores with
the guard's rule (`select_threshold`), score the test split.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

if TYPE_CHECKING:
    from lerobot_contactguard.features import AttemptFeatures


class Scorer(Protocol):
    """What evaluation needs of a failure monitor (FailureProbe, DirectMLP and RNDDetector provide it)."""

    tau: float | None
    """Abort when the score > tau; set by evaluation from the validation split (None until then)."""

    def fit(self, x: np.ndarray, y: np.ndarray) -> Scorer: ...

    def predict_proba(self, x: np.ndarray) -> np.ndarray: ...


FeatureBuilder = Callable[["AttemptFeatures", "np.ndarray | None"], np.ndarray]
"""(attempts, actions (N, K, A) normalised or None for the recorded ones) -> X (N, F)."""


@dataclass(frozen=True)
class Method:
    """One row of the evaluation tables."""

    name: str
    """Row label, e.g. "ContactGuard", "Current latent"."""
    features: FeatureBuilder
    """How X is made from the attempts (and optionally replaced actions)."""
    make_scorer: Callable[[], Scorer]
    """A fresh, unfitted scorer (or a frozen one whose fit is a no-op)."""
    trained: bool = True
    """False for a frozen scorer (the guard's own probe): no train/val split is needed."""
    description: str = ""
    """One line for the report."""


class FrozenScorer:
    """A fitted scorer whose fit and threshold are frozen: the guard's own probe and tau, used as deployed."""

    def __init__(self, scorer: Scorer) -> None:
        if scorer.tau is None:
            raise ValueError("FrozenScorer needs a scorer with a chosen threshold (tau is None)")
        self._scorer = scorer
        self.tau = scorer.tau

    def fit(self, x: np.ndarray, y: np.ndarray) -> FrozenScorer:
        """No-op: the wrapped scorer stays as fitted."""
        return self

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        return self._scorer.predict_proba(x)


class RecordedRowsScorer:
    """A scorer fit only on the rows of X without NaN (attempts whose real z_{t+K} lies past their episode's
    end: ``future_latent_features`` reads NaN there); it scores every row it is given."""

    def __init__(self, scorer: Scorer) -> None:
        self._scorer = scorer
        self.tau = None

    def fit(self, x: np.ndarray, y: np.ndarray) -> RecordedRowsScorer:
        keep = ~np.isnan(x).any(axis=1)
        self._scorer.fit(x[keep], y[keep])
        return self

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        return self._scorer.predict_proba(x)


def current_latent_features(attempts: AttemptFeatures, actions: np.ndarray | None = None) -> np.ndarray:
    """z_t (N, D); the actions are ignored by construction."""
    return np.asarray(attempts.current_latent(), dtype=np.float64)


def future_latent_features(attempts: AttemptFeatures, actions: np.ndarray | None = None) -> np.ndarray:
    """The real z_{t+K} (N, D): an upper bound that reads the future, never a monitor; actions are ignored."""
    return np.asarray(attempts.future_latent(), dtype=np.float64)


def direct_features(attempts: AttemptFeatures, actions: np.ndarray | None = None) -> np.ndarray:
    """[z_t, flattened chunk] (N, D + K * A): the Direct-linear / Direct-MLP input."""
    chunk = attempts.actions if actions is None else actions  # (N, K, A)
    chunk = np.asarray(chunk, dtype=np.float64)
    return np.concatenate([current_latent_features(attempts), chunk.reshape(len(chunk), -1)], axis=1)


def chunk_step_size(actions: np.ndarray) -> np.ndarray:
    """(N, K, A) chunk -> (N, A): the mean absolute step-to-step change of each action dimension over the
    chunk (normalised action units): how far and how unevenly each joint is commanded to move, sign discarded,
    which a linear probe on the chunk itself cannot compute."""
    actions = np.asarray(actions, dtype=np.float64)
    if actions.ndim != 3 or actions.shape[1] < 2:
        raise ValueError(f"chunk_step_size needs chunks (N, K >= 2, A), got shape {actions.shape}.")
    return np.abs(np.diff(actions, axis=1)).mean(axis=1)


def step_size_features(attempts: AttemptFeatures, actions: np.ndarray | None = None) -> np.ndarray:
    """[z_t, chunk step size] (N, D + A): what the anchor frame shows plus how far and how unevenly the plan
    moves each joint (``chunk_step_size``)."""
    chunk = attempts.actions if actions is None else actions  # (N, K, A)
    return np.concatenate([current_latent_features(attempts), chunk_step_size(chunk)], axis=1)


def check_same_world_model(attempts: AttemptFeatures, fingerprint: str, where: str = "attempts") -> None:
    """Raise if `attempts` were encoded by a world model other than the one with `fingerprint`.

    Features without a recorded fingerprint (built by hand) are accepted.
    """
    recorded = attempts.metadata.get("world_model_fingerprint")
    if recorded is not None and recorded != fingerprint:
        raise ValueError(
            f"{where} were encoded by world model {recorded[:16]}..., not by the one evaluated "
            f"({fingerprint[:16]}...): re-extract the features with this world model"
        )


def predicted_latent_features(world_model) -> FeatureBuilder:
    """Builder of z_hat_{t+K} (N, D), rolled out by `world_model` under the recorded or replaced actions."""
    fingerprint = world_model.fingerprint()

    def build(attempts: AttemptFeatures, actions: np.ndarray | None = None) -> np.ndarray:
        check_same_world_model(attempts, fingerprint)
        return np.asarray(attempts.predicted_latent(world_model, actions=actions), dtype=np.float64)

    return build
