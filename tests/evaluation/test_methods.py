import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from lerobot_contactguard.evaluation.methods import (
    FrozenScorer,
    RecordedRowsScorer,
    check_same_world_model,
    chunk_step_size,
    current_latent_features,
    direct_features,
    predicted_latent_features,
    step_size_features,
)
from lerobot_contactguard.probe import FailureProbe


@pytest.fixture
def attempts(attempt_factory):
    rng = np.random.default_rng(0)
    return attempt_factory(
        rng.normal(size=(6, 3, 16)), rng.normal(size=(6, 5, 4)), np.array([0, 1] * 3), np.arange(6)
    )


def test_direct_features_are_the_anchor_latent_then_the_flattened_chunk(attempts):
    x = direct_features(attempts)
    assert x.shape == (6, 16 + 5 * 4)
    np.testing.assert_array_equal(x[:, :16], attempts.context[:, -1])
    np.testing.assert_array_equal(x[2, 16:20], attempts.actions[2, 0])
    replaced = direct_features(attempts, np.zeros((6, 5, 4)))
    assert np.all(replaced[:, 16:] == 0) and np.array_equal(replaced[:, :16], x[:, :16])


def test_chunk_step_size_is_the_mean_absolute_step_change_per_dimension():
    chunk = np.array([[[0.0, 0.0], [1.0, -2.0], [3.0, -2.0]]])  # (1, K=3, A=2)
    np.testing.assert_allclose(chunk_step_size(chunk), [[1.5, 1.0]])
    ramp = np.linspace(0, 1, 5)[None, :, None]  # a smooth plan: every step the same
    assert chunk_step_size(ramp)[0, 0] == pytest.approx(0.25)
    with pytest.raises(ValueError, match=r"K >= 2.*\(4, 1, 3\)"):
        chunk_step_size(np.zeros((4, 1, 3)))


def test_step_size_features_are_the_anchor_latent_then_the_chunk_step_size(attempts):
    x = step_size_features(attempts)
    assert x.shape == (6, 16 + 4)
    np.testing.assert_array_equal(x[:, :16], attempts.context[:, -1])
    np.testing.assert_allclose(x[:, 16:], np.abs(np.diff(attempts.actions, axis=1)).mean(1))
    assert np.all(step_size_features(attempts, np.ones((6, 5, 4)))[:, 16:] == 0)


def test_step_size_reads_a_jittering_plan_that_the_anchor_frame_does_not_show(attempt_factory):
    # failures plan the same ramp as successes plus step-to-step jitter; the anchor latents are noise
    rng = np.random.default_rng(1)
    n, k, a = 80, 10, 3
    labels = np.array([0, 1] * (n // 2))
    ramp = np.linspace(0, 1, k)[None, :, None].repeat(n, 0).repeat(a, 2)
    chunk = ramp + labels[:, None, None] * rng.normal(0, 0.2, (n, k, a))
    feats = attempt_factory(rng.normal(size=(n, 3, 8)), chunk, labels, np.arange(n))
    train, test = np.arange(n) < 40, np.arange(n) >= 40
    aucs = {}
    for name, build in (("current", current_latent_features), ("step_size", step_size_features)):
        x = build(feats)
        probe = FailureProbe().fit(x[train], labels[train])
        aucs[name] = roc_auc_score(labels[test], probe.predict_proba(x[test]))
    assert aucs["step_size"] > 0.95 and aucs["current"] < 0.75


def test_current_latent_ignores_replaced_actions(attempts):
    np.testing.assert_array_equal(
        current_latent_features(attempts, np.ones((6, 5, 4))), attempts.context[:, -1]
    )


def test_predicted_latent_follows_the_given_actions(attempts, world_model_factory):
    build = predicted_latent_features(world_model_factory())
    own, other = build(attempts), build(attempts, attempts.actions[::-1].copy())
    assert own.shape == (6, 16) and not np.allclose(own, other)


def test_features_from_another_world_model_are_refused(attempt_factory, world_model_factory):
    wm = world_model_factory()
    feats = attempt_factory(
        np.zeros((2, 3, 16)), np.zeros((2, 5, 4)), np.array([0, 1]), np.arange(2), "0" * 64
    )
    with pytest.raises(ValueError, match="re-extract the features"):
        predicted_latent_features(wm)(feats)
    check_same_world_model(feats, "0" * 64)  # its own world model is fine


def test_frozen_scorer_keeps_the_fitted_probe_and_tau():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=(40, 3)), np.arange(40) % 2
    probe = FailureProbe().fit(x, y)
    probe.tau = 0.37
    frozen = FrozenScorer(probe)
    before = probe.predict_proba(x)
    frozen.fit(rng.normal(size=(40, 3)), 1 - y)
    assert frozen.tau == 0.37
    np.testing.assert_array_equal(frozen.predict_proba(x), before)


def test_recorded_rows_scorer_fits_on_the_attempts_with_a_recorded_future_and_scores_every_one():
    rng = np.random.default_rng(1)
    x, y = rng.normal(size=(40, 5)), np.array([0, 1] * 20)
    x[y == 1, 0] += 2.0
    future = x.copy()
    future[[3, 8, 17], :] = np.nan  # their episodes end before t+K
    scorer = RecordedRowsScorer(FailureProbe()).fit(future, y)
    keep = ~np.isnan(future).any(axis=1)
    reference = FailureProbe().fit(x[keep], y[keep])
    np.testing.assert_allclose(scorer.predict_proba(x), reference.predict_proba(x))  # all 40 scored
    with pytest.raises(ValueError, match=r"NaN|nan|finite"):
        FailureProbe().fit(future, y)  # what the scorer spares the CV
