"""The sim as a lerobot Robot: built by lerobot's factory, observed, driven, and asked for the outcome."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers.sim import TINY_PX
from lerobot.robots.utils import make_robot_from_config
from lerobot.utils.feature_utils import hw_to_dataset_features

from lerobot_contactguard.robots.aloha_sim import JOINT_NAMES
from lerobot_contactguard.sim.config_robot import ContactGuardAlohaSimConfig
from lerobot_contactguard.sim.generate import dataset_features
from lerobot_contactguard.sim.perturbations import get_perturbation
from lerobot_contactguard.sim.scene import SceneConfig
from lerobot_contactguard.sim.scripted_policy import ScriptedPickPolicy


def _robot(tmp_path: Path, seed: int = 2):
    scene = SceneConfig(image_height=TINY_PX, image_width=TINY_PX)
    config = ContactGuardAlohaSimConfig(scene=scene, seed=seed, calibration_dir=tmp_path / "calibration")
    return make_robot_from_config(config)


def _as_action(vector: np.ndarray) -> dict[str, float]:
    return {name: float(v) for name, v in zip(JOINT_NAMES, vector, strict=True)}


@pytest.mark.slow
def test_robot_observes_moves_and_reports_the_outcome(tmp_path: Path):
    robot = _robot(tmp_path)
    assert type(robot).__name__ == "ContactGuardAlohaSim" and robot.name == "contactguard_aloha_sim"
    with pytest.raises(ConnectionError, match="not connected"):
        robot.get_observation()
    robot.connect()
    obs = robot.get_observation()
    assert set(obs) == set(robot.observation_features)
    for cam in ("top", "left_wrist", "right_wrist"):
        assert obs[cam].shape == (TINY_PX, TINY_PX, 3) and obs[cam].dtype == np.uint8
        assert robot.cameras[cam].read().shape == (TINY_PX, TINY_PX, 3)
    state = np.array([obs[name] for name in JOINT_NAMES])

    target = state.copy()
    target[7] += 0.3  # right_waist.pos
    for _ in range(10):
        sent = robot.send_action(_as_action(target))
    assert sent["right_waist.pos"] == pytest.approx(target[7])
    assert robot.get_observation()["right_waist.pos"] - state[7] > 0.2
    assert robot.episode_outcome() is None  # no closure yet
    with pytest.raises(KeyError, match=r"right_gripper\.pos"):
        robot.send_action({k: v for k, v in _as_action(target).items() if k != "right_gripper.pos"})

    # closed loop through the Robot interface: the scripted policy grasps, the outcome query says held
    cube = robot.reset_episode(seed=2)
    policy = ScriptedPickPolicy(robot.scene.physics, robot.config.scene.fps)
    state = np.array([robot.get_observation()[n] for n in JOINT_NAMES])
    policy.reset(state, cube, get_perturbation("none"), seed=0)
    for tick in range(policy.n_frames):
        if tick % 25 == 0:
            chunk = policy.plan_chunk(state, tick)
        robot.send_action(_as_action(chunk[tick % 25]))
        state = np.array([robot.get_observation()[n] for n in JOINT_NAMES])
    outcome = robot.episode_outcome()
    assert outcome is not None and outcome.success and outcome.failure_kind is None
    robot.disconnect()
    assert not robot.is_connected


def test_robot_features_match_the_generated_dataset_schema(tmp_path: Path):
    robot = _robot(tmp_path)
    from_robot = {
        **hw_to_dataset_features(robot.observation_features, "observation", use_video=False),
        **hw_to_dataset_features(robot.action_features, "action", use_video=False),
    }
    generated = dataset_features(robot.config.scene, video=False)
    for key in ("observation.state", "action", "observation.images.top", "observation.images.right_wrist"):
        assert from_robot[key]["dtype"] == generated[key]["dtype"]
        assert tuple(from_robot[key]["shape"]) == tuple(generated[key]["shape"])
        assert from_robot[key]["names"] == generated[key]["names"]


def test_robot_config_rejects_bad_seed():
    with pytest.raises(ValueError, match="seed=-1"):
        ContactGuardAlohaSimConfig(seed=-1)
