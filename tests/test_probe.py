import json

import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import roc_auc_score
from sklearn.preprocessing import StandardScaler

from lerobot_contactguard.probe import (
    PROBE_META,
    PROBE_WEIGHTS,
    TAU_BOOTSTRAP,
    FailureProbe,
    ProbeConfig,
    central_interval,
    resampled_taus,
    select_threshold,
)


def separable(n=60, d=4, shift=1.5, seed=0):
    rng = np.random.default_rng(seed)
    y = np.arange(n) % 2
    X = rng.normal(size=(n, d)) * [1.0, 10.0, 0.1, 1.0][:d] + [5.0, -3.0, 0.0, 2.0][:d]
    X[:, 0] += shift * y
    return X, y


@pytest.mark.filterwarnings("ignore:.C. was deprecated")
def test_fit_matches_sklearn_pipeline_on_train_statistics():
    X, y = separable()
    probe = FailureProbe().fit(X, y)
    scaler = StandardScaler().fit(X)
    ref = LogisticRegression(C=1.0, class_weight="balanced", max_iter=1000).fit(scaler.transform(X), y)
    np.testing.assert_allclose(probe.mean, X.mean(axis=0))
    np.testing.assert_allclose(probe.scale, X.std(axis=0))
    X_new = X + 100.0  # other splits never move the standardisation
    np.testing.assert_allclose(
        probe.predict_proba(X_new), ref.predict_proba(scaler.transform(X_new))[:, 1], rtol=1e-6
    )
    probe.choose_threshold(X_new, y)
    np.testing.assert_allclose(probe.mean, X.mean(axis=0))


def test_class_balance_matters():
    X, y = separable(n=80)
    y = np.where(np.arange(80) < 70, 0, y)  # few failures
    balanced = FailureProbe().fit(X, y).predict_proba(X).mean()
    plain = FailureProbe(ProbeConfig(class_weight="none")).fit(X, y).predict_proba(X).mean()
    assert balanced > plain


def test_youden_on_a_known_roc():
    y = np.array([0, 0, 0, 0, 1, 1, 1, 1])
    p = np.array([0.1, 0.2, 0.3, 0.6, 0.4, 0.7, 0.8, 0.9])
    # J at score >= 0.7: TPR 3/4 - FPR 0 = 0.75 (best); at >= 0.4: 1 - 1/4 = 0.75 too, roc_curve's first max wins
    tau = select_threshold(y, p, "youden")
    assert 0.6 < tau < 0.7
    assert ((p > tau) == np.array([0, 0, 0, 0, 0, 1, 1, 1], bool)).all()


def test_far_target_on_a_known_roc():
    y = np.array([0, 0, 0, 0, 0, 1, 1, 1, 1, 1])
    p = np.array([0.05, 0.1, 0.2, 0.5, 0.9, 0.3, 0.6, 0.7, 0.8, 0.95])
    tau = select_threshold(y, p, "far", target_far=0.2)  # one false abort allowed out of five
    assert 0.5 < tau < 0.6  # >= 0.6 flags 4/5 failures and one success (0.9)
    pred = p > tau
    assert pred[y == 0].mean() <= 0.2 and pred[y == 1].mean() == 0.8
    assert select_threshold(y, p, "far", target_far=0.0) >= 0.9  # no false abort: only 0.95 flagged


def test_choose_threshold_reports_validation_far():
    X, y = separable(n=80, shift=1.0)
    X_val, y_val = separable(n=60, shift=1.0, seed=1)
    probe = FailureProbe().fit(X, y)
    probe.choose_threshold(X_val, y_val, method="far", target_far=0.1)
    m = probe.val_metrics
    assert probe.threshold_method == "far" and m["target_far"] == 0.1
    assert m["far"] <= 0.1 and m["fp"] + m["tn"] == (y_val == 0).sum()
    assert m["auc"] == pytest.approx(roc_auc_score(y_val, probe.predict_proba(X_val)))
    assert probe.predict(X_val).sum() == m["tp"] + m["fp"]


