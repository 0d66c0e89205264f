"""Fixtures for the world-model tests: tiny real LeRobot datasets and tiny configurations."""

import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
# `tests` is shadowed by draccus' own top-level `tests` package: import the helpers by folder.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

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
