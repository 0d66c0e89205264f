"""GuardedPolicy: ContactGuard around any chunked lerobot policy (ACT, with or without temporal ensembling;
Diffusion), policy type ``contactguard_guarded``.

How it runs, per control tick (``select_action``; the batch is the base policy's preprocessed observation):

1. ``guard.observe``: the tick's camera frames, with the base preprocessor's image normalisation undone.
2. The base policy's own ``select_action`` picks the action, with its queues and ensembling untouched. Its
   ``predict_action_chunk`` is wrapped on the instance (as lerobot's rollout wraps it for torch.compile):
   every new chunk becomes the *plan*, converted to robot units with the base postprocessor's stats. For
   Diffusion the plan is the full predicted horizon (``horizon - n_obs_steps + 1`` steps from now), not only
   the ``n_action_steps`` it queues.
3. ``guard.check`` on the rest of the plan, from the action executed this tick (and told the action executed
   last, so a plan that starts closing now is a closure 0 steps ahead), every tick until the guard decides (a
   closure at most ``k_pre`` steps ahead): "pass" runs the plan on; "abort" applies ``abort``. A pass covers
   its closure for up to ``2 k_pre + 1`` ticks, also across the base policy's re-plans (a queue refill,
   temporal ensembling), so each closure is decided once.
4. A closure watchdog on the executed actions: a gripper crossing into the closed region without a passing
   decision (e.g. a new chunk that starts closed, or a blend of ensembled chunks) gets the fail-safe verdict.

After a veto the guarded policy executes its own short plan (hold, pause then resume, or a re-sampled chunk)
and resets the base policy, which plans afresh from the then-current observation.
"""

import dataclasses
import logging
import signal
import weakref
from pathlib import Path
from typing import Any

import torch
from huggingface_hub import snapshot_download
from lerobot.configs import PreTrainedConfig
from lerobot.policies import make_pre_post_processors
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.processor import PolicyProcessorPipeline
from torch import Tensor

from lerobot_contactguard.guard import ContactGuard, Decision, DecisionLog
from lerobot_contactguard.robots import ROBOT_PRESETS
from lerobot_contactguard.robots.presets import RobotPreset

from .base_policies import BasePolicyAdapter, base_action_names, load_base_policy
from .configuration_contactguard_guarded import BASE_POLICY_DIR, GUARD_DIR, ContactGuardGuardedConfig
from .processor_contactguard_guarded import BaseActionSpace, RawObservationView, load_base_processors
from .rerun_view import RerunDecisionView

logger = logging.getLogger(__name__)

DECIDED = ("pass", "abort")


@dataclasses.dataclass
class _Plan:
    """A chunk the guard judges, from the action executed at the tick it was planned.

    Attributes:
        robot: (T, A) robot units.
        normalised: (T, A) the base policy's normalised action space.
        n_exec: actions of it that get executed (the base policy's ``n_action_steps``; 1 under temporal
            ensembling, which plans every tick).
        owned: True when the guarded policy itself executes it (after a veto), False for the base's chunk.
        index: offset of the action executed this tick.
        decided: a passing decision (or the pause-resume protocol) covers its next closure.
    """

    robot: Tensor
    normalised: Tensor
    n_exec: int
    owned: bool = False
    index: int = 0
    decided: bool = False


