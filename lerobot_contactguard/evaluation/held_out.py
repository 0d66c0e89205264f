"""The train / validation / test protocol: fit on train, choose tau on validation, measure on test."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from lerobot_contactguard.evaluation.methods import Method, Scorer
from lerobot_contactguard.evaluation.metrics import BinaryMetrics, binary_metrics, check_binary_labels
from lerobot_contactguard.probe import select_threshold

if TYPE_CHECKING:
    from lerobot_contactguard.features import AttemptFeatures

SPLIT_NAMES = ("train", "val", "test")


@dataclass(frozen=True)
class ThresholdConfig:
    """How every fitted monitor picks tau on the validation split."""

    method: str = "youden"
    """"youden" (max TPR - FPR, the paper) or "far" (the lowest tau with validation FAR <= target_far)."""
    target_far: float = 0.1
    """Target false-abort rate FP / (FP + TN) for method "far", in (0, 1)."""
    resamples: int = 0
    """> 0: tau is the median of the method's taus on this many class-stratified resamples of the
    validation split (``probe.select_threshold``); 0: the method on the split itself."""

    def __post_init__(self) -> None:
        if self.method not in ("youden", "far"):
            raise ValueError(f"threshold method must be 'youden' or 'far', got {self.method!r}")
        if not 0.0 < self.target_far < 1.0:
            raise ValueError(f"target_far must be in (0, 1), got {self.target_far}")
        if not isinstance(self.resamples, int) or self.resamples < 0:
            raise ValueError(f"threshold resamples must be an integer >= 0, got {self.resamples!r}")


@dataclass(frozen=True)
class Splits:
    """Labelled attempts per split; train and val are optional (a frozen guard needs only test)."""

    test: AttemptFeatures
    train: AttemptFeatures | None = None
    val: AttemptFeatures | None = None

    def present(self) -> dict[str, AttemptFeatures]:
        return {name: getattr(self, name) for name in SPLIT_NAMES if getattr(self, name) is not None}

    def labels(self, split: str) -> np.ndarray:
        return np.asarray(getattr(self, split).labels, dtype=np.int64)

    def pooled_labels(self) -> np.ndarray:
        """(N,) labels of every present split, in ``present()`` order: the cross-validation pool."""
        return np.concatenate([self.labels(s) for s in self.present()])

    def pooled_groups(self) -> np.ndarray:
        """(N,) episode ids of the pool (``pooled_episode_groups`` of the present splits)."""
        return pooled_episode_groups(list(self.present().values()))


def episode_offsets(parts: list[AttemptFeatures]) -> np.ndarray:
    """(P,) int64: what each of ``parts`` (splits, datasets) adds to its episode indices when they are pooled,
    past the previous parts' largest, so that episodes of different parts never share an id and the ids keep
    the parts' order (the folds of a grouped cross-validation do not depend on the offsets)."""
    return np.cumsum([0, *(int(np.max(p.episode_index)) + 1 for p in parts[:-1])]).astype(np.int64)


def pooled_episode_groups(parts: list[AttemptFeatures]) -> np.ndarray:
    """(N,) episode ids of ``parts``' attempts pooled in order, offset by ``episode_offsets``."""
    offsets = episode_offsets(parts)
    return np.concatenate([np.asarray(p.episode_index) + o for p, o in zip(parts, offsets, strict=True)])


@dataclass
class MethodResult:
    """Test-split outcome of one method."""

    name: str
    metrics: BinaryMetrics
    scores: np.ndarray  # (N_test,) failure scores
    labels: np.ndarray  # (N_test,) 1 = failure
    scorer: Scorer
    details: dict = field(default_factory=dict)


@dataclass(frozen=True)
class NotRun:
    """A method that could not be evaluated, and why."""

    name: str
    reason: str


def fit_threshold_score(
    scorer: Scorer,
    x: dict[str, np.ndarray],
    y: dict[str, np.ndarray],
    threshold: ThresholdConfig,
) -> tuple[np.ndarray, float]:
    """Fit on x["train"], set the scorer's tau from its scores on x["val"] (``threshold``'s rule), return
    (test scores (N_test,), tau)."""
    check_binary_labels(y["train"], "training split")
    y_val = check_binary_labels(y["val"], "validation split")
    scorer.fit(x["train"], y["train"])
    p_val = np.asarray(scorer.predict_proba(x["val"]), dtype=np.float64)  # (N_val,)
    scorer.tau = select_threshold(y_val, p_val, threshold.method, threshold.target_far, threshold.resamples)
    return np.asarray(scorer.predict_proba(x["test"]), dtype=np.float64), scorer.tau


def build_features(
    method: Method, splits: Splits, actions: dict[str, np.ndarray] | None = None
) -> dict[str, np.ndarray]:
    """X per present split (the splits a frozen method does not need are skipped)."""
    actions = actions or {}
    needed = SPLIT_NAMES if method.trained else ("test",)
    return {
        name: method.features(feats, actions.get(name))
        for name, feats in splits.present().items()
        if name in needed
    }


def evaluate_method(
    method: Method,
    splits: Splits,
    threshold: ThresholdConfig,
    actions: dict[str, np.ndarray] | None = None,
) -> MethodResult | NotRun:
    """Evaluate one method on the held-out split; `actions` optionally replaces each split's chunks."""
    if method.trained and (splits.train is None or splits.val is None):
        return NotRun(method.name, "needs train and validation attempts (pass train/val dataset roots)")
    x = build_features(method, splits, actions)
    y = {name: splits.labels(name) for name in x}
    scorer = method.make_scorer()
    if method.trained:
        scores, tau = fit_threshold_score(scorer, x, y, threshold)
    else:
        scores, tau = np.asarray(scorer.predict_proba(x["test"]), dtype=np.float64), float(scorer.tau)
    metrics = binary_metrics(y["test"], scores, tau, where=f"{method.name} on the test split")
    details = {"selected": scorer.selected} if getattr(scorer, "selected", None) else {}
    return MethodResult(method.name, metrics, scores, y["test"], scorer, details)
