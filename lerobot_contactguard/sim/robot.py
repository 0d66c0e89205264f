"""The simulated scene as a lerobot ``Robot``, so closed loops run as on a real arm.

Observation: ``<joint>.pos`` floats (the 14 names of ``JOINT_NAMES``) and one (H, W, 3) uint8 image per
camera; action: the same 14 floats. Each ``send_action`` advances the simulation by one frame
(``action_repeat`` control steps); ``episode_outcome`` judges the grasp from the simulator.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from lerobot.cameras.camera import Camera
from lerobot.cameras.configs import CameraConfig
from lerobot.robots.robot import Robot

from lerobot_contactguard.robots.aloha_sim import JOINT_NAMES
from lerobot_contactguard.sim.config_robot import ContactGuardAlohaSimConfig
from lerobot_contactguard.sim.outcome import GraspMonitor, Outcome


class SimCamera(Camera):
    """One MuJoCo camera of a connected ``ContactGuardAlohaSim``; reads render the current scene."""

    def __init__(self, robot: ContactGuardAlohaSim, name: str):
        scene = robot.config.scene
        super().__init__(CameraConfig(fps=scene.fps, width=scene.image_width, height=scene.image_height))
        self._robot, self.name = robot, name

    @property
    def is_connected(self) -> bool:
        return self._robot.is_connected

    @staticmethod
    def find_cameras() -> list[dict[str, Any]]:
        return []

    def connect(self, warmup: bool = True) -> None:
        """Connected with its robot; nothing to do."""

    def read(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB image of the current simulation state."""
        if not self.is_connected:
            raise ConnectionError(f"Camera {self.name!r}: its robot is not connected.")
        return self._robot.scene.render((self.name,))[self.name]

    def async_read(self, timeout_ms: float = 200) -> np.ndarray:
        return self.read()

    def disconnect(self) -> None:
        """Disconnected with its robot; nothing to do."""


class ContactGuardAlohaSim(Robot):
    """gym-aloha's bimanual ViperX scene behind lerobot's Robot interface."""

    config_class = ContactGuardAlohaSimConfig
    name = "contactguard_aloha_sim"

    def __init__(self, config: ContactGuardAlohaSimConfig):
        super().__init__(config)
        self.config = config
        self.scene = None
        self.cameras = {cam: SimCamera(self, cam) for cam in config.scene.cameras}
        self.monitor = GraspMonitor(config.outcome, config.scene.fps)

    @property
    def observation_features(self) -> dict:
        scene = self.config.scene
        images = {cam: (scene.image_height, scene.image_width, 3) for cam in scene.cameras}
        return {**dict.fromkeys(JOINT_NAMES, float), **images}

    @property
    def action_features(self) -> dict:
        return dict.fromkeys(JOINT_NAMES, float)

    @property
    def is_connected(self) -> bool:
        return self.scene is not None

    @property
    def is_calibrated(self) -> bool:
        return True

    def connect(self, calibrate: bool = True) -> None:
        """Build the simulation and start the first episode (cube placed from ``config.seed``)."""
        from lerobot_contactguard.sim.scene import AlohaScene

        if self.is_connected:
            raise RuntimeError(f"{self} is already connected.")
        self.scene = AlohaScene(self.config.scene)
        self.reset_episode(self.config.seed)

    def calibrate(self) -> None:
        """Simulated joints need no calibration."""

    def configure(self) -> None:
        """Nothing to configure."""

    def _require_connection(self) -> None:
        if not self.is_connected:
            raise ConnectionError(f"{self} is not connected; call connect() first.")

    def reset_episode(self, seed: int) -> np.ndarray:
        """Arms to the start pose, the cube at gym-aloha's pose for ``seed``; returns the cube centre (3,)."""
        from lerobot_contactguard.sim.episode import sample_cube_position

        self._require_connection()
        cube = sample_cube_position(seed)
        self.scene.reset(cube)
        self.monitor.start(self.scene.cube_position())
        return cube

    def cube_position(self) -> np.ndarray:
        """(3,) current cube centre (m), the scripted policy's privileged input."""
        self._require_connection()
        return self.scene.cube_position()

    def get_observation(self) -> dict[str, Any]:
        self._require_connection()
        state = self.scene.state()
        obs: dict[str, Any] = {name: float(v) for name, v in zip(JOINT_NAMES, state, strict=True)}
        obs.update({cam: camera.read() for cam, camera in self.cameras.items()})
        return obs

    def send_action(self, action: dict[str, Any]) -> dict[str, Any]:
        """Apply one 14-value action for one frame; returns the action as sent."""
        self._require_connection()
        missing = [name for name in JOINT_NAMES if name not in action]
        if missing:
            raise KeyError(f"Action lacks {missing}; expected the 14 keys {list(JOINT_NAMES)}.")
        vector = np.array([float(action[name]) for name in JOINT_NAMES])  # (14,)
        self.scene.step(vector)
        self.monitor.update(vector, self.scene.cube_position(), self.scene.contacts().n_fingers)
        return {name: float(v) for name, v in zip(JOINT_NAMES, vector, strict=True)}

    def episode_outcome(self) -> Outcome | None:
        """The grasp outcome of this episode, judged from the simulator; None until the gripper command
        crossed the closure threshold and the hold window after it has elapsed."""
        self._require_connection()
        return self.monitor.outcome()

    def disconnect(self) -> None:
        """Release the simulation; a later ``connect`` starts afresh."""
        self._require_connection()
        self.scene = None
