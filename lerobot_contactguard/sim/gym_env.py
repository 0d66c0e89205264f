"""Gymnasium env of the benchmark scene with three cameras and a simulator-judged ``is_success``."""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot_contactguard.sim.constants import JOINT_NAMES
from lerobot_contactguard.sim.episode import sample_cube_position
from lerobot_contactguard.sim.outcome import GraspMonitor, OutcomeConfig
from lerobot_contactguard.sim.scene import AlohaScene, SceneConfig


class ContactGuardAlohaGymEnv(gym.Env):
    """Observation ``{"pixels": {camera: (H, W, 3) uint8}, "agent_pos": (14,)}``; action (14,).

    ``info["is_success"]`` turns True once the cube has been held for the outcome's hold window after
    the gripper command closed; the episode then terminates (as gym-aloha's does on success).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"]}

    def __init__(self, scene: SceneConfig, outcome: OutcomeConfig, episode_length: int):
        super().__init__()
        self.render_mode = "rgb_array"
        self.scene = AlohaScene(scene)
        self.monitor = GraspMonitor(outcome, scene.fps)
        self.episode_length = episode_length
        self._max_episode_steps = episode_length  # what gym's TimeLimit sets and lerobot-eval reads
        self.metadata = {**self.metadata, "render_fps": scene.fps}
        shape = (scene.image_height, scene.image_width, 3)
        self.observation_space = spaces.Dict(
            {
                "pixels": spaces.Dict(
                    {cam: spaces.Box(0, 255, shape=shape, dtype=np.uint8) for cam in scene.cameras}
                ),
                "agent_pos": spaces.Box(-np.pi, np.pi, shape=(len(JOINT_NAMES),), dtype=np.float64),
            }
        )
        self.action_space = spaces.Box(-np.pi, np.pi, shape=(len(JOINT_NAMES),), dtype=np.float32)
        self._frame = 0

    def _observation(self) -> dict:
        return {"pixels": self.scene.render(), "agent_pos": self.scene.state().astype(np.float64)}

    def reset(self, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        cube = sample_cube_position(int(self.np_random.integers(2**32)))
        self.scene.reset(cube)
        self.monitor.start(self.scene.cube_position())
        self._frame = 0
        return self._observation(), {"is_success": False, "cube_position": cube}

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=float).reshape(-1)
        self.scene.step(action)
        self.monitor.update(action, self.scene.cube_position(), self.scene.contacts().n_fingers)
        self._frame += 1
        outcome = self.monitor.outcome()
        success = bool(outcome is not None and outcome.success)
        info = {"is_success": success, "failure_kind": None if outcome is None else outcome.failure_kind}
        truncated = self._frame >= self.episode_length
        return self._observation(), float(success), success, truncated, info

    def render(self) -> np.ndarray:
        """(H, W, 3) uint8 image of the first configured camera."""
        return self.scene.render()[self.scene.config.cameras[0]]
