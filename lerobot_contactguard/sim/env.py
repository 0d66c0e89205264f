"""Light config module: registers env type ``contactguard_aloha`` for ``lerobot-eval`` without MuJoCo.

``lerobot-eval --env.type=contactguard_aloha`` builds ``ContactGuardAlohaGymEnv`` (sim/gym_env.py):
observations ``{"pixels": {top, left_wrist, right_wrist}, "agent_pos"}`` mapped by lerobot to
``observation.images.*`` / ``observation.state``, and ``info["is_success"]`` from our grasp outcome.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from lerobot_contactguard.sim.constants import JOINT_NAMES
from lerobot_contactguard.sim.outcome import OutcomeConfig
from lerobot_contactguard.sim.scene import SceneConfig


def _make_env(cfg: ContactGuardAlohaEnvConfig) -> gym.Env:
    from lerobot_contactguard.sim.gym_env import ContactGuardAlohaGymEnv

    return ContactGuardAlohaGymEnv(cfg.scene, cfg.outcome, cfg.episode_length)


@EnvConfig.register_subclass("contactguard_aloha")
@dataclass
class ContactGuardAlohaEnvConfig(EnvConfig):
    """The benchmark scene as a lerobot eval env.

    Attributes:
        task: gym-aloha task name; must equal ``scene.task``. Default "transfer_cube".
        fps: frame rate (Hz); must equal 50 / ``scene.action_repeat``. Default 25.
        episode_length: frames before truncation. Default 100 (4 s at 25 Hz).
        scene: scene, cameras and image size (px).
        outcome: how ``info["is_success"]`` judges a grasp (held for ``outcome.hold_s`` after closure).
    """

    task: str | None = "transfer_cube"
    fps: int = 25
    episode_length: int = 100
    scene: SceneConfig = field(default_factory=SceneConfig)
    outcome: OutcomeConfig = field(default_factory=OutcomeConfig)
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.task != self.scene.task:
            raise ValueError(
                f"task={self.task!r} differs from scene.task={self.scene.task!r}; set both alike."
            )
        if self.fps != self.scene.fps:
            raise ValueError(
                f"fps={self.fps} does not match scene.action_repeat={self.scene.action_repeat} "
                f"(50 Hz / action_repeat = {self.scene.fps} Hz); set --env.fps={self.scene.fps}."
            )
        if self.episode_length < 1:
            raise ValueError(f"episode_length={self.episode_length} frames must be >= 1.")
        shape = (self.scene.image_height, self.scene.image_width, 3)
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(len(JOINT_NAMES),)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(len(JOINT_NAMES),)),
            **{
                f"pixels/{cam}": PolicyFeature(type=FeatureType.VISUAL, shape=shape)
                for cam in self.scene.cameras
            },
        }
        self.features_map = {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            **{f"pixels/{cam}": f"{OBS_IMAGES}.{cam}" for cam in self.scene.cameras},
        }

    @property
    def gym_kwargs(self) -> dict:
        return {"episode_length": self.episode_length}

    def create_envs(
        self, n_envs: int, use_async_envs: bool = False
    ) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        """{"contactguard_aloha": {0: VectorEnv}} of ``n_envs`` copies (built directly, no gym registry)."""
        if n_envs < 1:
            raise ValueError(f"n_envs={n_envs} must be >= 1.")
        factories = [partial(_make_env, self) for _ in range(n_envs)]
        if use_async_envs and n_envs > 1:
            vec = gym.vector.AsyncVectorEnv(factories, context="forkserver")
        else:
            vec = gym.vector.SyncVectorEnv(factories)
        return {self.type: {0: vec}}
