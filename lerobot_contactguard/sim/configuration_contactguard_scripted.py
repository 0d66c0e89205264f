"""Configuration of the benchmark's scripted pick planner as a lerobot policy (type ``contactguard_scripted``).

Light module (no MuJoCo): importing it registers the type, so ``lerobot-eval --policy.path=DIR`` loads a
saved planner like any policy, and ``contactguard-compose`` can wrap it with a guard.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature, PreTrainedConfig
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_IMAGES, OBS_STATE

from lerobot_contactguard.robots.aloha_sim import JOINT_NAMES
from lerobot_contactguard.run_only_config import RunOnlyConfig
from lerobot_contactguard.sim.env import ENV_STATE_NAMES
from lerobot_contactguard.sim.perturbations import PerturbationDistribution
from lerobot_contactguard.sim.scene import SceneConfig
from lerobot_contactguard.sim.scripted_policy import ScriptedPickConfig


def _default_features(scene: SceneConfig) -> tuple[dict[str, PolicyFeature], dict[str, PolicyFeature]]:
    """The env's observation (cameras, state, environment state) and action features."""
    image = (3, scene.image_height, scene.image_width)
    inputs = {
        **{
            f"{OBS_IMAGES}.{cam}": PolicyFeature(type=FeatureType.VISUAL, shape=image)
            for cam in scene.cameras
        },
        OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(len(JOINT_NAMES),)),
        OBS_ENV_STATE: PolicyFeature(type=FeatureType.ENV, shape=(len(ENV_STATE_NAMES),)),
    }
    return inputs, {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(len(JOINT_NAMES),))}


@PreTrainedConfig.register_subclass("contactguard_scripted")
@dataclass
class ContactGuardScriptedConfig(RunOnlyConfig, PreTrainedConfig):
    """The scripted pick policy of the benchmark env ``contactguard_aloha``: not trained, planned.

    Each episode it reads the cube pose and the episode seed from ``observation.environment_state``, draws
    its grasp perturbation from ``perturbations`` with that seed (as ``contactguard-sim`` does for the
    datasets, so the same seed gives the same grasp), plans the whole grasp and hands out chunks of
    ``planner.chunk_size`` actions, ``n_action_steps`` of which run before the next chunk is planned.
    Actions and state are in robot units (identity normalisation). Its input features are the env's
    whole observation, cameras included (it plans without them; a guard wrapped around it reads them).

    Attributes:
        n_action_steps: actions executed from each chunk before the next is planned (1..chunk_size).
            Default 20 (the benchmark's).
        planner: timing and geometry of the grasp (chunk size 50 frames).
        perturbations: the distribution the episode's perturbation is drawn from.
        scene: the scene whose arm model the planner's inverse kinematics uses; its fps must be the env's.
        action_feature_names: the 14 action names (the benchmark's joints).
        push_to_hub: lerobot's field; nothing to push by default. Default False.
    """

    NOT_TRAINED = (
        "contactguard_scripted is planned, not trained: run it with lerobot-eval --env.type=contactguard_aloha "
        "--policy.path=DIR (contactguard-closed-loop writes DIR)."
    )

    n_action_steps: int = 20
    planner: ScriptedPickConfig = field(default_factory=ScriptedPickConfig)
    perturbations: PerturbationDistribution = field(default_factory=PerturbationDistribution)
    scene: SceneConfig = field(default_factory=SceneConfig)
    action_feature_names: list[str] = field(default_factory=lambda: list(JOINT_NAMES))
    push_to_hub: bool = False
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.IDENTITY,
            "ENV": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.IDENTITY,
        }
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.input_features and not self.output_features:
            self.input_features, self.output_features = _default_features(self.scene)
        if not 1 <= self.n_action_steps <= self.planner.chunk_size:
            raise ValueError(
                f"n_action_steps={self.n_action_steps} must be in 1..planner.chunk_size "
                f"({self.planner.chunk_size})."
            )
        if list(self.action_feature_names) != list(JOINT_NAMES):
            raise ValueError(
                f"action_feature_names={self.action_feature_names} must be the benchmark's {list(JOINT_NAMES)}."
            )

    def validate_features(self) -> None:
        """The benchmark env's state (14), environment state (5) and action (14) features."""
        expected_in, expected_out = _default_features(self.scene)
        for name, expected, given in (
            ("input", expected_in, self.input_features),
            ("output", expected_out, self.output_features),
        ):
            for key, feature in expected.items():
                if feature.type is FeatureType.VISUAL:
                    continue
                if key not in given or tuple(given[key].shape) != tuple(feature.shape):
                    found = {k: tuple(f.shape) for k, f in given.items()}
                    raise ValueError(
                        f"contactguard_scripted needs {name} feature {key!r} of shape {feature.shape}; "
                        f"got {found} (run it on --env.type=contactguard_aloha)."
                    )
