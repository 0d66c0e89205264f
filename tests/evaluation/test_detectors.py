import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from lerobot_contactguard.evaluation.detectors import RNDConfig, RNDDetector
from lerobot_contactguard.evaluation.held_out import ThresholdConfig, fit_threshold_score


def test_rnd_scores_novel_failures_above_successes(latent_splits):
    x, y = latent_splits["train"]
    rnd = RNDDetector(RNDConfig(epochs=100)).fit(x, y)
    x_test, y_test = latent_splits["test"]
    assert roc_auc_score(y_test, rnd.predict_proba(x_test)) > 0.75


def test_rnd_never_reads_the_failures(make_latents):
    x, y = make_latents(40, 8, 2.5, seed=0)
    altered = x.copy()
    altered[y == 1] = 1e3  # anything the detector sees of failures would change its fit
    a = RNDDetector(RNDConfig(epochs=50)).fit(x, y)
    b = RNDDetector(RNDConfig(epochs=50)).fit(altered, y)
    probe, _ = make_latents(10, 8, 2.5, seed=1)
    np.testing.assert_allclose(a.predict_proba(probe), b.predict_proba(probe))


def test_rnd_threshold_for_a_target_false_abort_rate(latent_splits):
    x = {s: v[0] for s, v in latent_splits.items()}
    y = {s: v[1] for s, v in latent_splits.items()}
    rnd = RNDDetector(RNDConfig(epochs=100))
    _, tau = fit_threshold_score(rnd, x, y, ThresholdConfig("far", 0.1))
    assert rnd.tau == tau
    assert np.mean(rnd.predict_proba(x["val"])[y["val"] == 0] > tau) <= 0.1


def test_rnd_needs_successes(make_latents):
    x, _ = make_latents(10, 4, 1.0, seed=0)
    with pytest.raises(ValueError, match="at least 2 successful"):
        RNDDetector().fit(x, np.ones(10, dtype=int))


def test_rnd_config_names_the_bad_value():
    with pytest.raises(ValueError, match="epochs"):
        RNDConfig(epochs=0)
