import numpy as np
import pytest
import torch

from lerobot_contactguard.evaluation.ablations import (
    AblationConfig,
    failed_chunk_swap,
    mean_actions,
    shuffle_across_episodes,
    zero_actions,
)
from lerobot_contactguard.evaluation.baselines import BaselineConfig
from lerobot_contactguard.evaluation.cross_validation import CVConfig
from lerobot_contactguard.evaluation.evaluate import EvaluationConfig, evaluate_guard
from lerobot_contactguard.evaluation.held_out import Splits
from lerobot_contactguard.probe import FailureProbe

SIZES = {"train": 160, "val": 80, "test": 120}
K, A, C, D = 5, 4, 3, 16


def _split(world_model, attempt_factory, n, seed, signal):
    """Attempts labelled by a direction of the recorded rollout's z_hat_{t+K}; with signal "action" every
    attempt shares (almost) one context, so the label can only come from its chunk."""
    rng = np.random.default_rng(seed)
    actions = rng.normal(size=(n, K, A))
    if signal == "context":
        context = rng.normal(size=(n, C, D))
    else:
        context = np.broadcast_to(rng.normal(size=(1, C, D)), (n, C, D)) + 0.01 * rng.normal(size=(n, C, D))
    with torch.no_grad():
        z = world_model.rollout(
            torch.tensor(context, dtype=torch.float32), torch.tensor(actions, dtype=torch.float32)
        )
    score = z[:, -1].numpy() @ np.random.default_rng(99).normal(size=D)
    labels = (score > np.median(score)).astype(int)
    return attempt_factory(context, actions, labels, np.arange(n) // 2, world_model.fingerprint())


def _evaluate(world_model, attempt_factory, signal, refit=False):
    splits = Splits(
        **{s: _split(world_model, attempt_factory, n, i, signal) for i, (s, n) in enumerate(SIZES.items())}
    )
    probe = FailureProbe()
    probe.fit(splits.train.predicted_latent(world_model), splits.train.labels)
    probe.choose_threshold(splits.val.predicted_latent(world_model), splits.val.labels)
    cfg = EvaluationConfig(
        baselines=BaselineConfig(direct_linear=False, direct_mlp=False, rnd=False),
        ablations=AblationConfig(refit_probe=refit),
        cv=CVConfig(enabled=False),
    )
    return evaluate_guard(world_model, probe, splits, cfg, variants=[])


@pytest.mark.parametrize("refit", [False, True])
def test_a_world_model_deaf_to_actions_keeps_its_auc_under_every_corruption(
    world_model_factory, attempt_factory, deafen, refit
):
    wm = world_model_factory()
    deafen(wm)
    res = _evaluate(wm, attempt_factory, "context", refit=refit)
    full = res.find("ContactGuard").metrics.auc
    assert full > 0.9  # the label lives in the context, which the rollout carries
    for variant in ("shuffled", "zero", "mean"):
        assert res.ablations[variant].metrics.auc == pytest.approx(full, abs=1e-12)
    assert res.swap["ContactGuard"].mean_delta == pytest.approx(0.0, abs=1e-6)


def test_shuffled_chunks_collapse_a_signal_that_lives_in_the_actions(world_model_factory, attempt_factory):
    res = _evaluate(world_model_factory(), attempt_factory, "action")
    full = res.find("ContactGuard").metrics.auc
    assert full > 0.9
    assert res.ablations["shuffled"].metrics.auc < full - 0.25
    assert abs(res.find("Current latent").metrics.auc - 0.5) < 0.2
    # Same observation, a failed attempt's chunk: the guard's P(fail) rises, the current-latent probe cannot move.
    assert res.swap["ContactGuard"].mean_delta > 0.1
    assert res.swap["Current latent"].mean_delta == 0.0
    assert res.ablation_aucs().keys() == {"Full", "Current", "Shuffled", "Zero", "Mean"}


def test_shuffle_gives_every_attempt_a_chunk_from_another_episode():
    episodes = np.array([0, 0, 0, 1, 1, 2, 3, 3, 4, 5])
    perm = shuffle_across_episodes(episodes, np.random.default_rng(0))
    assert sorted(perm) == list(range(10))
    assert np.all(episodes[perm] != episodes)
    other = shuffle_across_episodes(episodes, np.random.default_rng(1))
    assert not np.array_equal(perm, other)


def test_shuffle_is_impossible_when_one_episode_holds_most_attempts():
    with pytest.raises(ValueError, match="at most half"):
        shuffle_across_episodes(np.array([0, 0, 0, 1]), np.random.default_rng(0))


def test_swap_gives_successes_failed_chunks_from_other_episodes(attempt_factory):
    labels = np.array([0, 1, 0, 1, 0, 1])
    actions = np.arange(6, dtype=float)[:, None, None] * np.ones((6, 2, 3))  # chunk i is filled with i
    feats = attempt_factory(np.zeros((6, 3, 4)), actions, labels, np.array([0, 0, 1, 1, 2, 2]))
    successes, swapped = failed_chunk_swap(feats, np.random.default_rng(0))
    np.testing.assert_array_equal(successes, [0, 2, 4])
    donors = swapped[successes, 0, 0].astype(int)
    assert np.all(labels[donors] == 1) and np.all(
        feats.episode_index[donors] != feats.episode_index[successes]
    )
    np.testing.assert_array_equal(swapped[labels == 1], actions[labels == 1])


def test_zero_and_mean_chunks(attempt_factory):
    actions = np.random.default_rng(0).normal(size=(4, 3, 2))
    feats = attempt_factory(np.zeros((4, 3, 5)), actions, np.array([0, 1, 0, 1]), np.arange(4))
    zero = zero_actions(feats, np.array([-1.5, 2.0]))
    assert zero.shape == (4, 3, 2) and np.all(zero == np.array([-1.5, 2.0], dtype=np.float32))
    mean = mean_actions(feats)
    np.testing.assert_allclose(mean[2, 1], actions.mean(axis=(0, 1)), rtol=1e-6)


def test_unknown_variant_is_named():
    with pytest.raises(ValueError, match="reversed"):
        AblationConfig(variants=["shuffled", "reversed"])
