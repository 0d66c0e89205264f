"""Build a ``contactguard_wm`` the way lerobot-train does (make_policy + processors + delta timestamps).

For the world model's own training / config tests (sizes of their choosing, e.g. ``TINY_POLICY``, not in eval
mode, with the dataset and preprocessor to train on). Every other test builds its tiny world model with
``helpers.tiny_guard.tiny_world_model``."""

from pathlib import Path
from typing import Any

import torch
from lerobot.datasets.factory import resolve_delta_timestamps
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy, make_pre_post_processors

from lerobot_contactguard.world_model import ContactGuardWMConfig, ContactGuardWMPolicy

# A ViT small enough for CPU tests: 32 px images, 8 px patches, one block.
TINY_POLICY = {
    "image_size": 32,
    "encoder_kwargs": {"depth": 1, "patch_size": 8},
    "depth": 2,
    "sigreg_directions": 64,
}


def build_world_model(
    root: str | Path, repo_id: str = "local/contactguard_test", **config: Any
) -> tuple[ContactGuardWMPolicy, Any, LeRobotDataset]:
    """(policy, preprocessor, dataset with the policy's delta timestamps) for the dataset at ``root``."""
    meta = LeRobotDatasetMetadata(repo_id, root=root)
    cfg = ContactGuardWMConfig(device="cpu", push_to_hub=False, **config)
    policy = make_policy(cfg, ds_meta=meta)
    preprocessor, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    dataset = LeRobotDataset(repo_id, root=root, delta_timestamps=resolve_delta_timestamps(cfg, meta))
    return policy, preprocessor, dataset


def batch_of(dataset: LeRobotDataset, preprocessor: Any, indices: list[int]) -> dict[str, Any]:
    """Collate ``dataset[indices]`` and run the preprocessor, as lerobot-train does."""
    samples = [dataset[i] for i in indices]
    batch = torch.utils.data.default_collate(samples)
    return preprocessor(batch)
