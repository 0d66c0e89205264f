"""Fixtures for guarded-policy tests: one tiny Piper-named dataset per session."""

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from guarded.builders import PIPER_NAMES, make_robot_dataset


@pytest.fixture(scope="session", autouse=True)
def _one_thread():
    """One intra-op thread: the tiny models run faster so on a shared 2-core machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def piper_dataset(tmp_path_factory):
    """2 episodes x 30 frames, Piper action names, one 32x40 camera 'top'."""
    return make_robot_dataset(tmp_path_factory.mktemp("piper") / "ds", PIPER_NAMES, {"top": (32, 40)})