class GuardedPolicy(PreTrainedPolicy):
    """A chunked base policy whose planned gripper closures ContactGuard checks before they happen.

    Args:
        base_policy: any lerobot policy that plans chunks through ``predict_action_chunk`` (ACT, Diffusion).
        guard: the ContactGuard; its world model's cameras must be among the base policy's inputs and its
            action names the base policy's actions.
        abort: ``hold``, ``pause_resume``, ``replan`` or ``stop`` (see ContactGuardGuardedConfig); None: the
            config's. Default None.
        preprocessor, postprocessor: the base policy's processors (lerobot's ``make_pre_post_processors``);
            None: loaded from ``base_policy.config.pretrained_path``.
        config: the guarded config; None: built from the base policy's features.
        **overrides: fields of ContactGuardGuardedConfig to set (``pause_s=2.0``, ``decision_log=...``).

    ``GuardedPolicy(act, guard, abort="hold", preprocessor=pre, postprocessor=post)`` in Python;
    ``ContactGuardGuardedPolicy.from_pretrained(dir)`` for a composed directory (what lerobot's
    ``make_policy`` calls for ``--policy.path=DIR``). One environment at a time (batch size 1).

    Attributes:
        stop_requested: True once ``abort="stop"`` ended the episode (until ``reset()``).
        log: the DecisionLog (``log.summary()``; the summary is also logged at exit, and a run that ticked
            without a single decision says so, naming the trigger).
        viewer: the RerunDecisionView: each decision also goes to lerobot's Rerun recording when its
            visualization is on (``lerobot-rollout --display_data=true``).
        adapter: the BasePolicyAdapter (``base_policies.py``): what is known of the base policy's planning
            (its chunks, their full horizon, the steps it executes of each).
    """

    config_class = ContactGuardGuardedConfig
    name = "contactguard_guarded"

    def __init__(
        self,
        base_policy: PreTrainedPolicy,
        guard: ContactGuard,
        abort: str | None = None,
        *,
        preprocessor: PolicyProcessorPipeline | None = None,
        postprocessor: PolicyProcessorPipeline | None = None,
        config: ContactGuardGuardedConfig | None = None,
        **overrides: Any,
    ):
        config = _resolve_config(base_policy, config, overrides | ({"abort": abort} if abort else {}))
        super().__init__(config)
        config.validate_features()
        if preprocessor is None or postprocessor is None:
            preprocessor, postprocessor = _saved_processors(base_policy)
        self.base = base_policy
        self.guard = guard
        self.preset: RobotPreset | None = ROBOT_PRESETS.get(config.robot_preset or "")
        self.action_names = _check_compatible(base_policy, guard, config, self.preset)
        self.preprocessor, self.postprocessor = preprocessor, postprocessor
        self.actions = BaseActionSpace(postprocessor)
        self.raw_observation = RawObservationView(preprocessor, guard.camera_keys)
        self.fail_safe_verdict = config.fail_safe_verdict or guard.config.fail_safe_verdict
        self.pause_ticks = round(config.pause_s * (config.fps or guard.config.fps))
        self.log = DecisionLog(
            config.decision_log,
            guard.trigger,
            guard.config.k_pre,
            episode_context={"abort_mode": config.abort},
        )
        self.viewer = RerunDecisionView()
        weakref.finalize(self, self.log.close)
        self.adapter = BasePolicyAdapter(base_policy, on_chunk=self._on_planned_chunk)
        self.reset()

    # ----- lerobot's policy API ----------------------------------------------------------------------
    def reset(self) -> None:
        """New episode: resets the base policy, the guard and the plan (the log and its counts go on; an
        episode that ran ticks gets its episode record)."""
        if getattr(self, "log", None) is not None:
            self.log.end_episode()
        self.base.reset()
        self.adapter.reset()
        self.guard.reset()
        self._tick = -1
        self._plan: _Plan | None = None
        self._base_ran = False
        self._last_robot: Tensor | None = None  # (A,) last executed action, robot units
        self._last_pass_tick: int | None = None
        self._stop_action: Tensor | None = None
        self.stop_requested = False

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """One action (1, A) in the base policy's normalised space: the base policy's unless vetoed."""
        self._begin_tick(batch)
        if self._stop_action is not None:
            return self._emit(self._stop_action, batch)
        plan = self._plan
        self._base_ran = not (plan is not None and plan.owned and plan.index < plan.n_exec)
        if self._base_ran:
            action = self.base.select_action(batch, **kwargs)  # may plan anew (self._planned_chunk)
        else:
            action = plan.normalised[plan.index][None]  # (1, A)
        decision = self._check_plan()
        if decision is not None and decision.verdict == "abort":
            action = self._abort(decision, batch)
        action = self._emit(action, batch)
        if self._plan is not None:
            self._plan.index += 1
        return action

    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        raise NotImplementedError(
            "GuardedPolicy checks execution tick by tick: call select_action (lerobot-eval and lerobot-rollout's "
            "sync inference do); a chunk on its own would bypass the guard. RTC inference is not supported."
        )

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        raise NotImplementedError("contactguard_guarded is not trained: train the base policy and the guard.")

    def get_optim_params(self) -> dict:
        raise NotImplementedError("contactguard_guarded is not trained: train the base policy and the guard.")

    # ----- Hub I/O -----------------------------------------------------------------------------------
    def _save_pretrained(self, save_directory: Path, state_dict: dict[str, Tensor] | None = None) -> None:
        """The composed layout: config.json, base_policy/, guard/, the base policy's processor files."""
        self.config._save_pretrained(save_directory)
        self.base.save_pretrained(save_directory / BASE_POLICY_DIR)
        for pipeline in (self.preprocessor, self.postprocessor):
            pipeline.save_pretrained(save_directory)
            pipeline.save_pretrained(save_directory / BASE_POLICY_DIR)
        self.guard.save_pretrained(save_directory / GUARD_DIR)

    @classmethod
    def from_pretrained(
        cls,
        pretrained_name_or_path: str | Path,
        *,
        config: PreTrainedConfig | None = None,
        revision: str | None = None,
        **kwargs: Any,
    ) -> "GuardedPolicy":
        """Loads a composed directory (or Hub repo): base policy (strictly), guard, base processors.

        ``kwargs`` lerobot's make_policy passes (dataset_stats, dataset_meta, ...) are not used: the base
        policy's saved stats are.
        """
        root = Path(pretrained_name_or_path)
        if not root.is_dir():
            root = Path(snapshot_download(str(pretrained_name_or_path), revision=revision))
        config = config or PreTrainedConfig.from_pretrained(root)
        if not isinstance(config, ContactGuardGuardedConfig):
            raise ValueError(
                f"{root / 'config.json'} is a '{config.type}' policy, not 'contactguard_guarded'."
            )
        config.pretrained_path = config.pretrained_path or root
        base = load_base_policy(root / BASE_POLICY_DIR, device=config.device)
        guard = ContactGuard.from_pretrained(root / GUARD_DIR, device=config.device)
        preprocessor, postprocessor = load_base_processors(root)
        return cls(base, guard, preprocessor=preprocessor, postprocessor=postprocessor, config=config)

    # ----- the tick ------------------------------------------------------------------------------------
    def _begin_tick(self, batch: dict[str, Tensor]) -> None:
        """Counts the tick and feeds the guard this tick's frames (B=1 only)."""
        sizes = {key: batch[key].shape[0] for key in self.guard.camera_keys if key in batch}
        if any(size != 1 for size in sizes.values()):
            raise ValueError(
                f"GuardedPolicy runs one environment at a time; got batch sizes {sizes} "
                "(lerobot-eval: --eval.batch_size=1)."
            )
        self._tick += 1
        try:
            observation = self.raw_observation(batch)  # camera key -> (1, 3, H, W) in [0, 1]
        except Exception as err:  # fail safe: an empty observation makes the guard's decisions fail-safe
            logger.warning("ContactGuard tick %d: frames not recovered from the batch: %s", self._tick, err)
            observation = {}
        self.guard.observe(observation)

    def _on_planned_chunk(self, chunk: Tensor, batch: dict[str, Tensor]) -> None:
        """A chunk (1, T, A) normalised the base policy just planned in its select_action becomes the plan."""
        self._plan = self._new_plan(chunk)

    def _new_plan(self, chunk: Tensor, owned: bool = False) -> _Plan:
        full = self.adapter.full_horizon(chunk)[0]  # (T_full, A): the whole predicted horizon from now
        n_exec = self.adapter.executed_steps(chunk.shape[1])  # what the base policy executes of it
        return _Plan(self.actions.to_robot(full), full, n_exec, owned)

    def _check_plan(self) -> Decision | None:
        """The guard's verdict on the rest of the plan, once it decides ("pass" / "abort"); else None."""
        plan = self._plan
        if plan is None or plan.decided or plan.index >= len(plan.robot):
            return None
        if self._covered():  # a pass on an earlier plan covers its closure: one decision per closure
            plan.decided = True
            return None
        decision = self.guard.check(plan.robot[plan.index :], self._last_robot)  # (T - index, A)
        if decision.verdict not in DECIDED:
            return None
        if decision.verdict == "pass":
            plan.decided = True
            self._last_pass_tick = self._tick
            self._record(decision, "run", "plan")
        return decision

    # ----- vetoes ----------------------------------------------------------------------------------------
    def _abort(self, decision: Decision, batch: dict[str, Tensor], source: str = "plan") -> Tensor:
        """Applies ``config.abort`` to a veto of the guard's check of the plan (``source`` "plan") or of the
        closure watchdog ("watchdog"); returns this tick's action (1, A) normalised."""
        mode, self._last_pass_tick = self.config.abort, None
        replacement = self._replan(batch) if mode == "replan" and self._base_ran else None
        hold = self._hold_action()  # (1, A)
        if replacement is not None:
            outcome = "replan"
        elif mode == "pause_resume":
            rest = self._vetoed_rest(decision.closure_offset)  # (R, A)
            steps = torch.cat([hold.expand(self.pause_ticks, -1), rest])  # (P + R, A)
            replacement = _Plan(self.actions.to_robot(steps), steps, len(steps), owned=True, decided=True)
            outcome = f"pause {self.pause_ticks} ticks, then resume {len(rest)} vetoed steps"
        elif mode == "stop":
            self._stop_action = hold
            outcome = "stop"
        else:
            steps = hold.expand(self.config.hold_steps, -1)  # (H, A)
            replacement = _Plan(self.actions.to_robot(steps), steps, len(steps), owned=True)
            outcome = "hold" if mode == "hold" else "hold (replan: no candidate passed)"
            if mode == "replan" and not self._base_ran:
                outcome = "hold (replan: the base policy's history is not current during a guarded plan)"
        self._record(decision, outcome, source)
        self.base.reset()  # drops the vetoed chunk from the base policy's queue / ensembler
        self._plan = replacement
        if mode == "stop":
            self._request_stop()
            return hold
        return replacement.normalised[:1] if len(replacement.normalised) else hold

    def _replan(self, batch: dict[str, Tensor]) -> _Plan | None:
        """Samples the base policy up to ``replan_attempts`` times; the first chunk the guard does not veto
        (one that closes at once is judged as a closure now, the guard being told the executed action). Only at
        a tick where the base policy ran, so that its observation history (Diffusion's queues) is this tick's;
        a veto during the guarded policy's own plan holds instead."""
        for attempt in range(1, self.config.replan_attempts + 1):
            plan = self._new_plan(self.adapter.sample(batch), owned=True)
            decision = self.guard.check(plan.robot, self._last_robot)
            if decision.verdict in DECIDED:
                self._record(decision, f"replan candidate {attempt}", "replan")
            if decision.verdict != "abort":
                plan.decided = decision.verdict == "pass"
                self._last_pass_tick = self._tick if plan.decided else None
                return plan
        return None

    def _vetoed_rest(self, closure_offset: int | None) -> Tensor:
        """(R, A) normalised: what the base policy would still have executed of the vetoed plan, and at least
        through the vetoed closure (``closure_offset`` steps from now), so that its outcome is recorded even
        when the base policy would have planned anew before it."""
        plan = self._plan
        if plan is None:
            return self._hold_action()[:0]
        end = self.adapter.remaining_end(len(plan.normalised), plan.n_exec)
        if closure_offset is not None:
            end = min(max(end, plan.index + closure_offset + 1), len(plan.normalised))
        return plan.normalised[plan.index : end]

    def _hold_action(self) -> Tensor:
        """(1, A) normalised: the last executed pose (else the plan's current step), grippers open."""
        if self._last_robot is not None:
            pose = self._last_robot.clone()
        elif self._plan is not None:
            pose = self._plan.robot[min(self._plan.index, len(self._plan.robot) - 1)].clone()
        else:
            raise RuntimeError("GuardedPolicy cannot hold before any action was planned.")
        trigger, grippers = self.guard.trigger, list(self.guard.trigger.gripper_indices)
        if self.config.gripper_open_value is not None:
            pose[grippers] = self.config.gripper_open_value
        elif self.preset is not None:
            pose = torch.as_tensor(
                self.preset.hold_vector(pose.cpu().numpy()), dtype=pose.dtype, device=pose.device
            )
        else:  # at least the trigger's open level
            bound = torch.clamp_min if trigger.closed_below else torch.clamp_max
            pose[grippers] = bound(pose[grippers], trigger.open_level)
        return self.actions.to_policy(pose[None])

    def _request_stop(self) -> None:
        """Latches the hold; ends lerobot-rollout through its own SIGINT handler when there is one."""
        self.stop_requested = True
        handler = signal.getsignal(signal.SIGINT)
        graceful = callable(handler) and handler is not signal.default_int_handler
        if self.config.stop_ends_rollout and graceful:
            logger.warning("ContactGuard: stop: holding open and asking the runner to end (SIGINT).")
            signal.raise_signal(signal.SIGINT)
        else:
            logger.warning("ContactGuard: stop: holding open until the episode ends (reset()).")

    # ----- closure watchdog ------------------------------------------------------------------------------
    def _emit(self, action: Tensor, batch: dict[str, Tensor]) -> Tensor:
        """Checks that a gripper closure executed now was covered by a decision; returns the action."""
        robot = self.actions.to_robot(action)[0]  # (A,)
        closes = self._closes(robot)
        if closes:
            if self._covered():
                self._consume_cover()
            else:
                action = self._unchecked_closure(action, batch)
                robot = self.actions.to_robot(action)[0]
                closes = self._closes(robot)
        self.log.tick(robot[list(self.guard.trigger.gripper_indices)].tolist(), closes)
        self._last_robot = robot
        return action

    def _closes(self, robot: Tensor) -> bool:
        """A gripper goes from not closed (last executed action) to closed (this one)."""
        if self._last_robot is None:
            return False
        return bool(self.guard.trigger.enters_closed(self._last_robot, robot).any())

    def _covered(self) -> bool:
        """A passing decision on this plan, or (plans replaced every tick) one within 2 k_pre + 1 ticks."""
        if self._plan is not None and self._plan.decided:
            return True
        window = 2 * self.guard.config.k_pre + 1
        return self._last_pass_tick is not None and self._tick - self._last_pass_tick <= window

    def _consume_cover(self) -> None:
        """One decision covers one closure: the rest of the plan is checked again."""
        self._last_pass_tick = None
        if self._plan is not None and not self._plan.owned:
            self._plan.decided = False

    def _unchecked_closure(self, action: Tensor, batch: dict[str, Tensor]) -> Tensor:
        verdict = self.fail_safe_verdict
        reason = f"fail-safe {verdict}: a gripper closure is about to execute without a passing decision"
        logger.warning("ContactGuard tick %d: %s", self._tick, reason)
        decision = Decision(self._tick, None, None, self.guard.tau, verdict, 0.0, reason, fail_safe=True)
        if verdict == "abort":
            return self._abort(decision, batch, "watchdog")
        self._record(decision, "run (fail-safe pass)", "watchdog")
        return action

    def _record(self, decision: Decision, outcome: str, source: str) -> None:
        record = {**decision.to_dict(), "outcome": outcome, "source": source, "abort_mode": self.config.abort}
        self.log.write(record)
        self.viewer.log(record)