def test_save_load_round_trip_and_fingerprint(tmp_path):
    X, y = separable()
    probe = FailureProbe(
        metadata={"world_model_fingerprint": "abc123", "feature": "predicted", "k_pre": 15}
    ).fit(X, y)
    probe.choose_threshold(X, y)
    probe.save(tmp_path / "p")
    assert (tmp_path / "p" / PROBE_WEIGHTS).is_file()
    meta = json.loads((tmp_path / "p" / PROBE_META).read_text())
    assert meta["world_model_fingerprint"] == "abc123" and meta["tau"] == probe.tau and meta["k_pre"] == 15
    loaded = FailureProbe.load(tmp_path / "p", expected_fingerprint="abc123")
    np.testing.assert_allclose(loaded.predict_proba(X), probe.predict_proba(X), rtol=1e-5)
    assert loaded.tau == probe.tau and loaded.metadata["feature"] == "predicted"
    with pytest.raises(ValueError, match=r"'abc123'.*'def456'"):
        FailureProbe.load(tmp_path / "p", expected_fingerprint="def456")


@pytest.mark.parametrize("labels", [np.zeros(10), np.ones(10)])
def test_single_class_is_refused(labels):
    X = np.random.default_rng(0).normal(size=(10, 3))
    with pytest.raises(ValueError, match="single class"):
        FailureProbe().fit(X, labels)


def test_bad_inputs():
    X, y = separable()
    with pytest.raises(ValueError, match="no labelled attempts"):
        FailureProbe().fit(X[:0], y[:0])
    with pytest.raises(ValueError, match=r"\(N, D\)"):
        FailureProbe().fit(X, y[:5])
    with pytest.raises(RuntimeError, match="not fitted"):
        FailureProbe().predict_proba(X)
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        FailureProbe().fit(X, y).predict_proba(X[:, :2])
    with pytest.raises(ValueError, match="threshold"):
        ProbeConfig(threshold="median")
    with pytest.raises(FileNotFoundError, match=r"probe\.safetensors"):
        FailureProbe.load("/nonexistent")


def test_held_out_scores_of_one_class_are_refused():
    X, y = separable()
    probe = FailureProbe().fit(X, y)
    p_fail = probe.predict_proba(X)[None]  # (1, N)
    tau = probe.tau
    with pytest.raises(ValueError, match=r"validation split has a single class .*all success"):
        probe.threshold_on_scores(np.zeros_like(y), p_fail)
    with pytest.raises(ValueError, match=r"out-of-fold split has a single class .*all failure"):
        probe.threshold_on_scores(np.ones_like(y), np.repeat(p_fail, 3, axis=0), out_of_fold=True)
    with pytest.raises(ValueError, match="held-out split has no labelled attempts"):
        probe.calibrate(y[:0], p_fail[:, :0])
    with pytest.raises(ValueError, match=r"\(S, N\)"):
        probe.calibrate(y, p_fail[:, :5])
    assert probe.tau == tau and probe.calibration is None  # a refused call changes nothing


def nuisance(n, seed=0):
    """The outcome lies in the difference of two dimensions that share a large nuisance, among 8 of noise: a
    probe needs weak regularisation to find it (strong shrinkage leans on each dimension alone)."""
    rng = np.random.default_rng(seed)
    y = np.arange(n) % 2
    X = rng.normal(size=(n, 10))
    shared = 10 * rng.normal(size=n)
    X[:, 0] = shared + 0.3 * rng.normal(size=n)
    X[:, 1] = shared + 2.0 * y + 0.3 * rng.normal(size=n)
    return X, y


def test_a_c_grid_chooses_the_regularisation_by_cross_validation_on_the_training_split(tmp_path):
    """On 40 training attempts the grid's cross-validation picks the C that ranks 2000 new attempts far better
    than the paper's C = 1 does; the chosen C and every C's CV AUC are saved and read back."""
    X, y = nuisance(40)
    X_new, y_new = nuisance(2000, seed=1)
    grid = ProbeConfig(C_grid=[100.0, 0.001, 1.0])
    probe = FailureProbe(grid).fit(X, y)
    fixed = FailureProbe().fit(X, y)
    assert probe.C == 100.0 and fixed.C == 1.0 and fixed.cv_auc == {}
    assert list(probe.cv_auc) == [0.001, 1.0, 100.0] and probe.cv_auc[100.0] == max(probe.cv_auc.values())
    auc = roc_auc_score(y_new, probe.predict_proba(X_new))
    assert auc > 0.85 and auc > roc_auc_score(y_new, fixed.predict_proba(X_new)) + 0.2
    probe.choose_threshold(X, y)
    loaded = FailureProbe.load(probe.save(tmp_path / "p"))
    assert (loaded.C, loaded.cv_auc, loaded.config) == (probe.C, probe.cv_auc, grid)
    assert "C" not in loaded.metadata and "cv_auc" not in loaded.metadata


