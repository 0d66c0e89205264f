"""Fixtures for guarded-policy tests: one tiny Piper-named dataset per session."""

import pytest
from guarded.builders import PIPER_NAMES, make_robot_dataset


@pytest.fixture(scope="module", autouse=True)
def _one_thread(one_torch_thread):
    """Every guarded-policy test on one intra-op thread (the root conftest's fixture)."""


@pytest.fixture(scope="session")
def piper_dataset(tmp_path_factory):
    """2 episodes x 30 frames, Piper action names, one 32x40 camera 'top'."""
    return make_robot_dataset(tmp_path_factory.mktemp("piper") / "ds", PIPER_NAMES, {"top": (32, 40)})
