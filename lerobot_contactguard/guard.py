"""ContactGuard: the online pre-contact monitor (world model + failure probe + gripper trigger).

Per control tick the caller hands the guard the newest observation and the planned chunk:

    guard.observe(observation)   # encodes the newest frame of each camera once -> rolling history of C latents
    decision = guard.check(chunk)  # (T, A) robot units -> Decision (verdict "pass", "abort", ...)

``check`` scans the chunk with the trigger; when the first closure is at most ``k_pre`` steps ahead it rolls
the world model out K = ``horizon`` steps from the cached context under the chunk's first K actions and
aborts when the probe's P(fail) on z_hat_{t+K} exceeds tau. Nothing in ``observe`` or ``check`` raises into
the control loop: a failure inside the guard, a NaN, a missing camera or a decision over the latency budget
gives a Decision with the configured fail-safe verdict and the reason, and a logged warning.

Hub layout (``save_pretrained`` / ``from_pretrained`` / ``push_to_hub``)::

    guard.json          format version, tau, k_pre, horizon, fps, trigger, cameras, actions, fingerprint, ...
    probe.safetensors   the probe's weights (+ probe.json, its config, tau and validation metrics)
    world_model/        the contactguard_wm checkpoint: config.json, model.safetensors and its processors
    README.md           the model card (lerobot_contactguard/templates/guard_card.md, filled)
"""

import json
import logging
import math
import tempfile
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import lerobot
import numpy as np
import torch
import torch.nn.functional as F
from draccus.utils import ParsingError
from huggingface_hub import HfApi, snapshot_download
from huggingface_hub.errors import HFValidationError, LocalEntryNotFoundError
from lerobot.utils.constants import OBS_STATE
from safetensors import SafetensorError
from torch import Tensor

from . import __version__
from .model_card import render_guard_card
from .probe import PROBE_META, PROBE_WEIGHTS, FailureProbe
from .robots.trigger import GripperTrigger
from .world_model import ContactGuardWMPolicy, load_world_model, save_world_model
from .world_model.fast import check_path, make_encoder, make_rollout

logger = logging.getLogger(__name__)

GUARD_FORMAT_VERSION = 1
GUARD_JSON = "guard.json"
WORLD_MODEL_DIR = "world_model"
MODEL_CARD = "README.md"
REQUIRED_FILES = (
    GUARD_JSON,
    PROBE_WEIGHTS,
    PROBE_META,
    f"{WORLD_MODEL_DIR}/config.json",
    f"{WORLD_MODEL_DIR}/model.safetensors",
)
CAMERA_PREFIX = "observation.images."
FAIL_SAFE_VERDICTS = ("abort", "pass")
GUARD_JSON_KEYS = (
    "format_version", "fps", "k_pre", "horizon", "fail_safe_verdict", "latency_budget_ms", "tau", "trigger",
    "camera_keys", "action_names", "world_model_fingerprint", "metadata",
)  # fmt: skip
"""The guard.json entries ``from_pretrained`` reads (``action_range`` and ``frame_shapes`` are optional)."""
RANGE_MARGIN = 0.5
"""A chunk value is out of range beyond min - margin x (max - min) or max + margin x (max - min)."""
DERIVED_RANGE_STDS = 10.0
"""Without the training min/max, the range is the world model's action mean +- this many std."""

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


