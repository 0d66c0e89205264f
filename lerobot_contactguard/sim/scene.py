"""The gym-aloha bimanual scene, stepped and rendered for the benchmark.

Reuses gym-aloha's MJCF scene and task (``AlohaEnv``: physics, joint-position control, gripper
normalisation); adds the two wrist cameras, shadows off, a configurable image size and an action repeat.
Stepping bypasses dm_control's ``Environment.step`` because that renders three 640x480 images per step, and
rendering keeps one dm_control ``Camera`` per view, where ``physics.render`` builds (and frees) a new one, its
scene buffers included, on every call; the pixels are the same.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from lerobot_contactguard.sim.constants import CAMERA_NAMES, SIM_FPS, TASKS

os.environ.setdefault("MUJOCO_GL", "egl")

CUBE_GEOM = "red_box"
TABLE_GEOM = "table"
RIGHT_FINGER_GEOMS = ("vx300s_right/10_left_gripper_finger", "vx300s_right/10_right_gripper_finger")
"""The two finger pads of the right (picking) arm."""
CUBE_REST_Z = 0.02
"""Height (m) of the cube centre resting on the table (the cube is 4 cm wide)."""


class CubeContacts(NamedTuple):
    """Contacts of the cube at one instant."""

    n_fingers: int
    """How many of the two right finger pads touch the cube (0..2)."""
    table: bool
    """Whether the cube touches the table."""


@dataclass
class SceneConfig:
    """How the scene is simulated and rendered.

    Attributes:
        task: gym-aloha task name, one of ``TASKS``. Default ``"transfer_cube"``.
        image_height: rendered image height in pixels. Default 96.
        image_width: rendered image width in pixels. Default 96.
        cameras: cameras to render, a subset of ``CAMERA_NAMES`` (top, left_wrist, right_wrist), in order.
        action_repeat: 50 Hz physics control steps per recorded frame; fps = 50 / action_repeat. Default 2
            (25 Hz).
        shadows: render shadows (about 3x slower on CPU). Default False.
        antialias: multisample anti-aliasing (offscreen samples 4 instead of 0; slower). Default False.
    """

    task: str = "transfer_cube"
    image_height: int = 96
    image_width: int = 96
    cameras: tuple[str, ...] = field(default_factory=lambda: CAMERA_NAMES)
    action_repeat: int = 2
    shadows: bool = False
    antialias: bool = False

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"Unknown task {self.task!r}; expected one of {list(TASKS)}.")
        self.cameras = tuple(self.cameras)
        unknown = [c for c in self.cameras if c not in CAMERA_NAMES]
        if unknown or not self.cameras:
            raise ValueError(
                f"Unknown camera name(s) {unknown or list(self.cameras)}; expected a non-empty subset of "
                f"{list(CAMERA_NAMES)}."
            )
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"Duplicate camera names in {list(self.cameras)}.")
        for name in ("image_height", "image_width"):
            value = getattr(self, name)
            if not 8 <= value <= 1024:
                raise ValueError(f"{name}={value} px is out of range; expected 8..1024.")
        if not 1 <= self.action_repeat <= SIM_FPS or SIM_FPS % self.action_repeat:
            raise ValueError(
                f"action_repeat={self.action_repeat} must divide the {SIM_FPS} Hz control rate "
                f"(1, 2, 5, 10, 25 or 50)."
            )

    @property
    def fps(self) -> int:
        """Recorded frame rate (Hz)."""
        return SIM_FPS // self.action_repeat


class AlohaScene:
    """One gym-aloha physics instance with our cameras; not thread-safe."""

    def __init__(self, config: SceneConfig):
        from gym_aloha.constants import DT
        from gym_aloha.env import AlohaEnv

        self.config = config
        self._env = AlohaEnv(task=config.task, obs_type="pixels_agent_pos")
        self.physics = self._env._env.physics
        self._task = self._env._env.task
        if not config.shadows:
            self.physics.model.light_castshadow[:] = 0
        self.physics.model.vis.quality.offsamples = 4 if config.antialias else 0
        self._substeps = round(DT / self.physics.model.opt.timestep) * config.action_repeat
        self._geom_ids = {
            name: self.physics.model.name2id(name, "geom")
            for name in (CUBE_GEOM, TABLE_GEOM, *RIGHT_FINGER_GEOMS)
        }
        self._cameras: dict = {}  # camera name -> dm_control Camera, made on its first render

    def reset(self, cube_position: np.ndarray) -> None:
        """Arms to gym-aloha's start pose, cube (upright) at ``cube_position`` (3,) in metres."""
        from gym_aloha.tasks.sim import BOX_POSE

        BOX_POSE[0] = np.concatenate([np.asarray(cube_position, dtype=float), [1.0, 0.0, 0.0, 0.0]])
        with self.physics.reset_context():
            self._task.initialize_episode(self.physics)

    def step(self, action: np.ndarray) -> None:
        """Apply one 14-d action (joint rad, normalised grippers) for ``action_repeat`` control steps."""
        action = np.asarray(action, dtype=float)
        if action.shape != (14,):
            raise ValueError(f"Expected a 14-d action, got shape {action.shape}.")
        self._task.before_step(action, self.physics)
        self.physics.step(self._substeps)

    def state(self) -> np.ndarray:
        """Measured 14-d state: joint angles (rad) and normalised gripper openings (1 open, 0 closed)."""
        return self._task.get_qpos(self.physics).astype(np.float32)

    def render(self, cameras: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
        """Camera name -> (H, W, 3) uint8 image, for ``cameras`` (None: every configured camera)."""
        # the camera returns a view of its pixel buffer, which its next render overwrites
        return {cam: self._camera(cam).render().copy() for cam in (cameras or self.config.cameras)}

    def _camera(self, name: str):
        """The dm_control ``Camera`` of view ``name`` at the configured size (the physics persists across
        resets, so one per scene)."""
        if name not in self._cameras:
            from dm_control.mujoco import Camera

            cfg = self.config
            self._cameras[name] = Camera(
                self.physics, height=cfg.image_height, width=cfg.image_width, camera_id=name
            )
        return self._cameras[name]

    def cube_position(self) -> np.ndarray:
        """(3,) cube centre in world coordinates (m)."""
        return self.physics.named.data.xpos["box"].copy()

    def contacts(self) -> CubeContacts:
        """The cube's active contacts with the right arm's finger pads and with the table."""
        ids = self._geom_ids
        cube, table = ids[CUBE_GEOM], ids[TABLE_GEOM]
        fingers = {ids[g] for g in RIGHT_FINGER_GEOMS}
        touched: set[int] = set()
        on_table = False
        data = self.physics.data
        for i in range(data.ncon):
            pair = {int(data.contact[i].geom1), int(data.contact[i].geom2)}
            if cube not in pair:
                continue
            other = (pair - {cube}).pop() if len(pair) == 2 else cube
            if other in fingers:
                touched.add(other)
            on_table |= other == table
        return CubeContacts(n_fingers=len(touched), table=on_table)
