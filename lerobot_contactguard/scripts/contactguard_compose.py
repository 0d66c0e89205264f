"""contactguard-compose: a base policy directory + a guard directory -> one ``contactguard_guarded`` directory.

    contactguard-compose --base_policy.path=outputs/train/act/checkpoints/last/pretrained_model \\
        --guard.path=outputs/guard --output_dir=outputs/guarded_act --abort=pause_resume

Then ``lerobot-eval --policy.path=outputs/guarded_act ...`` or ``lerobot-rollout --policy.path=...``.
It loads both (checking that the guard's cameras and actions are the base policy's) and writes config.json,
base_policy/, guard/ and the base policy's processor files; it refuses an existing directory.
"""

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import draccus

from lerobot_contactguard.guard.directory import GUARD_JSON, read_guard_info
from lerobot_contactguard.guarded.configuration_contactguard_guarded import GuardedOptions
from lerobot_contactguard.guarded.modeling_contactguard_guarded import compose_guarded
from lerobot_contactguard.scripts.cli import cli_main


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
        if Path(self.output_dir).exists():
            raise FileExistsError(f"--output_dir={self.output_dir} exists; compose writes a new directory.")
        check_base_policy(Path(self.base_policy.path))
        fps = read_guard_info(Path(self.guard.path))["fps"]
        if self.fps is not None and not math.isclose(self.fps, fps):
            raise ValueError(
                f"--fps={self.fps:g} differs from the guard's {fps:g} fps ({Path(self.guard.path) / GUARD_JSON}): "
                "its world model and k_pre / horizon count steps at that rate; run the robot at it."
            )


NOT_BASE_POLICIES = {
    "contactguard_wm": "a ContactGuard world model (it goes into the guard: contactguard-fit --world_model)",
    "contactguard_guarded": "already a guarded policy (compose its base_policy/ instead)",
}


def check_base_policy(path: Path) -> None:
    """The base policy directory holds a lerobot policy that plans actions (not a world model or a guard)."""
    config = path / "config.json"
    if not config.is_file():
        raise FileNotFoundError(
            f"--base_policy.path={path} has no config.json: not a lerobot policy directory."
        )
    try:
        policy_type = json.loads(config.read_text()).get("type")
    except (json.JSONDecodeError, AttributeError) as err:
        raise ValueError(f"{config} is not a JSON object: {err}") from err
    if policy_type in NOT_BASE_POLICIES:
        raise ValueError(
            f"--base_policy.path={path} is {NOT_BASE_POLICIES[policy_type]}, type {policy_type!r}; "
            "the base policy is the one that plans the actions (act, diffusion, ...)."
        )


@cli_main("contactguard-compose", log_format="%(levelname)s %(name)s: %(message)s")
def main(argv: list[str] | None = None) -> None:
    cfg = draccus.parse(ComposeConfig, args=argv)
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