def test_a_c_grid_needs_two_attempts_of_each_class():
    X, y = nuisance(12)
    y[:] = 0
    y[0] = 1
    with pytest.raises(ValueError, match=r"probe\.C_grid needs at least 2 attempts of each class.*\[11, 1\]"):
        FailureProbe(ProbeConfig(C_grid=[0.1, 1.0])).fit(X, y)
    with pytest.raises(ValueError, match=r"C_grid.*> 0.*-1"):
        ProbeConfig(C_grid=[0.1, -1.0])
    with pytest.raises(ValueError, match="cv_folds"):
        ProbeConfig(cv_folds=1)


def test_the_tau_interval_says_how_firmly_the_validation_split_fixes_tau():
    """Youden's tau on 40 overlapping validation attempts moves far on resamples of them, on 2000 from the same
    distribution it hardly moves; the fitted probe records the interval around its own tau."""
    widths = {}
    for n in (40, 2000):
        X_val, y_val = separable(n=n, shift=1.0, seed=3)
        probe = FailureProbe().fit(*separable(n=80, shift=1.0))
        probe.choose_threshold(X_val, y_val)
        assert "tau_low" not in probe.val_metrics  # only a fit that asks for it records the interval
        tau = probe.choose_threshold(X_val, y_val, interval=True)
        m = probe.val_metrics
        assert m["tau_low"] <= tau <= m["tau_high"]
        widths[n] = m["tau_high"] - m["tau_low"]
    assert widths[40] > 2 * widths[2000]


def test_a_point_rule_tau_keeps_its_value_when_its_interval_is_recorded():
    """Under the point rule the interval comes from TAU_BOOTSTRAP resamples; the tau stays the split's own."""
    X_val, y_val = separable(n=40, shift=1.0, seed=3)
    probe = FailureProbe(ProbeConfig(tau_resamples=0)).fit(*separable(n=80, shift=1.0))
    point = probe.choose_threshold(X_val, y_val)
    assert probe.choose_threshold(X_val, y_val, interval=True) == point
    taus = resampled_taus(y_val, probe.predict_proba(X_val), "youden", 0.1, TAU_BOOTSTRAP)
    assert (probe.val_metrics["tau_low"], probe.val_metrics["tau_high"]) == central_interval(taus)
    assert probe.val_metrics["tau_low"] < probe.val_metrics["tau_high"]


def test_the_tau_interval_of_a_false_abort_budget_keeps_that_budget():
    """A tau chosen for a 5 % budget moves on resamples inside the taus of that budget, above those of 30 %."""
    X_val, y_val = separable(n=400, shift=1.0, seed=3)
    probe = FailureProbe(ProbeConfig(threshold="far")).fit(*separable(n=80, shift=1.0))
    intervals = {}
    for budget in (0.05, 0.3):
        tau = probe.choose_threshold(X_val, y_val, target_far=budget, interval=True)
        intervals[budget] = probe.val_metrics["tau_low"], probe.val_metrics["tau_high"]
        assert intervals[budget][0] <= tau <= intervals[budget][1]
    assert intervals[0.05][0] > intervals[0.3][1]


def test_a_bagged_tau_moves_less_between_validation_splits_than_the_point_rule():
    """Youden's tau on 40 validation attempts, drawn 30 times from one distribution: the median over 300
    resamples of each split varies less from split to split than the rule on the split itself, and it is the
    median of the resampled taus whose interval the fit records."""
    probe = FailureProbe().fit(*separable(n=200, shift=1.0))
    taus = {0: [], 300: []}
    for seed in range(30):
        X_val, y_val = separable(n=40, shift=1.0, seed=100 + seed)
        for resamples in taus:
            taus[resamples].append(probe.choose_threshold(X_val, y_val, resamples=resamples))
    assert np.std(taus[300]) < np.std(taus[0])
    assert probe.val_metrics["tau_resamples"] == 300
    p_fail = probe.predict_proba(X_val)
    draws = resampled_taus(y_val, p_fail, "youden", 0.1, 300)
    assert probe.tau == np.median(draws)
    probe.choose_threshold(X_val, y_val, interval=True)  # the interval of the very draws the median came from
    assert (probe.val_metrics["tau_low"], probe.val_metrics["tau_high"]) == central_interval(draws)
    assert probe.val_metrics["tau_low"] <= probe.tau <= probe.val_metrics["tau_high"]
    assert select_threshold(y_val, p_fail, "youden", resamples=0) == taus[0][-1]


