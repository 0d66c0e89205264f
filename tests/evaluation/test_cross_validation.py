import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from lerobot_contactguard.evaluation.cross_validation import (
    CVConfig,
    fold_splitter,
    out_of_fold_scores,
    paired_bootstrap_auc_difference,
    per_seed_auc,
)
from lerobot_contactguard.probe import FailureProbe


@pytest.fixture
def pool(make_latents):
    x, y = make_latents(100, 6, 1.5, seed=0)
    groups = np.arange(100) // 2  # two attempts per episode
    return x, y, groups


def test_out_of_fold_scores_cover_every_attempt_once_per_seed(pool):
    x, y, groups = pool
    cfg = CVConfig(seeds=[0, 1, 2], n_folds=5)
    oof = out_of_fold_scores(FailureProbe, x, y, groups, cfg)
    assert oof.shape == (3, 100) and not np.isnan(oof).any()
    assert not np.allclose(oof[0], oof[1])  # other seeds, other folds
    aucs = per_seed_auc(y, oof)
    assert aucs.shape == (3,) and aucs.min() > 0.8


def test_per_seed_auc_matches_scikit_learn_with_ties():
    rng = np.random.default_rng(0)
    y = rng.integers(0, 2, size=40)
    oof = rng.integers(0, 5, size=(3, 40)).astype(float)  # many ties
    np.testing.assert_allclose(per_seed_auc(y, oof), [roc_auc_score(y, row) for row in oof])


def test_folds_are_stratified_and_keep_episodes_together(pool):
    x, y, groups = pool
    for train_idx, test_idx in fold_splitter(CVConfig(), seed=0).split(x, y, groups):
        assert not set(groups[train_idx]) & set(groups[test_idx])
        assert 0.3 < y[test_idx].mean() < 0.7


def test_paired_bootstrap_of_a_method_against_itself_is_zero(pool):
    x, y, groups = pool
    cfg = CVConfig(seeds=[0, 1], n_bootstrap=200)
    oof = out_of_fold_scores(FailureProbe, x, y, groups, cfg)
    ci = paired_bootstrap_auc_difference(y, oof, oof, cfg)
    assert ci.difference == ci.low == ci.high == 0.0 and not ci.excludes_zero


def test_paired_bootstrap_separates_signal_from_noise(pool):
    x, y, groups = pool
    cfg = CVConfig(seeds=[0, 1], n_bootstrap=300)
    informative = out_of_fold_scores(FailureProbe, x, y, groups, cfg)
    noise = out_of_fold_scores(FailureProbe, x[:, 2:], y, groups, cfg)  # the signal lives in dims 0-1
    ci = paired_bootstrap_auc_difference(y, informative, noise, cfg)
    assert ci.low > 0.0 and ci.excludes_zero
    assert ci.low <= ci.difference <= ci.high
    reverse = paired_bootstrap_auc_difference(y, noise, informative, cfg)
    assert reverse.high < 0.0


def test_too_few_attempts_of_a_class_for_the_folds(make_latents):
    x, _ = make_latents(20, 3, 1.0, seed=0)
    y = np.r_[np.ones(3, dtype=int), np.zeros(17, dtype=int)]
    with pytest.raises(ValueError, match=">= 5 attempts of each class"):
        out_of_fold_scores(FailureProbe, x, y, np.arange(20), CVConfig())


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_folds": 1}, "n_folds"),
        ({"seeds": []}, "seeds"),
        ({"confidence": 1.0}, "confidence"),
        ({"n_bootstrap": 10}, "n_bootstrap"),
    ],
)
def test_cv_config_names_the_bad_value(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CVConfig(**kwargs)


def test_held_out_attempts_are_scored_on_x_score_where_it_is_given():
    """Features that separate the classes perfectly when fit, scored on noise: the out-of-fold AUC is the
    noise's, not the fit features' (the guard's seen vs cross-fitted forecasts)."""
    rng = np.random.default_rng(0)
    y = np.r_[np.zeros(30), np.ones(30)].astype(int)
    x = np.c_[y * 4.0 + rng.normal(0, 0.1, 60), rng.normal(0, 1, 60)]  # (60, 2) the first column is y
    noise = rng.normal(0, 1, (60, 2))
    cfg = CVConfig(seeds=[0, 1], n_folds=3, group_by_episode=False)
    groups = np.arange(60)
    seen = per_seed_auc(y, out_of_fold_scores(lambda: FailureProbe(), x, y, groups, cfg))
    scored = per_seed_auc(y, out_of_fold_scores(lambda: FailureProbe(), x, y, groups, cfg, x_score=noise))
    assert seen.min() > 0.99 and abs(scored.mean() - 0.5) < 0.2
