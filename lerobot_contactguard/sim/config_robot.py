"""Light config module: registers robot type ``contactguard_aloha_sim`` without importing MuJoCo.

lerobot finds the robot class by convention (``config_robot`` -> ``robot.ContactGuardAlohaSim``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.robots.config import RobotConfig

from lerobot_contactguard.sim.outcome import OutcomeConfig
from lerobot_contactguard.sim.scene import SceneConfig


@RobotConfig.register_subclass("contactguard_aloha_sim")
@dataclass(kw_only=True)
class ContactGuardAlohaSimConfig(RobotConfig):
    """The simulated bimanual ALOHA as a lerobot robot (``--robot.type=contactguard_aloha_sim``).

    Attributes:
        scene: scene, cameras (names and size in px) and frame rate (50 Hz / action_repeat).
        outcome: how the episode outcome query judges a grasp.
        seed: seed of the first episode's cube position; ``reset_episode`` takes others. Default 0.
    """

    scene: SceneConfig = field(default_factory=SceneConfig)
    outcome: OutcomeConfig = field(default_factory=OutcomeConfig)
    seed: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 <= self.seed < 2**32:
            raise ValueError(f"seed={self.seed} must be in 0..2**32-1.")