ContactGuardGuardedPolicy = GuardedPolicy
"""The name lerobot's policy factory looks up for type ``contactguard_guarded``."""


def compose_guarded(
    base_dir: str | Path, guard_dir: str | Path, output_dir: str | Path, **config: Any
) -> GuardedPolicy:
    """Loads a base policy directory and a guard, checks them together, writes the composed directory.

    ``config``: ContactGuardGuardedConfig fields (abort, pause_s, ...); ``action_feature_names`` defaults to
    the base policy's (its config's, else its training dataset's). Refuses an existing ``output_dir``.
    """
    base_dir, output_dir = Path(base_dir), Path(output_dir)
    if output_dir.exists():
        raise FileExistsError(f"{output_dir} exists; compose writes a new directory.")
    base = load_base_policy(base_dir)
    base_config = base.config
    preprocessor, postprocessor = make_pre_post_processors(base_config, pretrained_path=str(base_dir))
    guard = ContactGuard.from_pretrained(guard_dir, device=base_config.device or "cpu")
    config.setdefault("action_feature_names", None)
    config["action_feature_names"] = config["action_feature_names"] or base_action_names(
        base_dir, base_config
    )
    guarded = GuardedPolicy(base, guard, preprocessor=preprocessor, postprocessor=postprocessor, **config)
    guarded.save_pretrained(output_dir)
    return guarded


