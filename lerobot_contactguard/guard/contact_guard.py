"""ContactGuard: the online pre-contact monitor (world model + failure probe + gripper trigger).

Per control tick the caller hands the guard the newest observation and the planned chunk:

    guard.observe(observation)   # encodes the newest frame of each camera once -> rolling history of C latents
    decision = guard.check(chunk)  # (T, A) robot units -> Decision (verdict "pass", "abort", ...)

``check`` scans the chunk with the trigger; when the first closure is at most ``k_pre`` steps ahead it rolls
the world model out K = ``horizon`` steps from the cached context under the chunk's first K actions and
aborts when the probe's P(fail) on z_hat_{t+K} exceeds tau. Nothing in ``observe`` or ``check`` raises into
the control loop: a failure inside the guard, a NaN, a missing camera or a decision over the latency budget
gives a Decision with the configured fail-safe verdict and the reason, and a logged warning.

``save_pretrained`` / ``from_pretrained`` / ``push_to_hub`` read and write the guard directory
(``directory.py``); ``frames.py`` turns camera frames into the encoder's tensors.
"""

import logging
import math
import tempfile
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from lerobot.utils.constants import OBS_STATE
from torch import Tensor

from ..probe import FailureProbe
from ..robots.presets import check_action_names
from ..robots.trigger import GripperTrigger
from ..world_model import ContactGuardWMPolicy
from ..world_model.fast import check_path, make_encoder, make_rollout
from .directory import GuardMetadata, guard_info, load_guard_directory, push_guard, relative_files, save_guard
from .frames import CAMERA_PREFIX, camera_views, check_frame_shapes
from .parts import (
    check_forecaster,
    check_probe,
    check_trigger,
    checked_action_range,
    world_model_action_names,
)

logger = logging.getLogger(__name__)

FAIL_SAFE_VERDICTS = ("abort", "pass")
RANGE_MARGIN = 0.5
"""A chunk value is out of range beyond min - margin x (max - min) or max + margin x (max - min)..."""
RANGE_FLOOR = 1e-3
"""... or beyond min - floor / max + floor (robot units), whichever is wider: an action constant in the training
data (an idle arm) accepts float noise around its value."""

Verdict = Literal["pass", "abort", "no_closure", "not_yet"]


@dataclass(frozen=True)
class GuardConfig:
    """When and how the guard decides (saved in guard.json).

    Attributes:
        fps: control rate of the robot, the same as the world model's training data (frames per second).
        k_pre: anchor offset: a chunk is scored once its first closure is at most this many steps ahead;
            the probe was trained on attempts anchored this many steps before the closure (steps). Default 15.
        horizon: K, steps rolled out under the chunk; the probe reads z_hat_{t+K} (steps). Must exceed
            ``k_pre``. Default 30.
        fail_safe_verdict: the verdict when the guard cannot decide (an error inside it, a NaN, a missing
            camera, a decision over ``latency_budget_ms``): ``"abort"`` or ``"pass"``. Default ``"abort"``.
        latency_budget_ms: a scored decision slower than this gets the fail-safe verdict (milliseconds);
            None: no budget. Default None.
        encode_path: how ``observe`` encodes (``world_model.fast.ENCODE_PATHS``): ``"fp32"`` (exact),
            ``"bf16"`` (autocast) or ``"int8"`` (dynamic int8 backbone Linears), both approximate.
            Default ``"fp32"``.
        rollout_path: how ``check`` rolls out (``world_model.fast.ROLLOUT_PATHS``): ``"fp32"`` (exact),
            ``"bf16"`` (approximate) or ``"compiled"`` (AOTInductor step, float32 up to rounding order).
            Default ``"fp32"``. A path that cannot run here falls back to ``"fp32"`` with a warning.
    """

    fps: float
    k_pre: int = 15
    horizon: int = 30
    fail_safe_verdict: Literal["abort", "pass"] = "abort"
    latency_budget_ms: float | None = None
    encode_path: str = "fp32"
    rollout_path: str = "fp32"

    def __post_init__(self) -> None:
        if not (isinstance(self.fps, int | float) and math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"`fps` must be a positive number (frames per second), got {self.fps!r}.")
        if not isinstance(self.k_pre, int) or self.k_pre < 0:
            raise ValueError(f"`k_pre` must be an integer >= 0 (steps), got {self.k_pre!r}.")
        if not isinstance(self.horizon, int) or self.horizon <= self.k_pre:
            raise ValueError(
                f"`horizon` (K) must be an integer > k_pre={self.k_pre} (the probe reads a latent after the "
                f"closure), got {self.horizon!r}."
            )
        if self.fail_safe_verdict not in FAIL_SAFE_VERDICTS:
            raise ValueError(
                f"`fail_safe_verdict` must be one of {FAIL_SAFE_VERDICTS}, got {self.fail_safe_verdict!r}."
            )
        budget = self.latency_budget_ms
        if budget is not None and not (isinstance(budget, int | float) and budget > 0):
            raise ValueError(f"`latency_budget_ms` must be > 0 (milliseconds) or None, got {budget!r}.")
        check_path("encode", self.encode_path)
        check_path("rollout", self.rollout_path)


