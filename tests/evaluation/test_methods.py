import numpy as np
import pytest

from lerobot_contactguard.evaluation.methods import (
    FrozenScorer,
    check_same_world_model,
    current_latent_features,
    direct_features,
    predicted_latent_features,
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
    assert frozen.choose_threshold(x, 1 - y) == 0.37
    np.testing.assert_array_equal(frozen.predict_proba(x), before)
