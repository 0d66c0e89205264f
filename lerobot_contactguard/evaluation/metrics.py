"""Classification metrics of a failure monitor at its threshold.

Conventions (the paper's, App. "Per-Task Operating Points"): label 1 = failure = the positive class; a monitor
aborts (predicts failure) when its score is strictly above tau. TP is a vetoed failure, FP a false abort, TN an
allowed success, FN a missed failure.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from sklearn.metrics import (
    balanced_accuracy_score,
    brier_score_loss,
    confusion_matrix,
    precision_score,
    recall_score,
    roc_auc_score,
)


def check_binary_labels(labels: np.ndarray, where: str) -> np.ndarray:
    """Return `labels` as an int array of 0/1, or raise naming `where` if it is empty or holds one class."""
    labels = np.asarray(labels)
    if labels.ndim != 1 or labels.size == 0:
        raise ValueError(f"{where}: expected a non-empty 1-d label vector, got shape {labels.shape}")
    values = set(np.unique(labels).tolist())
    if not values <= {0, 1}:
        raise ValueError(f"{where}: labels must be 0 (success) or 1 (failure), got values {sorted(values)}")
    if len(values) < 2:
        only = "failures" if values == {1} else "successes"
        raise ValueError(
            f"{where}: all {labels.size} attempts are {only}; AUC and thresholds need both classes"
        )
    return labels.astype(np.int64)


def predict_abort(scores: np.ndarray, tau: float) -> np.ndarray:
    """Abort decisions (N,) in {0, 1}: 1 where the failure score is strictly above `tau`."""
    return (np.asarray(scores) > tau).astype(np.int64)


def false_abort_rate(labels: np.ndarray, aborts: np.ndarray) -> float:
    """FP / (FP + TN): the fraction of successful attempts the monitor would abort."""
    tn, fp, _, _ = confusion_matrix(labels, aborts, labels=[0, 1]).ravel()
    return float(fp / (fp + tn)) if fp + tn else float("nan")


def roc_auc(labels: np.ndarray, scores: np.ndarray, where: str = "roc_auc") -> float:
    """ROC AUC of failure scores (higher = more likely failure) against labels (1 = failure)."""
    return float(roc_auc_score(check_binary_labels(labels, where), np.asarray(scores, dtype=np.float64)))


def auc_by_kind(labels: np.ndarray, scores: np.ndarray, kinds: np.ndarray) -> dict[str, tuple[float, int]]:
    """Per failure kind: (ROC AUC of that kind's failures against every success, number of those failures).

    ``kinds`` (N,) names each failure's kind ("" or None for successes and unnamed failures, which are left
    out); kinds are sorted by name. Which failures a monitor catches, rather than how many.
    """
    labels = check_binary_labels(labels, "auc_by_kind")
    kinds = np.array(["" if k is None else str(k) for k in kinds], dtype=object)
    scores = np.asarray(scores, dtype=np.float64)
    successes = labels == 0
    out = {}
    for kind in sorted({k for k, y in zip(kinds, labels, strict=True) if y == 1 and k}):
        keep = successes | ((labels == 1) & (kinds == kind))
        out[kind] = (
            roc_auc(labels[keep], scores[keep], f"auc_by_kind[{kind}]"),
            int((kinds[keep] == kind).sum()),
        )
    return out


def auc_within_groups(labels: np.ndarray, scores: np.ndarray, groups: np.ndarray) -> dict[str, dict]:
    """Per group (e.g. the cause an attempt was set up to test): the ROC AUC of its failures against its own
    successes, averaged over the rows of ``scores`` (S, N) (one per CV seed; (N,) is one row), with the
    group's attempts and failures. Groups with one outcome only get ``auc`` None; "" groups are left out.

    Whether a monitor tells the outcomes apart once the kind of attempt is fixed: a group near 0.5 is one
    whose outcome the monitor cannot read.
    """
    labels = check_binary_labels(labels, "auc_within_groups")
    scores = np.atleast_2d(np.asarray(scores, dtype=np.float64))  # (S, N)
    groups = np.array(["" if g is None else str(g) for g in groups], dtype=object)
    out = {}
    for group in sorted(set(groups) - {""}):
        keep = groups == group
        y = labels[keep]
        both = 0 < y.sum() < len(y)
        aucs = [roc_auc(y, row[keep], f"auc_within_groups[{group}]") for row in scores] if both else []
        out[group] = {
            "auc": float(np.mean(aucs)) if both else None,
            "attempts": int(keep.sum()),
            "failures": int(y.sum()),
        }
    return out


@dataclass(frozen=True)
class BinaryMetrics:
    """The paper's operating-point table row for one monitor on one split."""

    auc: float
    balanced_accuracy: float
    precision: float
    recall: float
    false_abort_rate: float
    tau: float
    tp: int
    fp: int
    tn: int
    fn: int
    n_failures: int
    n_successes: int
    brier: float | None = None
    """Mean squared error of the scores read as P(fail) (how well they are calibrated, not only ranked);
    None for scores that are not probabilities (outside [0, 1])."""

    def to_dict(self) -> dict[str, float | int | None]:
        return asdict(self)


def binary_metrics(
    labels: np.ndarray, scores: np.ndarray, tau: float, where: str = "metrics"
) -> BinaryMetrics:
    """All metrics of failure `scores` (N,) against `labels` (N,) at threshold `tau`."""
    labels = check_binary_labels(labels, where)
    aborts = predict_abort(scores, tau)
    tn, fp, fn, tp = (int(v) for v in confusion_matrix(labels, aborts, labels=[0, 1]).ravel())
    return BinaryMetrics(
        auc=roc_auc(labels, scores, where),
        balanced_accuracy=float(balanced_accuracy_score(labels, aborts)),
        precision=float(precision_score(labels, aborts, zero_division=0.0)),
        recall=float(recall_score(labels, aborts, zero_division=0.0)),
        false_abort_rate=false_abort_rate(labels, aborts),
        tau=float(tau),
        tp=tp,
        fp=fp,
        tn=tn,
        fn=fn,
        n_failures=int(labels.sum()),
        n_successes=int((1 - labels).sum()),
        brier=brier_score(labels, scores),
    )


def brier_score(labels: np.ndarray, scores: np.ndarray) -> float | None:
    """sklearn's Brier score of P(fail) ``scores`` (N,) against ``labels`` (N,); None unless every score lies
    in [0, 1]."""
    scores = np.asarray(scores, dtype=np.float64)
    if not (np.isfinite(scores).all() and (scores >= 0).all() and (scores <= 1).all()):
        return None
    return float(brier_score_loss(labels, scores))
