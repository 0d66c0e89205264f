"""contactguard-compose: a base policy directory + a guard directory -> one ``contactguard_guarded`` directory.

    contactguard-compose --base_policy.path=outputs/train/act/checkpoints/last/pretrained_model \\
        --guard.path=outputs/guard --output_dir=outputs/guarded_act --abort=pause_resume

Then ``lerobot-eval --policy.path=outputs/guarded_act ...`` or ``lerobot-rollout --policy.path=...``.
It loads both (checking that the guard's cameras and actions are the base policy's) and writes config.json,
base_policy/, guard/ and the base policy's processor files; it refuses an existing directory.
"""

import logging
from dataclasses import dataclass, field
from pathlib import Path

import draccus

from lerobot_contactguard.guarded.configuration_contactguard_guarded import GuardedOptions
from lerobot_contactguard.guarded.modeling_contactguard_guarded import compose_guarded


@dataclass
class PathArg:
    """A directory argument (``--base_policy.path=DIR``)."""

    path: str = ""


@dataclass
class ComposeConfig(GuardedOptions):
    """Options of contactguard-compose: the guarded policy's deployment fields (``--abort``, ``--pause_s``,
    ... see :class:`GuardedOptions` for units and defaults) and these.

    Attributes:
        base_policy: the base policy's ``pretrained_model`` directory (config.json, model.safetensors and its
            policy_preprocessor / policy_postprocessor files).
        guard: the guard directory (contactguard-fit's output).
        output_dir: the composed directory to write; must not exist.
        action_names: the base policy's action names in order; None: its config's ``action_feature_names``,
            else its training dataset's (train_config.json -> the dataset's meta/info.json).
    """

    base_policy: PathArg = field(default_factory=PathArg)
    guard: PathArg = field(default_factory=PathArg)
    output_dir: str = ""
    action_names: list[str] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        for name, value in (("--base_policy.path", self.base_policy.path), ("--guard.path", self.guard.path)):
            if not value or not Path(value).is_dir():
                raise ValueError(f"{name} must be an existing directory, got {value!r}.")
        if not self.output_dir:
            raise ValueError("--output_dir is required.")


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    cfg = draccus.parse(ComposeConfig)
    policy = compose_guarded(
        cfg.base_policy.path, cfg.guard.path, cfg.output_dir, action_feature_names=cfg.action_names,
        **cfg.options(),
    )  # fmt: skip
    logging.info(
        "Composed %s (%s) + guard %s -> %s (abort=%s, actions %s)",
        cfg.base_policy.path, policy.base.config.type, cfg.guard.path, cfg.output_dir, cfg.abort,
        policy.action_names,
    )  # fmt: skip
    print(cfg.output_dir)


if __name__ == "__main__":
    main()