@dataclass
class GuardMetadata:
    """Provenance and results of a guard, saved in guard.json and shown on its model card. All optional.

    Attributes:
        task: what the robot does, in words (e.g. ``"pick up the cup"``). Default None.
        robot_type: the lerobot robot type it was built for (e.g. ``"piper_follower"``). Default None.
        dataset_repo_id: the LeRobot dataset of the world model and the attempts. Default None.
        world_model_training: how the world model was trained (e.g. ``{"steps": 20000, "batch_size": 64}``).
        probe_training: how the probe was fitted (e.g. ``{"attempts": 120, "failures": 40}``).
        offline_metrics: metrics on held-out attempts, name -> number (e.g. ``{"test_auc": 0.97}``).
        closed_loop: closed-loop results, name -> number (e.g. ``{"success_rate_guarded": 0.9}``).
        license: licence of the weights, for the card. Default ``"apache-2.0"``.
        tags: extra Hub tags. Default [].
    """

    task: str | None = None
    robot_type: str | None = None
    dataset_repo_id: str | None = None
    world_model_training: dict[str, Any] = field(default_factory=dict)
    probe_training: dict[str, Any] = field(default_factory=dict)
    offline_metrics: dict[str, float] = field(default_factory=dict)
    closed_loop: dict[str, float] = field(default_factory=dict)
    license: str = "apache-2.0"
    tags: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        for name in ("offline_metrics", "closed_loop"):
            for key, value in getattr(self, name).items():
                if not (isinstance(value, int | float) and math.isfinite(value)):
                    raise ValueError(f"`{name}[{key!r}]` must be a finite number, got {value!r}.")
        if not all(isinstance(tag, str) for tag in self.tags):
            raise ValueError(f"`tags` must be strings, got {self.tags!r}.")
        if not self.license:
            raise ValueError("`license` must name a licence, got an empty value.")
        for name in ("world_model_training", "probe_training"):
            try:
                json.dumps(getattr(self, name))
            except TypeError as err:
                raise ValueError(f"`{name}` must be JSON-serialisable: {err}") from err

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "GuardMetadata":
        """Inverse of ``asdict``; names unknown keys."""
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(
                f"Unknown guard metadata keys {unknown}; known: {sorted(cls.__dataclass_fields__)}."
            )
        return cls(**data)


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
            x its span (normalised units, a gripper scaled by 100) gets the fail-safe verdict. None: the world
            model's action mean +- ``DERIVED_RANGE_STDS`` std.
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
        self.action_names: list[str] = _action_names(world_model)
        self.fingerprint: str = world_model.fingerprint()
        self.probe = probe
        self.trigger = trigger
        _check_probe(probe, self.fingerprint, self.config, world_model.config.latent_dim)
        _check_trigger(trigger, self.action_names)
        # the configured paths, or fp32 where one cannot run here (logged); `active_paths` says which
        self._encode_fn, encode_used = make_encoder(self.world_model, encode_path)
        self._rollout_fn, rollout_used = make_rollout(self.world_model, rollout_path)
        self.active_paths: dict[str, str] = {"encode": encode_used, "rollout": rollout_used}
        self.action_range = _action_range(action_range, world_model, self.action_names)
        self.frame_shapes = _frame_shapes(frame_shapes, self.camera_keys)
        low, high = (torch.tensor(self.action_range[k], dtype=torch.float32) for k in ("min", "max"))
        self._allowed = (low - RANGE_MARGIN * (high - low), high + RANGE_MARGIN * (high - low))  # 2 x (A,)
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

    def check(self, chunk: Tensor | np.ndarray) -> Decision:
        """Judges a planned chunk (T, A) in robot units. Never raises: a failure gives the fail-safe verdict."""
        start = time.perf_counter()
        try:
            decision = self._decide(chunk, start)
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

    def check_compatible(self, observation_keys: Iterable[str], action_names: Sequence[str]) -> None:
        """Raises ValueError naming the cameras missing from ``observation_keys`` (dataset or robot keys)
        and the action names that differ from the world model's, e.g. for a policy the guard is to wrap."""
        keys = set(observation_keys)
        missing = [k for k in self.camera_keys if k not in keys and k.removeprefix(CAMERA_PREFIX) not in keys]
        problems = [f"no camera {missing} (the observations have {sorted(keys)})"] if missing else []
        if list(action_names) != self.action_names:
            differ = [
                f"{i}: {theirs!r} != {ours!r}"
                for i, (theirs, ours) in enumerate(zip(action_names, self.action_names, strict=False))
                if theirs != ours
            ]
            problems.append(
                f"actions differ: {len(action_names)} given, {len(self.action_names)} expected; at index {differ}"
            )
        if problems:
            raise ValueError(
                f"The guard needs cameras {self.camera_keys} and actions {self.action_names}: "
                + "; ".join(problems)
                + "."
            )

    # ----- observation ---------------------------------------------------------------------------------------
    def _encode(self, observation: Mapping[str, Any]) -> Tensor:
        views = self._views(observation)  # V x (3, H, W)
        if len({tuple(view.shape) for view in views}) > 1:
            size = (self.world_model.config.image_size,) * 2
            views = [F.interpolate(v[None], size=size, mode="bilinear", antialias=True)[0] for v in views]
        images = torch.stack(views)[None, None]  # (1, 1, V, 3, H, W)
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

    def _views(self, observation: Mapping[str, Any]) -> list[Tensor]:
        """The newest frame of each camera, in the world model's order: V x (3, H, W) float in [0, 1]."""
        views = []
        for key in self.camera_keys:
            short = key.removeprefix(CAMERA_PREFIX)
            if key not in observation and short not in observation:
                raise KeyError(
                    f"observation lacks camera {key!r} (or {short!r}); the guard needs {self.camera_keys}, "
                    f"the observation has {sorted(observation)}."
                )
            value = observation[key] if key in observation else observation[short]
            view = _frame(key, value, self.device)
            expected = self.frame_shapes.get(key)
            if expected is not None and list(view.shape[1:]) != list(expected):
                raise ValueError(
                    f"{key!r}: frame is {view.shape[1]}x{view.shape[2]} (H x W), the world model was trained "
                    f"on {expected[0]}x{expected[1]} frames: set the camera to that size."
                )
            views.append(view)
        return views

    # ----- decision ------------------------------------------------------------------------------------------
    def _decide(self, chunk: Tensor | np.ndarray, start: float) -> Decision:
        actions = self._chunk(chunk)  # (T, A) float32, robot units, on the world model's device
        problem, kind = self._unusable(actions)
        if problem:
            return self._fail_safe(start, None, None, problem, kind=kind)
        offset = self.trigger.first_closure(actions)
        if offset is None:
            return self._decision(
                start, None, None, "no_closure", f"no closure in the {len(actions)}-step chunk"
            )
        if offset > self.config.k_pre:
            reason = f"closure {offset} steps ahead > k_pre={self.config.k_pre}"
            return self._decision(start, offset, None, "not_yet", reason)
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

    def _unusable(self, actions: Tensor) -> tuple[str | None, str | None]:
        """Why a chunk (T, A) cannot be judged (a non-finite value anywhere, a value among the first K far
        outside the training range: normalised units, a rescaled gripper), and the fail-safe cause;
        (None, None) if usable."""
        finite = torch.isfinite(actions)  # (T, A)
        if not finite.all():
            steps, dims = torch.nonzero(~finite, as_tuple=True)
            names = sorted({self.action_names[int(d)] for d in dims})
            return (
                f"chunk has {int((~finite).sum())} non-finite values (NaN/inf) at steps "
                f"{sorted(set(steps.tolist()))[:10]}, actions {names}",
                "non_finite",
            )
        low, high = (bound.to(actions.device) for bound in self._allowed)
        judged = actions[: self.config.horizon]  # (<=K, A): the actions the guard rolls out
        outside = (judged < low) | (judged > high)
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
            z_hat = self._rollout_fn(_padded(self._history), normalised, states)[:, -1]  # (1, D)
        p_fail = float(self.probe.predict_proba(z_hat.double().cpu().numpy())[0])
        seen, context = len(self._history), self.world_model.config.n_context
        if seen < context:
            note += f"; context padded ({seen} of {context} frames seen)"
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
    def to_info(self) -> dict[str, Any]:
        """The guard.json record."""
        return {
            "format_version": GUARD_FORMAT_VERSION,
            "package_version": __version__,
            "lerobot_version": lerobot.__version__,
            **asdict(self.config),
            "tau": self.tau,
            "trigger": self.trigger.to_dict(),
            "camera_keys": self.camera_keys,
            "action_names": self.action_names,
            "world_model": _world_model_summary(self.world_model),
            "world_model_fingerprint": self.fingerprint,
            "action_range": self.action_range,
            "frame_shapes": self.frame_shapes or None,
            "probe_metrics": self.probe.val_metrics,
            "metadata": asdict(self.metadata),
        }

    def save_pretrained(self, save_directory: str | Path, repo_id: str | None = None) -> Path:
        """Writes the guard directory (see the module docstring); ``repo_id`` goes into the card's usage.

        ``save_directory`` must be new, empty or a guard directory (which is updated in place): the files of
        another folder (a README.md of yours) are never overwritten."""
        root = Path(save_directory)
        if root.is_dir() and any(root.iterdir()) and not (root / GUARD_JSON).is_file():
            raise FileExistsError(
                f"{root} is not empty and is not a guard directory; saving would overwrite its files "
                f"({', '.join(_relative_files(root)[:3])}, ...): choose a new or empty directory."
            )
        root.mkdir(parents=True, exist_ok=True)
        info = self.to_info()
        save_world_model(self.world_model, root / WORLD_MODEL_DIR)
        self.probe.save(root)
        (root / GUARD_JSON).write_text(json.dumps(info, indent=2) + "\n")
        render_guard_card(info, repo_id).save(root / MODEL_CARD)
        return root

    def files_to_push(self) -> list[str]:
        """The exact, sorted relative paths that :meth:`push_to_hub` uploads."""
        with tempfile.TemporaryDirectory() as tmp:
            self.save_pretrained(tmp)
            return _relative_files(Path(tmp))

    def push_to_hub(
        self,
        repo_id: str,
        *,
        private: bool | None = None,
        commit_message: str = "Upload ContactGuard",
        revision: str | None = None,
        token: str | None = None,
    ) -> Any:
        """Creates the model repo if needed and uploads a fresh ``save_pretrained`` directory; the commit."""
        api = HfApi(token=token)
        api.create_repo(repo_id, private=private, repo_type="model", exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            self.save_pretrained(tmp, repo_id=repo_id)
            return api.upload_folder(
                repo_id=repo_id, folder_path=tmp, commit_message=commit_message, revision=revision
            )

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
        root = resolve_guard_dir(repo_id_or_dir, revision=revision, cache_dir=cache_dir, token=token)
        info = read_guard_info(root)
        world_model = load_checked_world_model(root / WORLD_MODEL_DIR, device=device)
        fingerprint = world_model.fingerprint()
        if fingerprint != info["world_model_fingerprint"]:
            raise ValueError(
                f"{root / WORLD_MODEL_DIR} has fingerprint {fingerprint[:16]}..., but {root / GUARD_JSON} "
                f"records {info['world_model_fingerprint'][:16]}...: the world model was replaced or altered."
            )
        _check_recorded(info, world_model, root)
        probe = _load_probe(root, fingerprint)
        if not math.isclose(probe.tau, info["tau"], rel_tol=0, abs_tol=1e-12):
            raise ValueError(
                f"{root / PROBE_META} has tau={probe.tau}, {root / GUARD_JSON} has tau={info['tau']}."
            )
        return cls(
            world_model,
            probe,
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


# ----- loading helpers ----------------------------------------------------------------------------------------
def resolve_guard_dir(
    repo_id_or_dir: str | Path,
    revision: str | None = None,
    cache_dir: str | Path | None = None,
    token: str | None = None,
) -> Path:
    """A local guard directory as is, else the Hub snapshot (the local cache when ``HF_HUB_OFFLINE=1``)."""
    path = Path(repo_id_or_dir)
    if path.is_dir():
        return path
    try:
        return Path(
            snapshot_download(str(repo_id_or_dir), revision=revision, cache_dir=cache_dir, token=token)
        )
    except (HFValidationError, LocalEntryNotFoundError) as err:
        raise FileNotFoundError(
            f"{str(repo_id_or_dir)!r} is neither a local guard directory nor a Hub repo that could be "
            f"downloaded or found in the local Hub cache (revision {revision or 'main'}): {err}"
        ) from err


def read_guard_info(root: Path) -> dict[str, Any]:
    """guard.json of a guard directory, after checking its format version and the required files."""
    path = root / GUARD_JSON
    if not path.is_file():
        raise FileNotFoundError(f"{root} has no {GUARD_JSON}: not a ContactGuard directory.")
    try:
        info = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path} is not valid JSON ({err}): the guard directory is damaged.") from err
    if not isinstance(info, dict):
        raise ValueError(f"{path} must hold a JSON object, got {type(info).__name__}.")
    version = info.get("format_version")
    if not isinstance(version, int) or version > GUARD_FORMAT_VERSION:
        raise ValueError(
            f"{root / GUARD_JSON} has format_version {version!r} (written by lerobot_contactguard "
            f"{info.get('package_version', '?')}); this lerobot_contactguard {__version__} reads format "
            f"versions up to {GUARD_FORMAT_VERSION}: upgrade the package."
        )
    missing = [name for name in REQUIRED_FILES if not (root / name).is_file()]
    if missing:
        raise FileNotFoundError(f"Guard directory {root} lacks {missing}.")
    absent = [key for key in GUARD_JSON_KEYS if key not in info]
    if absent:
        raise ValueError(
            f"{path} lacks {absent} (contactguard-fit writes them): the guard.json is incomplete."
        )
    return info


def load_checked_world_model(path: str | Path, device: str = "cpu") -> ContactGuardWMPolicy:
    """``load_world_model``, with a damaged checkpoint (truncated weights, a broken config.json, a config
    that no longer matches the weights) named in one ValueError instead of a library traceback."""
    path = Path(path)
    try:
        return load_world_model(path, device=device)
    except SafetensorError as err:
        raise ValueError(
            f"{path / 'model.safetensors'} cannot be read ({err}): truncated or damaged."
        ) from err
    except (json.JSONDecodeError, ParsingError) as err:
        raise ValueError(f"{path / 'config.json'} is not a valid world-model config: {err}") from err
    except RuntimeError as err:
        if "state_dict" not in str(err):
            raise
        first = next((line.strip() for line in str(err).splitlines()[1:] if line.strip()), str(err))
        raise ValueError(
            f"{path / 'config.json'} does not match the weights in {path / 'model.safetensors'} ({first}): "
            "the config was edited or belongs to another checkpoint."
        ) from err


def _load_probe(root: Path, fingerprint: str) -> FailureProbe:
    """``FailureProbe.load`` naming a damaged probe.safetensors / probe.json."""
    try:
        return FailureProbe.load(root, expected_fingerprint=fingerprint)
    except SafetensorError as err:
        raise ValueError(f"{root / PROBE_WEIGHTS} cannot be read ({err}): truncated or damaged.") from err
    except json.JSONDecodeError as err:
        raise ValueError(f"{root / PROBE_META} is not valid JSON ({err}).") from err
    except KeyError as err:
        raise ValueError(
            f"{root / PROBE_WEIGHTS} or {root / PROBE_META} lacks {err} (contactguard-fit writes it)."
        ) from err


def _check_recorded(info: Mapping[str, Any], world_model: ContactGuardWMPolicy, root: Path) -> None:
    """The cameras and actions in guard.json are the world model's."""
    recorded = {"camera_keys": list(world_model.camera_keys), "action_names": _action_names(world_model)}
    for key, actual in recorded.items():
        if info[key] != actual:
            raise ValueError(f"{root / GUARD_JSON} records {key}={info[key]}, the world model has {actual}.")


def _world_model_summary(world_model: ContactGuardWMPolicy) -> dict[str, Any]:
    """The world model's main settings, for guard.json readers and the card (config.json is authoritative)."""
    config = world_model.config
    names = (
        "encoder_name",
        "image_size",
        "encoder_kwargs",
        "view_fusion",
        "n_context",
        "latent_dim",
        "depth",
        "use_state",
    )
    return {name: getattr(config, name) for name in names}


def _relative_files(root: Path) -> list[str]:
    return sorted(path.relative_to(root).as_posix() for path in root.rglob("*") if path.is_file())


# ----- construction checks ------------------------------------------------------------------------------------
def _action_names(world_model: ContactGuardWMPolicy) -> list[str]:
    names = world_model.config.action_feature_names
    if not names or len(names) != world_model.action_dim:
        raise ValueError(
            f"The world model's config.action_feature_names is {names!r}, expected {world_model.action_dim} "
            "names (lerobot's make_policy fills them from the dataset's action feature)."
        )
    return list(names)


def _check_probe(probe: FailureProbe, fingerprint: str, config: GuardConfig, latent_dim: int) -> None:
    """The probe is fit, bound to this world model, and was trained at this k_pre and horizon."""
    if probe.coef is None:
        raise ValueError("The probe is not fitted: fit it or load it with FailureProbe.load(dir).")
    if len(probe.coef) != latent_dim:
        raise ValueError(
            f"The probe reads {len(probe.coef)} features; the world model's latent has {latent_dim}."
        )
    bound = probe.metadata.get("world_model_fingerprint")
    if bound != fingerprint:
        raise ValueError(
            f"The probe was fit on world model {bound!r}, not on this one ({fingerprint!r}): refit it on this "
            "world model's latents (contactguard-fit)."
        )
    for name in ("k_pre", "horizon"):
        trained = probe.metadata.get(name)
        if trained is not None and trained != getattr(config, name):
            raise ValueError(
                f"The probe was trained at {name}={trained}, the guard is set to {getattr(config, name)}."
            )
    if not (math.isfinite(probe.tau) and 0 <= probe.tau <= 1):
        raise ValueError(f"The probe's tau must be a probability in [0, 1], got {probe.tau!r}.")


def _check_trigger(trigger: GripperTrigger, action_names: list[str]) -> None:
    """The trigger's gripper dimensions exist, with the names it was resolved against."""
    too_big = [i for i in trigger.gripper_indices if i >= len(action_names)]
    if too_big:
        raise ValueError(f"Trigger gripper dimensions {too_big} are out of range for actions {action_names}.")
    if trigger.gripper_names is not None:
        actual = tuple(action_names[i] for i in trigger.gripper_indices)
        if actual != trigger.gripper_names:
            raise ValueError(
                f"The trigger reads grippers {list(trigger.gripper_names)} at dimensions "
                f"{list(trigger.gripper_indices)}, where the world model has {list(actual)}."
            )


def _action_range(
    action_range: Mapping[str, Sequence[float]] | None, world_model: ContactGuardWMPolicy, names: list[str]
) -> dict[str, list[float]]:
    """The training action range {"min": (A,), "max": (A,)} in robot units, checked; or derived from the
    world model's action mean and std."""
    if action_range is None:
        mean, std = world_model.action_mean.double().cpu(), world_model.action_std.double().cpu()
        action_range = {"min": mean - DERIVED_RANGE_STDS * std, "max": mean + DERIVED_RANGE_STDS * std}
    try:
        low, high = (np.asarray(action_range[k], dtype=np.float64).reshape(-1) for k in ("min", "max"))
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(
            f"`action_range` must be {{'min': [...], 'max': [...]}}, got {action_range!r}."
        ) from err
    if len(low) != len(names) or len(high) != len(names):
        raise ValueError(f"`action_range` has {len(low)} / {len(high)} values, the actions are {len(names)}.")
    if not (np.isfinite(low).all() and np.isfinite(high).all() and (low <= high).all()):
        raise ValueError(f"`action_range` must be finite with min <= max, got {action_range!r}.")
    return {"min": low.tolist(), "max": high.tolist()}


def _frame_shapes(shapes: Mapping[str, Sequence[int]] | None, camera_keys: list[str]) -> dict[str, list[int]]:
    """camera key -> [H, W] of the training frames (checked); {} for no check."""
    out = {}
    for key, shape in (shapes or {}).items():
        if key not in camera_keys:
            raise ValueError(f"`frame_shapes` names {key!r}, which is not a camera of {camera_keys}.")
        if len(shape) != 2 or not all(isinstance(n, int) and n > 0 for n in shape):
            raise ValueError(f"`frame_shapes[{key!r}]` must be [H, W] in pixels, got {shape!r}.")
        out[key] = list(shape)
    return out


def _padded(history: deque[Tensor]) -> Tensor:
    """(1, C, F): the last C entries, the oldest repeated while fewer than C were seen."""
    entries = list(history)
    return torch.stack([entries[0]] * (history.maxlen - len(entries)) + entries)[None]


# ----- frames -------------------------------------------------------------------------------------------------
def _frame(key: str, value: Any, device: torch.device) -> Tensor:
    """One camera frame -> (3, H, W) float32 in [0, 1] on ``device``; names the key of a bad frame."""
    if isinstance(value, np.ndarray):
        if value.ndim != 3 or value.shape[-1] != 3:
            raise ValueError(
                f"{key!r}: a numpy frame must be (H, W, 3) as lerobot cameras return it, got {value.shape}."
            )
        image = torch.from_numpy(np.ascontiguousarray(value)).permute(2, 0, 1)  # (3, H, W)
    elif isinstance(value, Tensor):
        image = value[0] if value.ndim == 4 and value.shape[0] == 1 else value
        if image.ndim != 3 or image.shape[0] != 3:
            raise ValueError(
                f"{key!r}: a tensor frame must be (3, H, W) or (1, 3, H, W), got {tuple(value.shape)}."
            )
    else:
        raise TypeError(
            f"{key!r}: a frame must be a torch.Tensor or a numpy array, got {type(value).__name__}."
        )
    if image.dtype == torch.uint8:
        return image.to(device, torch.float32) / 255.0
    if not image.is_floating_point():
        raise TypeError(f"{key!r}: a frame must be uint8 or float in [0, 1], got {image.dtype}.")
    image = image.to(device, torch.float32)
    if not torch.isfinite(image).all():
        raise ValueError(f"{key!r}: the frame has NaN or infinite values.")
    low, high = torch.aminmax(image)
    if low < 0 or high > 1:
        raise ValueError(f"{key!r}: a float frame must be in [0, 1], got values in [{low:.3g}, {high:.3g}].")
    return image


def measure_latency(
    guard: ContactGuard,
    observation: Mapping[str, Any],
    chunk: Tensor | np.ndarray,
    *,
    repeats: int = 20,
    warmup: int = 3,
) -> dict[str, float]:
    """Times the per-tick encoding (``observe``) and the per-decision rollout + probe (``check``).

    ``chunk`` must close the gripper within k_pre steps so that every ``check`` is scored. Returns mean,
    median and max milliseconds of each, over ``repeats`` calls after ``warmup``; resets the guard after.
    """
    if repeats < 1 or warmup < 0:
        raise ValueError(f"`repeats` must be >= 1 and `warmup` >= 0, got {repeats} and {warmup}.")
    guard.reset()
    encode_ms, decide_ms = [], []
    for i in range(warmup + repeats):
        start = time.perf_counter()
        guard.observe(observation)
        elapsed = (time.perf_counter() - start) * 1e3
        decision = guard.check(chunk)
        if decision.p_fail is None or decision.fail_safe:
            guard.reset()
            raise ValueError(f"measure_latency needs a chunk the guard scores; got: {decision.reason}")
        if i >= warmup:
            encode_ms.append(elapsed)
            decide_ms.append(decision.latency_ms)
    guard.reset()
    result: dict[str, float] = {"repeats": repeats}
    for name, values in (("encode", encode_ms), ("decision", decide_ms)):
        result |= {f"{name}_ms_mean": float(np.mean(values)), f"{name}_ms_median": float(np.median(values))}
        result[f"{name}_ms_max"] = float(np.max(values))
    return result
