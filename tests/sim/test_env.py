"""``--env.type=contactguard_aloha`` through lerobot's own env factory and observation preprocessing."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from helpers.sim import TINY_PX
from lerobot.envs.configs import EnvConfig
from lerobot.envs.factory import make_env, make_env_config
from lerobot.envs.utils import preprocess_observation

from lerobot_contactguard.sim.env import ContactGuardAlohaEnvConfig
from lerobot_contactguard.sim.scene import SceneConfig


@pytest.mark.slow
def test_make_env_builds_three_camera_env_and_steps():
    cfg = make_env_config(
        "contactguard_aloha", scene=SceneConfig(image_height=TINY_PX, image_width=TINY_PX), episode_length=5
    )
    assert isinstance(cfg, ContactGuardAlohaEnvConfig)
    envs = make_env(cfg, n_envs=1)
    vec = envs["contactguard_aloha"][0]
    obs, info = vec.reset(seed=0)
    batch = preprocess_observation(obs)
    for cam in ("top", "left_wrist", "right_wrist"):
        assert batch[f"observation.images.{cam}"].shape == (1, 3, TINY_PX, TINY_PX)
        assert cfg.features_map[f"pixels/{cam}"] == f"observation.images.{cam}"
    assert batch["observation.state"].shape == (1, 14)
    action = obs["agent_pos"].copy()
    action[0, 7] += 0.2  # right waist
    for _ in range(2):
        obs, reward, terminated, truncated, info = vec.step(action.astype(np.float32))
    assert obs["agent_pos"][0, 7] > batch["observation.state"][0, 7].item() + 0.05
    assert not info["is_success"][0] and not terminated[0] and not truncated[0] and reward[0] == 0.0
    vec.close()


@pytest.mark.slow
def test_an_env_that_does_not_render_gives_black_images_and_the_same_physics():
    scene = SceneConfig(image_height=TINY_PX, image_width=TINY_PX)
    last = {}
    for render in (True, False):
        cfg = make_env_config("contactguard_aloha", scene=scene, episode_length=5, render_cameras=render)
        vec = make_env(cfg, n_envs=1)["contactguard_aloha"][0]
        obs, _ = vec.reset(seed=3)
        action = obs["agent_pos"].copy()
        action[0, 7] += 0.2  # right waist
        for _ in range(3):
            obs, *_ = vec.step(action.astype(np.float32))
        last[render] = obs
        vec.close()
    for key in ("agent_pos", "environment_state"):
        assert np.array_equal(last[True][key], last[False][key]), key
    assert all(last[True]["pixels"][cam].any() for cam in scene.cameras)
    assert not any(last[False]["pixels"][cam].any() for cam in scene.cameras)
    assert last[False]["pixels"]["top"].shape == (1, TINY_PX, TINY_PX, 3)


def test_env_config_is_registered_and_validated():
    assert EnvConfig.get_choice_class("contactguard_aloha") is ContactGuardAlohaEnvConfig
    with pytest.raises(ValueError, match=r"fps=30 does not match.*--env\.fps=25"):
        ContactGuardAlohaEnvConfig(fps=30)
    with pytest.raises(ValueError, match="Unknown camera"):
        ContactGuardAlohaEnvConfig(scene=SceneConfig(cameras=("wrist",)))


@pytest.mark.slow
def test_registration_modules_do_not_import_mujoco():
    code = (
        "import sys, lerobot_contactguard.sim.env, lerobot_contactguard.sim.config_robot;"
        "bad = [m for m in ('mujoco', 'dm_control', 'gym_aloha') if m in sys.modules];"
        "sys.exit(f'imported {bad}' if bad else 0)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
