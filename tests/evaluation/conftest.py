from functools import partial

import numpy as np
import pytest
from helpers.tiny_guard import tiny_world_model


def separable_latents(n: int, dim: int, shift: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """X (n, dim) Gaussian with failures (half, y = 1) shifted by `shift` along the first two dimensions."""
    rng = np.random.default_rng(seed)
    y = np.arange(n) % 2
    x = rng.normal(size=(n, dim))
    x[:, :2] += shift * y[:, None]
    return x, y


@pytest.fixture
def latent_splits():
    """Train / val / test feature arrays with a clear failure signal."""
    return {
        name: separable_latents(n, 8, 2.5, seed)
        for name, n, seed in (("train", 80, 0), ("val", 40, 1), ("test", 60, 2))
    }


@pytest.fixture
def make_latents():
    """The `separable_latents` factory, for tests that need their own sizes."""
    return separable_latents


def make_attempt_features(
    context: np.ndarray,
    actions: np.ndarray,
    labels: np.ndarray,
    episodes: np.ndarray,
    fingerprint: str | None = None,
):
    """A real AttemptFeatures over synthetic arrays: context (N, C, D), actions (N, K, A), labels, episodes (N,)."""
    from lerobot_contactguard.features import AttemptFeatures

    n = len(labels)
    zeros = np.zeros(n, dtype=np.int64)
    return AttemptFeatures(
        context=context.astype(np.float32),
        actions=actions.astype(np.float32),
        labels=np.asarray(labels, dtype=np.int64),
        episode_index=np.asarray(episodes, dtype=np.int64),
        attempt_index=zeros,
        closure_frame=zeros + 20,
        anchor_frame=zeros + 5,
        weak=np.zeros(n, dtype=bool),
        failure_kind=np.array(["miss" if y else "" for y in labels]),
        metadata={} if fingerprint is None else {"world_model_fingerprint": fingerprint},
    )


def deafen_to_actions(wm) -> None:
    """Zero the action embedder's output layer: every chunk then gives the same AdaLN modulation."""
    import torch

    with torch.no_grad():
        wm.action_embedder.mlp[2].weight.zero_()
        wm.action_embedder.mlp[2].bias.zero_()


@pytest.fixture
def attempt_factory():
    return make_attempt_features


@pytest.fixture
def world_model_factory():
    """A real, untrained tiny world model over one 32-px view and 4 unnamed actions (no stats), with AdaLN
    weights that give the actions a real effect; takes ``seed``, ``latent_dim`` ... (``tiny_world_model``)."""
    return partial(tiny_world_model, cameras=["observation.images.top"], action_names=4, stats=None)


@pytest.fixture
def deafen():
    """`deafen_to_actions`: makes a world model's rollout ignore its actions."""
    return deafen_to_actions
