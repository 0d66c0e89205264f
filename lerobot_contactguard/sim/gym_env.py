"""Gymnasium env of the benchmark scene: three cameras, the episode's task specification, and a
simulator-judged ``is_success``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot_contactguard.robots.aloha_sim import JOINT_NAMES
from lerobot_contactguard.sim.env import ENV_STATE_NAMES, EPISODE_SEED_RANGE
from lerobot_contactguard.sim.episode import sample_cube_position
from lerobot_contactguard.sim.outcome import GraspMonitor, OutcomeConfig
from lerobot_contactguard.sim.scene import AlohaScene, SceneConfig


class ContactGuardAlohaGymEnv(gym.Env):
    """Observation ``{"pixels": {camera: (H, W, 3) uint8}, "agent_pos": (14,), "environment_state": (19,)}``;
    action (14,).

    ``environment_state`` is the episode's task specification and clock (``ENV_STATE_NAMES``): the cube's
    resting centre (m), the episode seed (an integer below 2**24, exact in float32), the frame index and
    the 14-d action applied last (the start pose at frame 0).
    The scripted pick policy (``contactguard_scripted``) plans from it; the guard reads only the cameras.

    The grasp is judged ``judge_after_s`` after the first gripper closure, as the benchmark's datasets judge
    it once the planned grasp is over: the episode then terminates with ``info["is_success"]`` (held) and
    ``info["failure_kind"]``. An episode without a closure runs until truncation. With ``outcome_log``
    every finished episode appends one JSON line (seed, episode seed, frames, closure frame, outcome).
    With ``render_cameras`` false every camera's image is black and nothing is rendered (``render()`` still
    renders, for lerobot-eval's videos).
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"]}

    def __init__(
        self,
        scene: SceneConfig,
        outcome: OutcomeConfig,
        episode_length: int,
        judge_after_s: float,
        outcome_log: str | None = None,
        render_cameras: bool = True,
    ):
        super().__init__()
        self.render_mode = "rgb_array"
        self.scene = AlohaScene(scene)
        self.monitor = GraspMonitor(outcome, scene.fps)
        self.episode_length = episode_length
        self.judge_after = max(self.monitor.hold_frames, round(judge_after_s * scene.fps))  # frames
        self.outcome_log = Path(outcome_log) if outcome_log else None
        self._max_episode_steps = episode_length  # what gym's TimeLimit sets and lerobot-eval reads
        self.metadata = {**self.metadata, "render_fps": scene.fps}
        shape = (scene.image_height, scene.image_width, 3)
        self._blank = None if render_cameras else {cam: np.zeros(shape, np.uint8) for cam in scene.cameras}
        self.observation_space = spaces.Dict(
            {
                "pixels": spaces.Dict(
                    {cam: spaces.Box(0, 255, shape=shape, dtype=np.uint8) for cam in scene.cameras}
                ),
                "agent_pos": spaces.Box(-np.pi, np.pi, shape=(len(JOINT_NAMES),), dtype=np.float64),
                "environment_state": spaces.Box(
                    -np.inf, np.inf, shape=(len(ENV_STATE_NAMES),), dtype=np.float64
                ),
            }
        )
        self.action_space = spaces.Box(-np.pi, np.pi, shape=(len(JOINT_NAMES),), dtype=np.float32)
        self._frame = 0
        self._seed: int | None = None
        self._episode_seed = 0
        self._cube = np.zeros(3)
        self._applied = np.zeros(len(JOINT_NAMES))  # (14,) the last applied action
        self._done = True

    def _observation(self) -> dict:
        env_state = np.array([*self._cube, self._episode_seed, self._frame, *self._applied])  # (19,)
        return {
            "pixels": self.scene.render() if self._blank is None else self._blank,
            "agent_pos": self.scene.state().astype(np.float64),
            "environment_state": env_state,
        }

    def reset(self, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._seed = seed
        self._episode_seed = int(self.np_random.integers(EPISODE_SEED_RANGE))
        self._cube = sample_cube_position(self._episode_seed)
        self.scene.reset(self._cube)
        self._applied = self.scene.state().astype(np.float64)
        self.monitor.start(self.scene.cube_position())
        self._frame, self._done = 0, False
        info = {"is_success": False, "cube_position": self._cube, "episode_seed": self._episode_seed}
        return self._observation(), info

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=float).reshape(-1)
        self.scene.step(action)
        self._applied = action.copy()
        self.monitor.update(action, self.scene.cube_position(), self.scene.contacts().n_fingers)
        self._frame += 1
        closure = self.monitor.closure_frame
        judged = closure is not None and self._frame >= closure + self.judge_after
        outcome = self.monitor.outcome() if judged else None
        success = bool(outcome is not None and outcome.success)
        kind = None if outcome is None else outcome.failure_kind
        truncated = not judged and self._frame >= self.episode_length
        if (judged or truncated) and not self._done:
            self._done = True
            self._log_episode(success, kind, judged)
        info = {"is_success": success, "failure_kind": kind}
        return self._observation(), float(success), judged, truncated, info

    def _log_episode(self, success: bool, failure_kind: str | None, judged: bool) -> None:
        if self.outcome_log is None:
            return
        closure = self.monitor.closure_frame
        record = {
            "seed": self._seed,
            "episode_seed": self._episode_seed,
            "frames": self._frame,
            "closure_frame": closure,
            "judged": judged,
            "success": success,
            "failure_kind": failure_kind,
        }
        self.outcome_log.parent.mkdir(parents=True, exist_ok=True)
        with self.outcome_log.open("a") as f:
            f.write(json.dumps(record) + "\n")

    def render(self) -> np.ndarray:
        """(H, W, 3) uint8 image of the first configured camera."""
        first = self.scene.config.cameras[0]
        return self.scene.render((first,))[first]
