"""The second training stage's windows over cached latents (the command: ``tests/test_train_predictor.py``)."""

import pytest
import torch

from lerobot_contactguard.world_model.latent_training import (
    EpisodeLatents,
    PredictorTrainingConfig,
    WindowSampler,
)

SMALL = PredictorTrainingConfig(
    horizon=5, steps=120, batch_size=32, eval_every=40, val_fraction=0.25, lr=1e-3
)


def _cache(lengths: list[int]) -> EpisodeLatents:
    """Latent of row r is (r, r, ...), its action (100 + r): every gathered row can be read back."""
    n = sum(lengths)
    rows = torch.arange(n, dtype=torch.float32)[:, None]
    episode = torch.repeat_interleave(torch.arange(len(lengths)), torch.tensor(lengths))
    return EpisodeLatents(rows.expand(n, 4).clone(), (100 + rows).expand(n, 2).clone(), episode)


def test_windows_follow_the_world_models_time_indexing():
    sampler = WindowSampler(_cache([6, 4]), n_context=2, horizon=3)
    # rows 0-5 are episode 0, 6-9 episode 1; a start needs 1 frame before it and 1 target after it
    assert sampler.starts.tolist() == [1, 2, 3, 4, 7, 8]
    ctx, actions, targets, mask = sampler.windows(torch.tensor([3, 8]))
    assert ctx[:, :, 0].tolist() == [[2, 3], [7, 8]]
    assert targets[:, :, 0].tolist() == [[4, 5, 5], [9, 9, 9]]  # past the episode end: its last frame...
    assert mask.tolist() == [[True, True, False], [True, False, False]]  # ...masked out
    assert actions[:, :, 0].tolist() == [[103, 104, 105], [108, 109, 109]]  # action s+i drives s+i -> s+i+1
    assert WindowSampler(_cache([6, 4]), 2, 3, stride=2).starts.tolist() == [1, 3, 7]


def test_a_cache_must_keep_episodes_contiguous():
    cache = _cache([3, 3])
    with pytest.raises(ValueError, match="sorted"):
        EpisodeLatents(cache.latents, cache.actions, cache.episode.flip(0))
    with pytest.raises(ValueError, match="shorter than n_context"):
        WindowSampler(_cache([2, 2]), n_context=3, horizon=2)