# ----- construction helpers ------------------------------------------------------------------------------
def _resolve_config(
    base: PreTrainedPolicy, config: ContactGuardGuardedConfig | None, changes: dict[str, Any]
) -> ContactGuardGuardedConfig:
    if config is None:
        config = ContactGuardGuardedConfig(
            input_features=dict(base.config.input_features),
            output_features=dict(base.config.output_features),
            device=base.config.device,
            push_to_hub=False,
        )
    return dataclasses.replace(config, **changes) if changes else config


def _saved_processors(base: PreTrainedPolicy) -> tuple[PolicyProcessorPipeline, PolicyProcessorPipeline]:
    path = base.config.pretrained_path
    if path is None:
        raise ValueError(
            "GuardedPolicy needs the base policy's processors (their stats convert chunks to robot units): "
            "pass preprocessor= and postprocessor= from lerobot's make_pre_post_processors, or load the base "
            "policy with a pretrained_path."
        )
    return make_pre_post_processors(base.config, pretrained_path=str(path))


def _check_compatible(
    base: PreTrainedPolicy, guard: ContactGuard, config: ContactGuardGuardedConfig, preset: RobotPreset | None
) -> list[str]:
    """Refuses a guard whose cameras or actions the base policy does not have (``guard.check_compatible``);
    returns the action names."""
    names = config.action_feature_names or getattr(base.config, "action_feature_names", None)
    if names is None:
        logger.warning(
            "ContactGuard: the base policy does not name its actions; assuming the world model's order %s "
            "(contactguard-compose --action_names=... records them).",
            guard.action_names,
        )
        names = list(guard.action_names)[: base.config.action_feature.shape[0]]
    if len(names) != base.config.action_feature.shape[0]:
        raise ValueError(
            f"The base policy outputs {base.config.action_feature.shape[0]} action values but names {len(names)}: "
            f"{list(names)}."
        )
    guard.check_compatible(list(base.config.image_features), list(names), whose="The base policy")
    if preset is not None:
        preset.check_action_names(list(names), "The base policy")
    return list(names)
