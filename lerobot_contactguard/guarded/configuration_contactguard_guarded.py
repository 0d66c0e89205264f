"""Configuration of a guarded policy (policy type ``contactguard_guarded``): any chunked policy + ContactGuard.

A composed directory (``contactguard-compose``) holds this config as ``config.json``, the base policy in
``base_policy/``, the guard in ``guard/`` and the base policy's processor files at top level, so that
``lerobot-eval --policy.path=DIR`` and ``lerobot-rollout --policy.path=DIR`` load it like any policy.
"""

import math
from dataclasses import dataclass, fields

from lerobot.configs import PreTrainedConfig

from lerobot_contactguard.run_only_config import RunOnlyConfig

ABORT_MODES = ("hold", "pause_resume", "replan", "stop")
FAIL_SAFE_VERDICTS = ("abort", "pass")
BASE_POLICY_DIR = "base_policy"
GUARD_DIR = "guard"


@dataclass
class GuardedOptions:
    """What a guarded policy does when ContactGuard vetoes a chunk, and where it logs its decisions.

    The deployment fields of ``ContactGuardGuardedConfig``, also the options of ``contactguard-compose``.
    Actions below are in robot units (what the base policy's postprocessor gives).

    Attributes:
        abort: what a veto does. ``hold``: keep the current pose (the last executed action) with the
            gripper(s) open for ``hold_steps`` ticks, then re-plan from the current observation.
            ``pause_resume`` (the paper's evaluation protocol): hold open for ``pause_s`` seconds, then
            execute the vetoed chunk so that its would-be outcome is recorded. ``replan``: sample the base
            policy again, up to ``replan_attempts`` times, and run the first chunk the guard passes (hold
            when none does). ``stop``: hold open until the episode ends (``reset()``) and ask the runner to
            end it (see ``stop_ends_rollout``). Default ``hold``.
        hold_steps: ticks to hold after a veto before re-planning (``hold``; steps, >= 1). Default 1.
        pause_s: pause before resuming a vetoed chunk (``pause_resume``; seconds, >= 0). Default 5.0.
        replan_attempts: new samples of the base policy after a veto (``replan``; >= 1). Default 3.
        fps: control rate used to turn ``pause_s`` into ticks (Hz); None: the guard's fps. Default None.
        gripper_open_value: gripper command of the hold action (robot units, one value for every gripper);
            None: the robot preset's, else the last executed gripper command, at least the trigger's open
            level (threshold + hysteresis). Default None.
        robot_preset: a preset of ``lerobot_contactguard.robots`` (``piper``, ``piper_dual``, ``so100``, ``so101``,
            ``koch``) that names the actions and the open gripper command; its action names must be the
            guard's. Default None.
        fail_safe_verdict: what a failure of the guarded policy's own bookkeeping (an error around the guard,
            a gripper closure executed without a passing decision) does: ``abort`` or ``pass`` (logged either
            way); None: the guard's fail-safe verdict. Default None.
        stop_ends_rollout: with ``abort="stop"``, raise SIGINT in-process when the process has a graceful
            SIGINT handler (lerobot-rollout's), which ends the rollout through its normal teardown; without
            one (lerobot-eval) the policy holds until the episode ends. Default True.
        decision_log: JSON-lines file of the decisions (pass / abort / fail-safe); None:
            ``outputs/contactguard/decisions_<time>.jsonl`` in the working directory. Default None.
    """

    abort: str = "hold"
    hold_steps: int = 1
    pause_s: float = 5.0
    replan_attempts: int = 3
    fps: float | None = None
    gripper_open_value: float | None = None
    robot_preset: str | None = None
    fail_safe_verdict: str | None = None
    stop_ends_rollout: bool = True
    decision_log: str | None = None

    def __post_init__(self) -> None:
        self.validate_options()

    def validate_options(self) -> None:
        """Checks every deployment field; the message names the bad value."""
        if self.abort not in ABORT_MODES:
            raise ValueError(f"`abort` must be one of {ABORT_MODES}, got {self.abort!r}.")
        for name in ("hold_steps", "replan_attempts"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"`{name}` must be an integer >= 1, got {value!r}.")
        if not (isinstance(self.pause_s, int | float) and math.isfinite(self.pause_s) and self.pause_s >= 0):
            raise ValueError(f"`pause_s` must be a finite number of seconds >= 0, got {self.pause_s!r}.")
        if self.fps is not None and not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"`fps` must be > 0 (Hz) or None, got {self.fps!r}.")
        if self.gripper_open_value is not None and not math.isfinite(self.gripper_open_value):
            raise ValueError(f"`gripper_open_value` must be finite or None, got {self.gripper_open_value!r}.")
        if self.fail_safe_verdict is not None and self.fail_safe_verdict not in FAIL_SAFE_VERDICTS:
            raise ValueError(
                f"`fail_safe_verdict` must be one of {FAIL_SAFE_VERDICTS} or None, got {self.fail_safe_verdict!r}."
            )
        if self.robot_preset is not None:
            from lerobot_contactguard.robots import ROBOT_PRESETS

            if self.robot_preset not in ROBOT_PRESETS:
                raise ValueError(
                    f"`robot_preset` must be one of {sorted(ROBOT_PRESETS)} or None, got {self.robot_preset!r}."
                )

    def options(self) -> dict:
        """The deployment fields as keyword arguments (``compose_guarded(**options)``)."""
        return {f.name: getattr(self, f.name) for f in fields(GuardedOptions)}


@PreTrainedConfig.register_subclass("contactguard_guarded")
@dataclass
class ContactGuardGuardedConfig(RunOnlyConfig, PreTrainedConfig, GuardedOptions):
    """A chunked base policy + ContactGuard, with the deployment fields of :class:`GuardedOptions`.

    ``input_features`` / ``output_features`` are the base policy's (the composed directory is loaded with the
    base policy's processors).

    Attributes:
        action_feature_names: the base policy's action names in order (lerobot-rollout orders robot actions
            by them); filled by contactguard-compose. Default None.
    """

    NOT_TRAINED = (
        "contactguard_guarded is not trained: train the base policy and the world model, fit the probe "
        "(contactguard-fit), then compose them with contactguard-compose."
    )

    action_feature_names: list[str] | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        self.validate_options()

    def validate_features(self) -> None:
        """The base policy's features must be there: an action output and at least one camera input."""
        if self.action_feature is None:
            raise ValueError(
                f"contactguard_guarded needs the base policy's 'action' output feature; output features are "
                f"{list(self.output_features or {})}."
            )
        if not self.image_features:
            raise ValueError(
                "contactguard_guarded needs the base policy's camera inputs (the guard reads them); input "
                f"features are {list(self.input_features or {})}."
            )
