"""Light config module: registers env type ``contactguard_aloha`` for ``lerobot-eval`` without MuJoCo.

``lerobot-eval --env.type=contactguard_aloha`` builds ``ContactGuardAlohaGymEnv`` (sim/gym_env.py):
observations ``{"pixels": {top, left_wrist, right_wrist}, "agent_pos", "environment_state"}`` mapped by
lerobot to ``observation.images.*``, ``observation.state`` and ``observation.environment_state`` (the
episode's cube pose, seed, frame and last applied action: what the scripted pick policy
``contactguard_scripted`` plans from),
and ``info["is_success"]`` from our grasp outcome.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_contactguard.robots.aloha_sim import JOINT_NAMES
from lerobot_contactguard.sim.outcome import OutcomeConfig
from lerobot_contactguard.sim.scene import SceneConfig

ENV_STATE_NAMES = (
    "cube_x",
    "cube_y",
    "cube_z",
    "episode_seed",
    "frame",
    *(f"applied.{n}" for n in JOINT_NAMES),
)
"""``observation.environment_state``: the cube's resting centre (m), the episode seed, the frame index and the
action the env applied last (the start pose before the first step): what a planner needs to know where its plan
stands after someone else (a guarded policy's hold) acted."""

EPISODE_SEED_RANGE = 2**24
"""Episode seeds are drawn below this, so that float32 (lerobot's observation dtype) holds them exactly."""


def _make_env(cfg: ContactGuardAlohaEnvConfig) -> gym.Env:
    from lerobot_contactguard.sim.gym_env import ContactGuardAlohaGymEnv

    return ContactGuardAlohaGymEnv(
        cfg.scene, cfg.outcome, cfg.episode_length, cfg.judge_after_s, cfg.outcome_log, cfg.render_cameras
    )


@EnvConfig.register_subclass("contactguard_aloha")
@dataclass
class ContactGuardAlohaEnvConfig(EnvConfig):
    """The benchmark scene as a lerobot eval env.

    Attributes:
        task: gym-aloha task name; must equal ``scene.task``. Default "transfer_cube".
        fps: frame rate (Hz); must equal 50 / ``scene.action_repeat``. Default 25.
        episode_length: frames before truncation. Default 100 (4 s at 25 Hz).
        judge_after_s: the grasp is judged this long after the first gripper closure, when the episode
            terminates (s): longer than the scripted grasp's lift and hold after any closure, so that the
            outcome is the one the benchmark's datasets record. Default 2.2.
        outcome_log: JSON-lines file each finished episode appends its outcome to (seed, episode seed,
            frames, closure frame, success, failure kind); None: none. Default None.
        render_cameras: render the cameras into ``pixels``; false: every camera's image is black and nothing
            is rendered, for a policy that does not look at them (the scripted pick policy alone; rendering is
            most of a step's cost, and the physics do not depend on it). Default True.
        scene: scene, cameras and image size (px).
        outcome: how ``info["is_success"]`` judges a grasp (held for ``outcome.hold_s`` at the judging frame).
    """

    task: str | None = "transfer_cube"
    fps: int = 25
    episode_length: int = 100
    judge_after_s: float = 2.2
    outcome_log: str | None = None
    render_cameras: bool = True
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
        if not self.judge_after_s > 0:
            raise ValueError(f"judge_after_s={self.judge_after_s} s must be > 0.")
        shape = (self.scene.image_height, self.scene.image_width, 3)
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(len(JOINT_NAMES),)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(len(JOINT_NAMES),)),
            "environment_state": PolicyFeature(type=FeatureType.ENV, shape=(len(ENV_STATE_NAMES),)),
            **{
                f"pixels/{cam}": PolicyFeature(type=FeatureType.VISUAL, shape=shape)
                for cam in self.scene.cameras
            },
        }
        self.features_map = {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            "environment_state": OBS_ENV_STATE,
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
