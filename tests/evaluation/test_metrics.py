import numpy as np
import pytest
from sklearn.metrics import (
    balanced_accuracy_score,
    confusion_matrix,
    precision_score,
    recall_score,
    roc_auc_score,
)

from lerobot_contactguard.evaluation.metrics import (
    binary_metrics,
    check_binary_labels,
    false_abort_rate,
    predict_abort,
)
from lerobot_contactguard.probe import select_threshold

LABELS = np.array([1, 0, 1, 1, 0, 0, 0, 1, 0, 1, 0, 0])
SCORES = np.array([0.9, 0.1, 0.65, 0.4, 0.3, 0.7, 0.2, 0.8, 0.55, 0.35, 0.05, 0.6])


def test_metrics_match_scikit_learn_on_fixed_vectors():
    tau = 0.5
    m = binary_metrics(LABELS, SCORES, tau)
    aborts = (tau < SCORES).astype(int)
    tn, fp, fn, tp = confusion_matrix(LABELS, aborts).ravel()
    assert (m.tp, m.fp, m.tn, m.fn) == (tp, fp, tn, fn) == (3, 3, 4, 2)
    assert m.auc == pytest.approx(roc_auc_score(LABELS, SCORES))
    assert m.balanced_accuracy == pytest.approx(balanced_accuracy_score(LABELS, aborts))
    assert m.precision == pytest.approx(precision_score(LABELS, aborts))
    assert m.recall == pytest.approx(recall_score(LABELS, aborts))
    assert m.false_abort_rate == pytest.approx(3 / 7)
    assert (m.n_failures, m.n_successes) == (5, 7)
    assert m.brier == pytest.approx(np.mean((SCORES - LABELS) ** 2))
    # a score that is not a probability (a novelty score, a logit) has no Brier score
    assert binary_metrics(LABELS, SCORES * 2 - 0.5, tau).brier is None


def test_abort_is_strictly_above_tau():
    np.testing.assert_array_equal(predict_abort(np.array([0.4, 0.5, 0.6]), 0.5), [0, 0, 1])


def test_false_abort_rate_counts_only_successes():
    labels = np.array([0, 0, 0, 0, 1, 1])
    assert false_abort_rate(labels, np.array([1, 0, 0, 0, 0, 0])) == pytest.approx(0.25)
    assert false_abort_rate(labels, np.array([0, 0, 0, 0, 1, 1])) == 0.0


def test_youden_threshold_on_a_known_roc_gives_the_best_operating_point():
    # Failures score 0.6..0.9 and one at 0.2; successes 0.1..0.5 and one at 0.7.
    labels = np.array([1, 1, 1, 1, 1, 0, 0, 0, 0, 0])
    scores = np.array([0.9, 0.8, 0.65, 0.6, 0.2, 0.7, 0.5, 0.4, 0.3, 0.1])
    tau = select_threshold(labels, scores, "youden")
    # The J-optimal cut flags >= 0.6: TPR 4/5, FPR 1/5, J = 0.6; tau lies between 0.5 and 0.6.
    assert 0.5 < tau < 0.6
    m = binary_metrics(labels, scores, tau)
    assert (m.tp, m.fp, m.tn, m.fn) == (4, 1, 4, 1)
    assert m.recall - m.false_abort_rate == pytest.approx(0.6)


@pytest.mark.parametrize("labels", [np.zeros(5), np.ones(5)])
def test_single_class_is_a_clear_error(labels):
    with pytest.raises(ValueError, match="need both classes"):
        binary_metrics(labels, np.linspace(0, 1, 5), 0.5, where="test split")


def test_labels_other_than_zero_and_one_are_rejected():
    with pytest.raises(ValueError, match="0 \\(success\\) or 1 \\(failure\\)"):
        check_binary_labels(np.array([0, 1, 2]), "test split")


def test_auc_by_kind_scores_each_failure_kind_against_every_success():
    from lerobot_contactguard.evaluation.metrics import auc_by_kind

    labels = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    kinds = np.array(["", "", None, "", "miss", "miss", "slip", "slip"], dtype=object)
    scores = np.array([0.1, 0.2, 0.3, 0.6, 0.9, 0.8, 0.15, 0.5])  # misses above every success, slips mixed
    per_kind = auc_by_kind(labels, scores, kinds)
    assert per_kind == {"miss": (1.0, 2), "slip": (pytest.approx(0.5), 2)}


def test_auc_within_groups_scores_each_cause_against_its_own_successes():
    from lerobot_contactguard.evaluation.metrics import auc_within_groups

    labels = np.array([0, 1, 0, 1, 0, 0, 1, 1, 0])
    causes = np.array(["shake", "shake", "lateral", "lateral", "nominal", "nominal", "shake", "lateral", ""])
    # seed 0 orders lateral perfectly and shake backwards; seed 1 gets shake half right
    scores = np.array(
        [
            [0.9, 0.1, 0.2, 0.8, 0.0, 0.1, 0.2, 0.7, 0.5],
            [0.5, 0.6, 0.3, 0.9, 0.2, 0.1, 0.4, 0.8, 0.5],
        ]
    )
    per = auc_within_groups(labels, scores, causes)
    assert set(per) == {"lateral", "nominal", "shake"}  # "" is no cause
    assert per["lateral"] == {"auc": 1.0, "attempts": 3, "failures": 2}
    assert per["shake"]["auc"] == pytest.approx((0.0 + 0.5) / 2) and per["shake"]["failures"] == 2
    assert per["nominal"] == {"auc": None, "attempts": 2, "failures": 0}  # one outcome only
    single = auc_within_groups(labels, scores[0], causes)  # one row of scores
    assert single["shake"]["auc"] == 0.0
