"""Fixtures for attempt tests: scripted-grasp datasets (Piper- and SO-101-named) and the real Piper recording
(skipped if absent)."""

import pytest
from attempts.grasp_data import SO101_HELD, make_grasp_dataset, make_so101_dataset, piper_root_or_skip
from lerobot.datasets.lerobot_dataset import LeRobotDataset

# k_pre=15, C=3, K=30. Episode 0: a failure then a success; 1: starts closed; 2: first closure too early;
# 3: closure too late for K actions.
GRASP_EPISODES = [
    {"n_frames": 80, "closures": [(30, False), (60, True)]},
    {"n_frames": 60, "closures": [(20, True)], "start_closed": True},
    {"n_frames": 70, "closures": [(10, True), (50, False)]},
    {"n_frames": 60, "closures": [(55, True)]},
]


@pytest.fixture(scope="session")
def grasp_dataset(tmp_path_factory) -> LeRobotDataset:
    return make_grasp_dataset(tmp_path_factory.mktemp("grasps") / "ds", GRASP_EPISODES)


@pytest.fixture(scope="session")
def piper_dataset() -> LeRobotDataset:
    return LeRobotDataset("local/piper_pick_pen", root=piper_root_or_skip())


@pytest.fixture(scope="session")
def so101_dataset(tmp_path_factory) -> LeRobotDataset:
    return make_so101_dataset(tmp_path_factory.mktemp("so101") / "ds", SO101_HELD)