@dataclass(frozen=True)
class Decision:
    """One call of :meth:`ContactGuard.check` (one JSON-lines record via :meth:`to_dict`).

    Attributes:
        tick: index of the newest observation since ``reset()`` (0-based; -1 before the first).
        closure_offset: steps from now to the chunk's first gripper closure, or None when it has none.
        p_fail: the probe's P(fail) on z_hat_{t+K}, or None when the chunk was not scored.
        tau: the threshold: abort when ``p_fail > tau``.
        verdict: ``"abort"`` (veto the chunk), ``"pass"`` (scored, run it), ``"no_closure"`` (no closure in
            the chunk), ``"not_yet"`` (closure more than k_pre steps ahead); a fail-safe decision carries
            the configured fail-safe verdict.
        latency_ms: wall time of the decision (milliseconds), without the per-tick encoding in ``observe``.
        reason: why, in words.
        padded: True when the chunk had fewer than K actions and its last action was held to length K.
        fail_safe: True when the guard could not decide and applied its fail-safe verdict.
    """

    tick: int
    closure_offset: int | None
    p_fail: float | None
    tau: float
    verdict: Verdict
    latency_ms: float
    reason: str
    padded: bool = False
    fail_safe: bool = False

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready record."""
        return asdict(self)


class GuardFault(RuntimeError):
    """The guard cannot score a chunk: no observation since reset(), or the last one failed."""


class ContactGuard:
    """Vetoes a planned chunk before the gripper closes when the world model + probe predict failure.

    Args:
        world_model: the ``contactguard_wm`` policy; its ``camera_keys`` and ``config.action_feature_names``
            define the cameras the guard reads and the actions it judges.
        probe: the FailureProbe fit on this world model's latents (its ``world_model_fingerprint`` must
            match); its ``tau`` is the threshold.
        trigger: finds the first open-to-close gripper transition in a chunk (robot units).
        k_pre, horizon, fps, fail_safe_verdict, latency_budget_ms, encode_path, rollout_path: see
            :class:`GuardConfig`.
        metadata: provenance and results for guard.json and the model card (:class:`GuardMetadata` or dict).
        action_range: ``{"min": [...], "max": [...]}``, per action, in robot units, of the training data
            (contactguard-fit stores the dataset's); a chunk value beyond it by more than ``RANGE_MARGIN``
            x its span, at least ``RANGE_FLOOR`` (normalised units, a gripper scaled by 100) gets the
            fail-safe verdict. None: the world
            model's action mean +- ``parts.DERIVED_RANGE_STDS`` std.
        frame_shapes: camera key -> ``[H, W]`` of the training frames (contactguard-fit stores the dataset's);
            a frame of another size fails ``observe``. None: any size (views are resized).
        max_records: decisions kept in :attr:`records` (oldest dropped first). Default 1000.
        on_decision: called with every Decision (e.g. to write JSON lines); its errors are logged, not raised.

    Observations (``observe``): a mapping with, for each camera key of the world model, its newest frame,
    under the dataset key (``observation.images.top``) or the lerobot Robot's key (``top``). A frame is a
    ``torch.Tensor`` (3, H, W) or (1, 3, H, W), float in [0, 1] or uint8, or a ``numpy`` array (H, W, 3)
    uint8 (or float in [0, 1]) as a lerobot camera returns it. Views of different sizes are resized to
    the encoder's ``image_size`` before stacking, as the encoder resizes them anyway. A world model trained
    with state (``use_state``) also needs ``observation.state`` (S,) in robot units.

    Until C frames have been seen since ``reset()`` the context is padded by repeating the oldest latent
    (the reason of a scored decision says so). A failed ``observe`` empties the history: decisions are
    fail-safe until the next successful ``observe``, which starts a new history.

    Chunks (``check``): (T, A) or (1, T, A) in robot units, A = the world model's action names. Only the
    first K actions are rolled out; a chunk shorter than K is extended by holding its last action, and the
    Decision says ``padded=True``. Pass the policy's full predicted horizon where it has one.
    """

    def __init__(
        self,
        world_model: ContactGuardWMPolicy,
        probe: FailureProbe,
        trigger: GripperTrigger,
        *,
        k_pre: int = 15,
        horizon: int = 30,
        fps: float,
        fail_safe_verdict: str = "abort",
        latency_budget_ms: float | None = None,
        encode_path: str = "fp32",
        rollout_path: str = "fp32",
        metadata: GuardMetadata | Mapping[str, Any] | None = None,
        action_range: Mapping[str, Sequence[float]] | None = None,
        frame_shapes: Mapping[str, Sequence[int]] | None = None,
        max_records: int = 1000,
        on_decision: Callable[[Decision], None] | None = None,
    ):
        self.config = GuardConfig(
            fps, k_pre, horizon, fail_safe_verdict, latency_budget_ms, encode_path, rollout_path
        )
        if not isinstance(max_records, int) or max_records < 1:
            raise ValueError(f"`max_records` must be a positive integer, got {max_records!r}.")
        if metadata is None or isinstance(metadata, GuardMetadata):
            self.metadata = metadata or GuardMetadata()
        else:
            self.metadata = GuardMetadata.from_dict(metadata)
        self.world_model = world_model.eval()
        self.camera_keys: list[str] = list(world_model.camera_keys)
        self.action_names: list[str] = world_model_action_names(world_model)
        self.fingerprint: str = world_model.fingerprint()
        self.probe = probe
        self.trigger = trigger
        check_probe(probe, self.fingerprint, k_pre, horizon, world_model.config.latent_dim)
        check_forecaster(world_model, horizon)
        check_trigger(trigger, self.action_names)
        # the configured paths, or fp32 where one cannot run here (logged); `active_paths` says which
        self._encode_fn, encode_used = make_encoder(self.world_model, encode_path)
        self._rollout_fn, rollout_used = make_rollout(self.world_model, rollout_path)
        self.active_paths: dict[str, str] = {"encode": encode_used, "rollout": rollout_used}
        self.action_range = checked_action_range(action_range, world_model, self.action_names)
        self.frame_shapes = check_frame_shapes(frame_shapes, self.camera_keys)
        low, high = (torch.tensor(self.action_range[k], dtype=torch.float32) for k in ("min", "max"))
        slack = torch.clamp_min(RANGE_MARGIN * (high - low), RANGE_FLOOR)  # (A,)
        self._allowed = (low - slack, high + slack)  # 2 x (A,)
        # (A,) the trigger's dimensions
        self._grippers = torch.zeros(len(self.action_names), dtype=torch.bool)
        self._grippers[list(self.trigger.gripper_indices)] = True
        self.records: deque[Decision] = deque(maxlen=max_records)
        self.on_decision = on_decision
        self._counts: Counter[str] = Counter()  # verdicts since construction
        self._fail_safe_counts: Counter[str] = Counter()  # fail-safe decisions by cause
        self._scored = 0  # decisions with a P(fail) since construction
        self._scored_ms_sum = 0.0
        self._scored_ms_max = 0.0
        self.reset()

    # ----- properties ------------------------------------------------------------------------------------
    @property
    def tau(self) -> float:
        """The probe's threshold on P(fail)."""
        return float(self.probe.tau)

    @property
    def device(self) -> torch.device:
        return next(self.world_model.parameters()).device

    # ----- online API --------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Starts a new episode: empties the latent history (records and summary counts are kept)."""
        # C x (D,) latents, and C x (S,) normalised states for a world model with use_state
        self._history: deque[Tensor] = deque(maxlen=self.world_model.config.n_context)
        self._states: deque[Tensor] = deque(maxlen=self.world_model.config.n_context)
        self._tick = -1
        self._fault: str | None = None

    def observe(self, observation: Mapping[str, Any]) -> None:
        """Encodes the newest frame of every camera once (B=1, T=1) into the rolling history. Never raises."""
        self._tick += 1
        try:
            latent = self._encode(observation)  # (D,)
            state = self._state(observation) if self.world_model.config.use_state else None  # (S,)
        except Exception as err:  # fail safe: the control loop must not crash
            self._history.clear()
            self._states.clear()
            self._fault = f"observation at tick {self._tick} was not encoded: {type(err).__name__}: {err}"
            logger.warning("ContactGuard: %s", self._fault)
            return
        self._history.append(latent)
        if state is not None:
            self._states.append(state)
        self._fault = None

    def check(self, chunk: Tensor | np.ndarray, previous: Tensor | np.ndarray | None = None) -> Decision:
        """Judges a planned chunk (T, A) in robot units. Never raises: a failure gives the fail-safe verdict.

        ``previous``: the action executed last (A,), robot units. With it, a chunk whose first step closes a
        gripper that ``previous`` left open is a closure 0 steps ahead (a policy that re-plans mid-closure,
        a hold that re-opened the gripper); without it, such a chunk has no closure to judge.
        """
        start = time.perf_counter()
        try:
            decision = self._decide(chunk, start, previous)
        except Exception as err:  # fail safe: the control loop must not crash
            kind = "bad_chunk" if isinstance(err, ValueError) else "error"
            decision = self._fail_safe(start, None, None, f"{type(err).__name__}: {err}", kind=kind)
        self._record(decision)
        return decision

    def summary(self) -> dict[str, Any]:
        """Verdict counts since construction, fail-safe decisions by cause (``non_finite``,
        ``out_of_range``, ``bad_chunk``, ``no_observation``, ``latency``, ``error``); mean and worst latency
        of decisions with a P(fail) (ms)."""
        scored = self._scored
        return {
            "decisions": sum(self._counts.values()),
            "verdicts": dict(self._counts),
            "fail_safe": dict(self._fail_safe_counts),
            "scored": scored,
            "mean_latency_ms": self._scored_ms_sum / scored if scored else None,
            "max_latency_ms": self._scored_ms_max if scored else None,
        }

    def check_compatible(
        self, observation_keys: Iterable[str], action_names: Sequence[str], whose: str = "The input"
    ) -> None:
        """Raises ValueError naming what ``whose`` (a dataset, a robot, a policy the guard is to wrap) lacks:
        the cameras missing from ``observation_keys`` (dataset or robot keys), a different number of actions, or
        action names that differ from the world model's (the ones missing, the extra ones, or the order)."""
        keys = list(observation_keys)
        missing = [k for k in self.camera_keys if k not in keys and k.removeprefix(CAMERA_PREFIX) not in keys]
        if missing:
            raise ValueError(
                f"{whose} lacks camera(s) {missing} that the guard's world model needs ({self.camera_keys}); "
                f"its cameras are {keys}."
            )
        check_action_names(action_names, self.action_names, whose, "the guard's world model")

    # ----- observation ---------------------------------------------------------------------------------------
    def _encode(self, observation: Mapping[str, Any]) -> Tensor:
        """The newest frame of every camera -> its latent (D,)."""
        images = camera_views(
            observation, self.camera_keys, self.frame_shapes, self.world_model.config.image_size, self.device
        )  # (1, 1, V, 3, H, W)
        with torch.inference_mode():
            latent = self._encode_fn(images)[0, 0]  # (D,)
        if not torch.isfinite(latent).all():
            raise FloatingPointError("the encoded latent has NaN or infinite values")
        return latent

    def _state(self, observation: Mapping[str, Any]) -> Tensor:
        """``observation.state`` (S,) or (1, S) in robot units -> (S,) normalised by the world model."""
        if OBS_STATE not in observation:
            raise KeyError(f"this world model uses state: the observation lacks {OBS_STATE!r}.")
        state = torch.as_tensor(observation[OBS_STATE], dtype=torch.float32, device=self.device).reshape(-1)
        return self.world_model.normalize_state(state)

    # ----- decision ------------------------------------------------------------------------------------------
    def _decide(
        self, chunk: Tensor | np.ndarray, start: float, previous: Tensor | np.ndarray | None
    ) -> Decision:
        actions = self._chunk(chunk)  # (T, A) float32, robot units, on the world model's device
        # a non-finite chunk, or grippers in other units, would make the closure search itself untrustworthy
        problem, kind = self._unusable(actions, self._grippers)
        if problem:
            return self._fail_safe(start, None, None, problem, kind=kind)
        offset = self._closure_offset(actions, previous)
        if offset is None:
            return self._decision(
                start, None, None, "no_closure", f"no closure in the {len(actions)}-step chunk"
            )
        if offset > self.config.k_pre:
            reason = f"closure {offset} steps ahead > k_pre={self.config.k_pre}"
            return self._decision(start, offset, None, "not_yet", reason)
        # the arm matters once a closure is judged
        problem, kind = self._out_of_range(actions, ~self._grippers)
        if problem:
            return self._fail_safe(start, offset, None, problem, kind=kind)
        try:
            p_fail, padded, note = self._score(actions)
        except Exception as err:  # fail safe, keeping the closure offset in the record
            kind = "no_observation" if isinstance(err, GuardFault) else "error"
            return self._fail_safe(start, offset, None, f"{type(err).__name__}: {err}", kind=kind)
        if not math.isfinite(p_fail):
            return self._fail_safe(start, offset, None, f"P(fail) is {p_fail}", padded, kind="non_finite")
        verdict = "abort" if p_fail > self.tau else "pass"
        sign = ">" if verdict == "abort" else "<="
        reason = f"P(fail)={p_fail:.4f} {sign} tau={self.tau:.4f}, closure {offset} steps ahead{note}"
        decision = self._decision(start, offset, p_fail, verdict, reason, padded)
        budget = self.config.latency_budget_ms
        if budget is not None and decision.latency_ms > budget:
            reason = f"decision took {decision.latency_ms:.1f} ms > budget {budget} ms ({reason})"
            return self._fail_safe(start, offset, p_fail, reason, padded, kind="latency")
        return decision

    def _closure_offset(self, actions: Tensor, previous: Tensor | np.ndarray | None) -> int | None:
        """Steps from the chunk's first action (T, A) to its first closure, counting a first step that closes
        a gripper ``previous`` (A,) left open; None without a closure."""
        if previous is None:
            return self.trigger.first_closure(actions)
        before = torch.as_tensor(previous, dtype=actions.dtype, device=actions.device).reshape(
            1, -1
        )  # (1, A)
        offset = self.trigger.first_closure(torch.cat([before, actions]))  # (T + 1, A)
        return None if offset is None else offset - 1

    def _unusable(self, actions: Tensor, checked: Tensor) -> tuple[str | None, str | None]:
        """Why a chunk (T, A) cannot be judged (a non-finite value anywhere, or ``_out_of_range`` in the
        dimensions ``checked``), and the fail-safe cause; (None, None) if usable."""
        finite = torch.isfinite(actions)  # (T, A)
        if not finite.all():
            steps, dims = torch.nonzero(~finite, as_tuple=True)
            names = sorted({self.action_names[int(d)] for d in dims})
            return (
                f"chunk has {int((~finite).sum())} non-finite values (NaN/inf) at steps "
                f"{sorted(set(steps.tolist()))[:10]}, actions {names}",
                "non_finite",
            )
        return self._out_of_range(actions, checked)

    def _out_of_range(self, actions: Tensor, checked: Tensor) -> tuple[str | None, str | None]:
        """A value of the dimensions ``checked`` (A,) bool among the chunk's first K far outside the training
        range (normalised units, a rescaled gripper) as a fail-safe reason and cause; (None, None) if none."""
        low, high = (bound.to(actions.device) for bound in self._allowed)
        judged = actions[: self.config.horizon]  # (<=K, A): the actions the guard rolls out
        outside = ((judged < low) | (judged > high)) & checked.to(actions.device)  # (<=K, A)
        if outside.any():
            step, dim = (int(i) for i in torch.nonzero(outside)[0])
            trained = f"{self.action_range['min'][dim]:.4g}..{self.action_range['max'][dim]:.4g}"
            return (
                f"chunk is far outside the training action range ({int(outside.sum())} values): "
                f"{self.action_names[dim]!r} = {float(actions[step, dim]):.4g} at step {step}, trained on "
                f"{trained}, accepted {float(low[dim]):.4g}..{float(high[dim]):.4g}; chunks must be in robot "
                "units (not normalised, not rescaled)",
                "out_of_range",
            )
        return None, None

    def _chunk(self, chunk: Tensor | np.ndarray) -> Tensor:
        """(T, A) or (1, T, A) -> (T, A) float32 on the world model's device; names a wrong shape."""
        actions = torch.as_tensor(chunk).detach()
        if actions.ndim == 3 and actions.shape[0] == 1:
            actions = actions[0]
        if actions.ndim != 2 or actions.shape[1] != len(self.action_names) or actions.shape[0] == 0:
            raise ValueError(
                f"chunk must be (T, A={len(self.action_names)}) in robot units for actions {self.action_names}, "
                f"got shape {tuple(actions.shape)}."
            )
        return actions.to(self.device, torch.float32)

    def _score(self, actions: Tensor) -> tuple[float, bool, str]:
        """P(fail) of the chunk (T, A) from the cached context; whether the chunk was padded; a note."""
        if self._fault is not None:
            raise GuardFault(self._fault)
        if not self._history:
            raise GuardFault(f"no observation since reset() (tick {self._tick})")
        horizon, steps = self.config.horizon, len(actions)
        padded = steps < horizon
        note = f"; chunk of {steps} < K={horizon} steps, last action held" if padded else ""
        if padded:
            actions = torch.cat([actions, actions[-1:].expand(horizon - steps, -1)])  # (K, A)
        with torch.inference_mode():
            normalised = self.world_model.normalize_actions(actions[:horizon])[None]  # (1, K, A)
            states = _padded(self._states) if self._states else None  # (1, C, S) | None
            window = _padded(self._history)  # (1, C, D)
            z_hat = self.world_model.future_latent(window, normalised, states, self._rollout_fn)  # (1, D)
            forecaster = self.world_model.forecaster
            clamped = 0 if forecaster is None else int(forecaster.outside_range(normalised)[0])
        p_fail = float(self.probe.predict_proba(z_hat.double().cpu().numpy())[0])
        seen, context = len(self._history), self.world_model.config.n_context
        if seen < context:
            note += f"; context padded ({seen} of {context} frames seen)"
        if clamped:
            note += (
                f"; {clamped} of the chunk's {forecaster.summary_low.numel()} summary values outside the "
                "forecaster's fitted range, clamped to it"
            )
        return p_fail, padded, note

    def _decision(
        self,
        start: float,
        offset: int | None,
        p_fail: float | None,
        verdict: Verdict,
        reason: str,
        padded: bool = False,
        fail_safe: bool = False,
    ) -> Decision:
        latency_ms = (time.perf_counter() - start) * 1e3
        return Decision(self._tick, offset, p_fail, self.tau, verdict, latency_ms, reason, padded, fail_safe)

    def _fail_safe(
        self,
        start: float,
        offset: int | None,
        p_fail: float | None,
        why: str,
        padded: bool = False,
        kind: str = "error",
    ) -> Decision:
        self._fail_safe_counts[kind] += 1
        reason = f"fail-safe {self.config.fail_safe_verdict}: {why}"
        logger.warning("ContactGuard tick %d: %s", self._tick, reason)
        return self._decision(start, offset, p_fail, self.config.fail_safe_verdict, reason, padded, True)

    def _record(self, decision: Decision) -> None:
        self.records.append(decision)
        self._counts[decision.verdict] += 1
        if decision.p_fail is not None:
            self._scored += 1
            self._scored_ms_sum += decision.latency_ms
            self._scored_ms_max = max(self._scored_ms_max, decision.latency_ms)
        if self.on_decision is not None:
            try:
                self.on_decision(decision)
            except Exception as err:  # a logging callback must not stop the robot
                logger.warning("ContactGuard: on_decision callback failed: %s: %s", type(err).__name__, err)

    # ----- Hub -----------------------------------------------------------------------------------------------
    # the guard directory's functions (directory.py), as methods: ``guard.save_pretrained(dir)``
    to_info = guard_info
    save_pretrained = save_guard
    push_to_hub = push_guard

    def files_to_push(self) -> list[str]:
        """The exact, sorted relative paths that :meth:`push_to_hub` uploads."""
        with tempfile.TemporaryDirectory() as tmp:
            return relative_files(save_guard(self, tmp))

    @classmethod
    def from_pretrained(
        cls,
        repo_id_or_dir: str | Path,
        revision: str | None = None,
        device: str = "cpu",
        *,
        cache_dir: str | Path | None = None,
        token: str | None = None,
        fail_safe_verdict: str | None = None,
        latency_budget_ms: float | None = None,
        encode_path: str | None = None,
        rollout_path: str | None = None,
        max_records: int = 1000,
        on_decision: Callable[[Decision], None] | None = None,
    ) -> "ContactGuard":
        """Loads a guard from a local directory or a Hub repo (offline: from the local Hub cache).

        Checks the format version, the required files, the world model's fingerprint against guard.json
        and the probe, and the cameras, actions and tau that guard.json records. ``fail_safe_verdict`` and
        ``latency_budget_ms`` override the saved ones (they depend on the deployment, not on training), and
        so do ``encode_path`` and ``rollout_path`` (guard.json written before them means ``"fp32"``).
        """
        saved = load_guard_directory(repo_id_or_dir, revision, device, cache_dir=cache_dir, token=token)
        info = saved.info
        return cls(
            saved.world_model,
            saved.probe,
            GripperTrigger.from_dict(info["trigger"]),
            k_pre=info["k_pre"],
            horizon=info["horizon"],
            fps=info["fps"],
            fail_safe_verdict=fail_safe_verdict or info["fail_safe_verdict"],
            latency_budget_ms=info["latency_budget_ms"] if latency_budget_ms is None else latency_budget_ms,
            encode_path=encode_path or info.get("encode_path", "fp32"),
            rollout_path=rollout_path or info.get("rollout_path", "fp32"),
            metadata=GuardMetadata.from_dict(info["metadata"]),
            action_range=info.get("action_range"),
            frame_shapes=info.get("frame_shapes"),
            max_records=max_records,
            on_decision=on_decision,
        )


# ----- helpers ---------------------------------------------------------------------------------------------
def _padded(history: deque[Tensor]) -> Tensor:
    """(1, C, F): the last C entries, the oldest repeated while fewer than C were seen."""
    entries = list(history)
    return torch.stack([entries[0]] * (history.maxlen - len(entries)) + entries)[None]
