"""Fixtures for the world-model tests: tiny real LeRobot datasets and tiny configurations."""

from pathlib import Path

import pytest
from helpers.datasets import make_dataset


@pytest.fixture(scope="session")
def tiny_dataset_root(tmp_path_factory) -> Path:
    """Three cameras (32x40 px), 14-d action and state, 3 episodes of 24 frames (read-only: share it)."""
    root = tmp_path_factory.mktemp("datasets") / "tiny"
    make_dataset(root, n_episodes=3, n_frames=24, action_dim=14)
    return root


@pytest.fixture(scope="session")
def tiny_dataset(tiny_dataset_root):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset("local/contactguard_test", root=tiny_dataset_root)