def test_calibration_makes_an_overconfident_probe_s_p_fail_the_held_out_failure_rate_and_keeps_its_decisions(
    tmp_path,
):
    """A probe fit on nearly separable training features, scoring held-out features where the classes overlap,
    says P(fail) near 0 or 1 of attempts that often end the other way; calibrated on held-out scores its P(fail)
    matches their failure rate (lower Brier score on other held-out attempts), while tau moves with it so every
    decision and the AUC stay as they were. It saves and loads with the probe; a fresh load of a probe saved
    before calibration existed is uncalibrated."""
    rng = np.random.default_rng(0)

    def attempts(n, noise):
        y = rng.integers(0, 2, n)
        X = rng.normal(size=(n, 4)) * noise
        X[:, 0] += 4.0 * y  # the outcome, along one direction; ``noise`` blurs it
        return X, y

    probe = FailureProbe().fit(*attempts(200, 0.3))  # nearly separable: a steep logistic regression
    (x_cal, y_cal), (x_new, y_new) = attempts(400, 3.0), attempts(400, 3.0)
    probe.choose_threshold(x_cal, y_cal, interval=True)
    raw_tau, raw_new = probe.tau, probe.predict_proba(x_new)
    raw_interval = (probe.val_metrics["tau_low"], probe.val_metrics["tau_high"])
    calibration = probe.calibrate(y_cal, probe.predict_proba(x_cal)[None])
    assert calibration is probe.calibration and 0 < calibration["slope"] < 1  # it flattens the logits
    p_new = probe.predict_proba(x_new)

    def brier(p):
        return float(np.mean((p - y_new) ** 2))

    assert brier(p_new) < brier(raw_new) - 0.02, (brier(p_new), brier(raw_new))
    assert np.array_equal(p_new > probe.tau, raw_new > raw_tau) and probe.tau != raw_tau
    assert roc_auc_score(y_new, p_new) == pytest.approx(roc_auc_score(y_new, raw_new))
    assert probe.val_metrics["tau_low"] <= probe.tau <= probe.val_metrics["tau_high"]
    assert (probe.val_metrics["tau_low"], probe.val_metrics["tau_high"]) != raw_interval
    # a tau of 1 (veto nothing) or 0 (veto every grasp) keeps its decisions
    assert probe._calibrated(1.0) == 1.0 and probe._calibrated(0.0) == 0.0
    with pytest.raises(RuntimeError, match="calibrated already"):
        probe.calibrate(y_cal, probe.predict_proba(x_cal)[None])
    with pytest.raises(ValueError, match=r"\(S, N\)"):
        FailureProbe().fit(x_cal, y_cal).calibrate(y_cal, np.zeros(len(y_cal)))

    probe.save(tmp_path / "p")
    loaded = FailureProbe.load(tmp_path / "p")
    np.testing.assert_allclose(loaded.predict_proba(x_new), p_new, rtol=1e-5)
    assert loaded.calibration == calibration
    meta = json.loads((tmp_path / "p" / PROBE_META).read_text())
    del meta["calibration"]  # as probe.json was written before calibration existed
    (tmp_path / "p" / PROBE_META).write_text(json.dumps(meta))
    old = FailureProbe.load(tmp_path / "p")
    assert old.calibration is None
    np.testing.assert_allclose(old.predict_proba(x_new), raw_new, atol=1e-5)  # the logistic regression's own


def test_scores_that_rank_held_out_attempts_backwards_leave_the_probe_uncalibrated():
    X, y = separable()
    probe = FailureProbe().fit(X, y)
    probe.choose_threshold(X, y)
    tau = probe.tau
    backwards = 1.0 - probe.predict_proba(X)[None]  # (1, N): failures scored as the likeliest successes
    assert probe.calibrate(y, backwards) is None
    assert probe.calibration is None and probe.tau == tau
