"""Fixtures for robot tests: the tiny Piper-named dataset of the guarded-policy tests."""

import pytest
from guarded.builders import PIPER_NAMES, make_robot_dataset


@pytest.fixture(scope="session")
def piper_dataset(tmp_path_factory):
    """2 episodes x 30 frames, Piper action names, one 32x40 camera 'top'."""
    return make_robot_dataset(tmp_path_factory.mktemp("piper") / "ds", PIPER_NAMES, {"top": (32, 40)})
