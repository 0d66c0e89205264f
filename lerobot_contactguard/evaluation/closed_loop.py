"""Closed-loop evaluation on the simulated grasp benchmark: the scripted pick policy with and without the guard.

For each of N seeded episodes the perturbation is drawn once from the benchmark's distribution, and the same
cube pose and perturbation are run unguarded (outcome A) and guarded once per abort mode (outcome B).
Guarded, every tick the guard observes the three cameras and checks the rest of the current chunk before its
next action runs; one passing decision covers one closure. A veto ("abort") is handled by the abort mode:

- ``pause_resume`` (the paper's protocol): hold the last commanded pose with the gripper open for ``pause_s``,
  then execute the vetoed chunk, so that its would-be outcome is recorded.
- ``hold``: hold open for ``hold_steps`` ticks, then re-plan from the measured state (the plan's clock does
  not advance while holding); a deterministic planner usually plans the same grasp, which is checked again.
- ``replan``: draw a fresh perturbation from the distribution (the scripted policy's analogue of sampling a
  stochastic policy again) and plan a new grasp from the current state, up to ``replan_attempts`` times per
  episode; then hold as ``hold`` does.

The abort handling is this module's own: GuardedPolicy's acts on a lerobot ``PreTrainedPolicy`` and its
processors, which the scripted planner is not. Its ``DecisionLog`` writes the decision records (JSON lines),
and an episode record per guarded run; ``timeline.py`` draws a few of them (prevented, missed, false abort,
correct pass) as ``timeline_<episode>.png``.

The report is written atomically: everything goes to a hidden staging folder inside ``output_dir`` and is
moved into place only once complete, so an interrupted run (Ctrl-C) leaves the previous results as they were.
A non-empty ``output_dir`` holding files this command does not write is refused.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import shutil
import signal
import tempfile
import threading
import time
from collections import Counter, deque
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from tqdm import tqdm

from lerobot_contactguard.evaluation.timeline import EpisodeTimeline, read_timelines, write_timelines
from lerobot_contactguard.guard import CAMERA_PREFIX, ContactGuard, Decision
from lerobot_contactguard.guarded.decision_log import DecisionLog
from lerobot_contactguard.sim.constants import GRIPPER_CLOSE_THRESHOLD, GRIPPER_OPEN, JOINT_NAMES
from lerobot_contactguard.sim.episode import sample_cube_position
from lerobot_contactguard.sim.outcome import OutcomeConfig, OutcomeTracker
from lerobot_contactguard.sim.perturbations import Perturbation, PerturbationDistribution
from lerobot_contactguard.sim.scene import AlohaScene, SceneConfig
from lerobot_contactguard.sim.scripted_policy import RIGHT_GRIPPER, ScriptedPickConfig, ScriptedPickPolicy

logger = logging.getLogger(__name__)

ABORT_MODES = ("pause_resume", "hold", "replan")
SEED_STREAM = 100
"""Seed stream of closed-loop episodes; contactguard-sim's splits use streams 0..3, so none is shared."""
NO_CLOSURE = "no_closure"
"""Failure kind of an episode in which the gripper never closed (every closure was vetoed)."""
CUT_SHORT = "cut_short"
"""Failure kind of an episode that hit ``max_episode_s`` before its outcome could be judged."""
REPORT_FILES = ("decisions.jsonl", "closed_loop.json", "closed_loop.png", "closed_loop.md")
"""What a run writes besides its timelines, in the order it moves them into place (the Markdown last)."""
OWN_NAME = re.compile(
    r"(closed_loop\.(json|md|png)|decisions\.jsonl|timeline_\w+\.png|\.closed_loop\.partial-\w+)"
)
"""Names of the entries of an output folder this command wrote (a killed run's staging folder included)."""
TIMELINE_KINDS = ("prevented", "missed", "false abort", "correct pass")


@dataclass
class ClosedLoopConfig:
    """What ``contactguard-closed-loop`` runs.

    Attributes:
        guard_dir: guard directory (contactguard-fit's output) or Hub repo id.
        output_dir: where the report (closed_loop.json, closed_loop.md, closed_loop.png), the decision log
            (decisions.jsonl) and the timelines (timeline_<episode>.png) go: a new or empty folder, or one an
            earlier run wrote (its results are replaced once the new ones are complete). Default
            ``outputs/contactguard_closed_loop``.
        n_episodes: seeded episodes; each runs unguarded once and guarded once per abort mode. Default 20.
        seed: base seed; episode i's seed derives from (seed, stream 100, i). Default 0.
        abort_modes: abort modes to evaluate, a non-empty subset of ``pause_resume``, ``hold``, ``replan``.
            Default all three.
        pause_s: ``pause_resume`` pause with the gripper open before the vetoed chunk resumes (s). Default 5.
        hold_steps: ``hold`` (and spent ``replan``) ticks held open after a veto before re-planning (>= 1).
            Default 1.
        replan_attempts: ``replan`` fresh perturbations drawn per episode at most (>= 1). Default 3.
        n_action_steps: actions executed from each chunk before the next is planned (1..chunk_size).
            Default 20 (with 50-step chunks a closure k_pre=15 steps ahead always has K=30 steps planned).
        max_episode_s: simulated time after which an episode is stopped (s). Default 20.
        device: torch device of the guard. Default ``cpu``.
        latency_budget_ms: the guard's latency budget (ms); None keeps the saved one. Default None.
        num_threads: torch CPU threads (``torch.set_num_threads``); None leaves torch's default. On a busy
            CPU one thread is often much faster. Default None.
        timelines_per_kind: timeline pictures of the first abort mode's episodes, at most this many of each
            kind (prevented, missed, false abort, correct pass); 0: none. Default 2.
        scene: the scene (use the image size and action repeat of the guard's training data).
        policy: the scripted policy's timing and geometry.
        outcome: how grasps are judged.
        perturbations: the distribution episodes (and ``replan``) draw perturbations from.
    """

    guard_dir: str | None = None
    output_dir: Path = Path("outputs/contactguard_closed_loop")
    n_episodes: int = 20
    seed: int = 0
    abort_modes: list[str] = field(default_factory=lambda: list(ABORT_MODES))
    pause_s: float = 5.0
    hold_steps: int = 1
    replan_attempts: int = 3
    n_action_steps: int = 20
    max_episode_s: float = 20.0
    device: str = "cpu"
    latency_budget_ms: float | None = None
    num_threads: int | None = None
    timelines_per_kind: int = 2
    scene: SceneConfig = field(default_factory=SceneConfig)
    policy: ScriptedPickConfig = field(default_factory=ScriptedPickConfig)
    outcome: OutcomeConfig = field(default_factory=OutcomeConfig)
    perturbations: PerturbationDistribution = field(default_factory=PerturbationDistribution)

    def __post_init__(self) -> None:
        self.output_dir = Path(self.output_dir)
        self.abort_modes = list(self.abort_modes)
        bad = [m for m in self.abort_modes if m not in ABORT_MODES]
        if bad or not self.abort_modes or len(set(self.abort_modes)) != len(self.abort_modes):
            raise ValueError(
                f"abort_modes={self.abort_modes} must be distinct values of {list(ABORT_MODES)}, at least one."
            )
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError(f"num_threads={self.num_threads} must be >= 1 or None.")
        if not isinstance(self.timelines_per_kind, int) or self.timelines_per_kind < 0:
            raise ValueError(f"timelines_per_kind={self.timelines_per_kind!r} must be an integer >= 0.")
        for name in ("n_episodes", "hold_steps", "replan_attempts"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ValueError(f"{name}={getattr(self, name)!r} must be an integer >= 1.")
        if not 1 <= self.n_action_steps <= self.policy.chunk_size:
            raise ValueError(
                f"n_action_steps={self.n_action_steps} must be in 1..policy.chunk_size ({self.policy.chunk_size})."
            )
        if not (math.isfinite(self.pause_s) and self.pause_s >= 0):
            raise ValueError(f"pause_s={self.pause_s} s must be finite and >= 0.")
        if not (math.isfinite(self.max_episode_s) and self.max_episode_s > 0):
            raise ValueError(f"max_episode_s={self.max_episode_s} s must be finite and > 0.")

    def episode_seed(self, index: int) -> int:
        """Seed (uint32) of episode ``index``: its cube pose, perturbation and joint noise."""
        return int(np.random.SeedSequence([self.seed, SEED_STREAM, index]).generate_state(1)[0])


@dataclass
class EpisodeResult:
    """One episode, unguarded (``abort_mode`` None) or guarded with one abort mode.

    Attributes:
        index, seed: episode number and its seed; mode, perturbation: the perturbation drawn from the seed.
        abort_mode: None for the unguarded run.
        success, failure_kind: the judged outcome (failure kinds as the benchmark's, plus ``no_closure`` and
            ``cut_short``).
        closed: the gripper closed at least once. ticks: control ticks run.
        first_verdict: the first decision on a closure (``pass`` / ``abort``), None when there was none.
        decisions, aborts: decisions (pass / abort) and vetoes; replans: fresh perturbations drawn.
        unchecked_closures: closures executed without a passing decision (should be 0).
        latencies_ms: wall time of every scored decision (rollout + probe, ms).
        encode_ms_mean, encode_ms_max: per-tick ``observe`` (encoding) time (ms).
    """

    index: int
    seed: int
    mode: str
    perturbation: dict
    abort_mode: str | None
    success: bool
    failure_kind: str | None
    closed: bool
    ticks: int
    first_verdict: str | None = None
    decisions: int = 0
    aborts: int = 0
    replans: int = 0
    unchecked_closures: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    encode_ms_mean: float | None = None
    encode_ms_max: float | None = None


@dataclass
class _Episode:
    """Mutable state of the episode being run."""

    index: int
    seed: int
    abort_mode: str | None
    cube: np.ndarray  # (3,) m: the cube pose the planner was given
    last_action: np.ndarray  # (14,) the last commanded action
    tick: int = 0
    plan_frame: int = 0  # the plan's clock: plan actions executed (holds do not advance it)
    chunk: np.ndarray | None = None  # (chunk_size, 14) the current chunk
    chunk_index: int = 0  # offset of the next action of the chunk
    covered: bool = False  # a decision covers the upcoming closure
    queue: deque = field(default_factory=deque)  # (14,) actions the abort handling owns, run first
    closure_tick: int | None = None
    first_verdict: str | None = None
    decisions: int = 0
    aborts: int = 0
    replans: int = 0
    unchecked_closures: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    encode_ms_sum: float = 0.0
    encode_ms_max: float = 0.0


class ClosedLoopRunner:
    """One scene and scripted policy; runs episodes unguarded or guarded, one at a time.

    Args:
        config: the evaluation settings.
        guard: the ContactGuard; its fps, cameras and action names must be the scene's.
        log: where decision records go (one JSON line each, and an episode record per guarded run with its
            gripper commands); None: none are written.
    """

    def __init__(self, config: ClosedLoopConfig, guard: ContactGuard, log: DecisionLog | None = None):
        _check_guard(guard, config.scene)
        self.config = config
        self.guard = guard
        self.log = log
        self.scene = AlohaScene(config.scene)
        fps = config.scene.fps
        self.policy = ScriptedPickPolicy(self.scene.physics, fps, config.policy)
        self.tracker = OutcomeTracker(config.outcome, fps)
        self.max_ticks = round(config.max_episode_s * fps)
        self.pause_ticks = round(config.pause_s * fps)

    def run(self, index: int, abort_mode: str | None) -> EpisodeResult:
        """Episode ``index``, unguarded (``abort_mode=None``) or guarded with ``abort_mode``."""
        if abort_mode is not None and abort_mode not in ABORT_MODES:
            raise ValueError(f"abort_mode={abort_mode!r} must be None or one of {list(ABORT_MODES)}.")
        seed = self.config.episode_seed(index)
        mode, perturbation = self.config.perturbations.sample(np.random.default_rng(seed))
        ep = self._start(index, seed, abort_mode, perturbation)
        while ep.plan_frame < self.policy.n_frames and ep.tick < self.max_ticks:
            if abort_mode is not None:
                self._observe(ep)
            self._execute(ep, self._next_action(ep))
        return self._result(ep, mode, perturbation)

    # ----- one tick -------------------------------------------------------------------------------------------
    def _start(self, index: int, seed: int, abort_mode: str | None, perturbation: Perturbation) -> _Episode:
        cube = sample_cube_position(seed)
        self.scene.reset(cube)
        state = self.scene.state()
        self.policy.reset(state, cube, perturbation, seed)
        self.tracker.start(self.scene.cube_position())
        self.guard.reset()
        return _Episode(index, seed, abort_mode, cube, state.astype(np.float32))

    def _observe(self, ep: _Episode) -> None:
        frames = self.scene.render()
        start = time.perf_counter()
        self.guard.observe(frames)
        elapsed = (time.perf_counter() - start) * 1e3
        ep.encode_ms_sum += elapsed
        ep.encode_ms_max = max(ep.encode_ms_max, elapsed)

    def _next_action(self, ep: _Episode) -> np.ndarray:
        """(14,) this tick's action: the abort handling's, else the chunk's once the guard let it run."""
        if ep.queue:
            return ep.queue.popleft()
        if ep.chunk is None or ep.chunk_index >= self.config.n_action_steps:
            ep.chunk, ep.chunk_index = self.policy.plan_chunk(self.scene.state(), ep.plan_frame), 0
        if ep.abort_mode is not None and not ep.covered:
            decision = self.guard.check(ep.chunk[ep.chunk_index :])  # the rest of the chunk
            if decision.verdict == "abort":
                return self._abort(ep, decision)
            if decision.verdict == "pass":
                ep.covered = True
                self._record(ep, decision, "run")
        action = ep.chunk[ep.chunk_index]
        ep.chunk_index += 1
        ep.plan_frame += 1
        return action

    def _execute(self, ep: _Episode, action: np.ndarray) -> None:
        """Steps the scene with ``action`` (14,); a closure uses up the decision that covered it."""
        closes = bool(ep.last_action[RIGHT_GRIPPER] >= GRIPPER_CLOSE_THRESHOLD > action[RIGHT_GRIPPER])
        if ep.abort_mode is not None and self.log is not None:
            self.log.tick(action[list(self.guard.trigger.gripper_indices)].tolist(), closes)
        if closes:
            ep.closure_tick = ep.tick if ep.closure_tick is None else ep.closure_tick
            if ep.abort_mode is not None and not ep.covered:
                ep.unchecked_closures += 1
                logger.warning(
                    "episode %d tick %d: a closure ran without a passing decision", ep.index, ep.tick
                )
            ep.covered = False
        self.scene.step(action)
        self.tracker.update(self.scene.cube_position(), self.scene.contacts().n_fingers)
        ep.last_action = action
        ep.tick += 1

    # ----- vetoes ---------------------------------------------------------------------------------------------
    def _abort(self, ep: _Episode, decision: Decision) -> np.ndarray:
        """Applies the episode's abort mode to a veto; returns this tick's action."""
        hold = ep.last_action.copy()
        hold[RIGHT_GRIPPER] = max(hold[RIGHT_GRIPPER], GRIPPER_OPEN)
        if ep.abort_mode == "pause_resume":
            ep.queue.extend([hold] * self.pause_ticks)
            ep.covered = True
            what = f"pause {self.pause_ticks} ticks, then resume the vetoed chunk"
        elif ep.abort_mode == "replan" and ep.replans < self.config.replan_attempts:
            what = f"replan {self._replan(ep)}"
        else:
            ep.queue.extend([hold] * self.config.hold_steps)
            ep.chunk = None
            what = "hold" if ep.abort_mode == "hold" else "hold (replan attempts spent)"
        self._record(ep, decision, what)
        return self._next_action(ep)

    def _replan(self, ep: _Episode) -> str:
        """Plans a new grasp from the measured state under a fresh perturbation; returns its mode."""
        ep.replans += 1
        mode, perturbation = self.config.perturbations.sample(np.random.default_rng([ep.seed, ep.replans]))
        self.policy.reset(self.scene.state(), ep.cube, perturbation, ep.seed + ep.replans)
        ep.plan_frame, ep.chunk = 0, None
        return f"{ep.replans} ({mode})"

    def _record(self, ep: _Episode, decision: Decision, what: str) -> None:
        ep.decisions += 1
        ep.aborts += decision.verdict == "abort"
        ep.first_verdict = ep.first_verdict or decision.verdict
        if decision.p_fail is not None:
            ep.latencies_ms.append(decision.latency_ms)
        if self.log is not None:
            context = {"episode": ep.index, "seed": ep.seed, "abort_mode": ep.abort_mode, "outcome": what}
            self.log.write({**decision.to_dict(), **context, "source": "closed_loop"})

    # ----- outcome --------------------------------------------------------------------------------------------
    def _result(self, ep: _Episode, mode: str, perturbation: Perturbation) -> EpisodeResult:
        success, kind = False, NO_CLOSURE
        if ep.closure_tick is not None:
            try:
                outcome = self.tracker.judge(ep.closure_tick)
                success, kind = outcome.success, outcome.failure_kind
            except ValueError:  # the episode hit max_episode_s before its hold window
                kind = CUT_SHORT
        observed = ep.abort_mode is not None and ep.tick > 0
        if ep.abort_mode is not None and self.log is not None:
            context = {"episode": ep.index, "seed": ep.seed, "abort_mode": ep.abort_mode}
            self.log.end_episode(**context, success=bool(success), failure_kind=kind)
        return EpisodeResult(
            index=ep.index,
            seed=ep.seed,
            mode=mode,
            perturbation=perturbation.to_dict(),
            abort_mode=ep.abort_mode,
            success=bool(success),
            failure_kind=kind,
            closed=ep.closure_tick is not None,
            ticks=ep.tick,
            first_verdict=ep.first_verdict,
            decisions=ep.decisions,
            aborts=ep.aborts,
            replans=ep.replans,
            unchecked_closures=ep.unchecked_closures,
            latencies_ms=ep.latencies_ms,
            encode_ms_mean=ep.encode_ms_sum / ep.tick if observed else None,
            encode_ms_max=ep.encode_ms_max if observed else None,
        )


def _check_guard(guard: ContactGuard, scene: SceneConfig) -> None:
    """The guard was built for this scene: same control rate, cameras among the rendered ones, same actions."""
    if not math.isclose(guard.config.fps, scene.fps):
        raise ValueError(
            f"The guard runs at fps={guard.config.fps}, the scene at {scene.fps} (scene.action_repeat="
            f"{scene.action_repeat}): use the scene settings of the guard's training data."
        )
    missing = [k for k in guard.camera_keys if k.removeprefix(CAMERA_PREFIX) not in scene.cameras]
    if missing:
        raise ValueError(f"The guard needs camera(s) {missing}; the scene renders {list(scene.cameras)}.")
    if list(guard.action_names) != list(JOINT_NAMES):
        raise ValueError(
            f"The guard judges actions {guard.action_names}; the scene's are {list(JOINT_NAMES)}."
        )


# ----- metrics ----------------------------------------------------------------------------------------------------
def _rate(count: int, total: int) -> float | None:
    return count / total if total else None


def _outcome_counts(results: list[EpisodeResult]) -> dict[str, int]:
    return dict(Counter("success" if r.success else r.failure_kind for r in results))


def latency_stats(values: list[float]) -> dict[str, float | int | None]:
    """Mean, 95th percentile and max of decision latencies (ms), and how many there were."""
    if not values:
        return {"n": 0, "mean": None, "p95": None, "max": None}
    arr = np.asarray(values)
    return {
        "n": len(arr),
        "mean": float(arr.mean()),
        "p95": float(np.percentile(arr, 95)),
        "max": float(arr.max()),
    }


def mode_metrics(unguarded: list[EpisodeResult], guarded: list[EpisodeResult]) -> dict:
    """Closed-loop metrics of one abort mode from paired episodes (same index = same seed).

    An episode is *aborted* when the guard's first decision was a veto. Against the unguarded outcome of the
    same seed: failures prevented (aborted, unguarded failed), false aborts (aborted, unguarded succeeded),
    missed failures (passed, unguarded failed), correct passes. ``pause_resume`` also scores the vetoes
    against the outcome it recorded by resuming the vetoed chunk (the paper's protocol).
    """
    if [r.index for r in unguarded] != [r.index for r in guarded]:
        raise ValueError("unguarded and guarded episodes must pair up by index, in the same order.")
    ok_a = np.array([r.success for r in unguarded], dtype=bool)
    ok_b = np.array([r.success for r in guarded], dtype=bool)
    aborted = np.array([r.first_verdict == "abort" for r in guarded], dtype=bool)
    passed = np.array([r.first_verdict == "pass" for r in guarded], dtype=bool)
    prevented, false_aborts = int((aborted & ~ok_a).sum()), int((aborted & ok_a).sum())
    metrics = {
        "episodes": len(guarded),
        "success_rate_unguarded": float(ok_a.mean()),
        "success_rate_guarded": float(ok_b.mean()),
        "aborted_episodes": int(aborted.sum()),
        "undecided_episodes": int((~aborted & ~passed).sum()),
        "failures_prevented": prevented,
        "false_aborts": false_aborts,
        "missed_failures": int((passed & ~ok_a).sum()),
        "correct_passes": int((passed & ok_a).sum()),
        "prevention_rate": _rate(prevented, int((~ok_a).sum())),
        "false_abort_rate": _rate(false_aborts, int(ok_a.sum())),
        "outcomes_unguarded": _outcome_counts(unguarded),
        "outcomes_guarded": _outcome_counts(guarded),
        "outcomes_after_abort": _outcome_counts([r for r, a in zip(guarded, aborted, strict=True) if a]),
        "decisions": sum(r.decisions for r in guarded),
        "aborts": sum(r.aborts for r in guarded),
        "replans": sum(r.replans for r in guarded),
        "unchecked_closures": sum(r.unchecked_closures for r in guarded),
        "decision_latency_ms": latency_stats([x for r in guarded for x in r.latencies_ms]),
        "encode_ms_mean": _mean([r.encode_ms_mean for r in guarded]),
        "encode_ms_max": max((r.encode_ms_max or 0.0 for r in guarded), default=None),
    }
    if guarded and guarded[0].abort_mode == "pause_resume":
        metrics["failures_prevented_resumed"] = int((aborted & ~ok_b).sum())
        metrics["false_aborts_resumed"] = int((aborted & ok_b).sum())
        metrics["resumed_agrees_with_unguarded"] = _rate(
            int((aborted & (ok_a == ok_b)).sum()), int(aborted.sum())
        )
    return metrics


def _mean(values: list[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


# ----- the evaluation and its report ------------------------------------------------------------------------------
@dataclass
class ClosedLoopReport:
    """Everything one evaluation produced (``closed_loop.json``)."""

    config: dict
    guard: dict
    metrics: dict[str, dict]
    episodes: list[dict]
    decision_log: str
    seconds: float
    timelines: list[dict] = field(default_factory=list)
    """The timeline pictures: file (relative to the report), episode, abort_mode, label."""

    def to_markdown(self) -> str:
        """The Markdown report: one table row per abort mode, then the details that need words."""
        g = self.guard
        lines = [
            "# ContactGuard closed loop: scripted pick policy, with and without the guard",
            "",
            f"Guard `{g['dir']}`: tau={g['tau']:.4f}, k_pre={g['k_pre']}, K={g['horizon']}, fps={g['fps']}; "
            f"{self.config['n_episodes']} seeded episodes (seed {self.config['seed']}), {self.seconds:.0f} s. "
            f"Decision records: `{self.decision_log}`.",
            "",
            "| abort mode | success unguarded | success guarded | aborted | prevented | false aborts | missed "
            "| decisions | decision ms mean / p95 / max | encode ms / tick |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        lines += [_markdown_row(mode, m) for mode, m in self.metrics.items()]
        lines += [
            "",
            "Prevented, false aborts and missed are scored against the unguarded run of the same seed.",
        ]
        for mode, m in self.metrics.items():
            lines.append(
                f"- `{mode}`: outcomes guarded {m['outcomes_guarded']}, after an abort "
                f"{m['outcomes_after_abort']}; unchecked closures {m['unchecked_closures']}."
            )
            if "failures_prevented_resumed" in m:
                lines.append(
                    f"  Against the resumed chunks' own outcomes: prevented {m['failures_prevented_resumed']}, "
                    f"false aborts {m['false_aborts_resumed']}; resumed outcome = unguarded outcome in "
                    f"{_pct(m['resumed_agrees_with_unguarded'])} of aborted episodes."
                )
            if mode == "replan":
                lines.append(f"  Replans drawn: {m['replans']}.")
        lines += self._timelines_markdown()
        return "\n".join(lines) + "\n"

    def _timelines_markdown(self) -> list[str]:
        if not self.timelines:
            return []
        mode = self.timelines[0]["abort_mode"]
        lines = [
            "",
            f"## Timelines (`{mode}`)",
            "",
            f"Up to {self.config['timelines_per_kind']} episodes of each kind: P(fail) at each decision against "
            "tau (red crosses: vetoes), the executed gripper command against the trigger's threshold, the "
            "executed closures (green). `contactguard-timeline --log=decisions.jsonl` draws any episode.",
            "",
        ]
        for t in self.timelines:
            lines += [f"![episode {t['episode']}: {t['label']}]({t['file']})", ""]
        return lines


def _pct(value: float | None) -> str:
    return "n/a" if value is None else f"{100 * value:.0f} %"


def _ms(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.1f}"


def _markdown_row(mode: str, m: dict) -> str:
    lat = m["decision_latency_ms"]
    cells = [
        f"`{mode}`",
        _pct(m["success_rate_unguarded"]),
        _pct(m["success_rate_guarded"]),
        str(m["aborted_episodes"]),
        str(m["failures_prevented"]),
        str(m["false_aborts"]),
        str(m["missed_failures"]),
        str(m["decisions"]),
        f"{_ms(lat['mean'])} / {_ms(lat['p95'])} / {_ms(lat['max'])}",
        _ms(m["encode_ms_mean"]),
    ]
    return "| " + " | ".join(cells) + " |"


def plot_closed_loop(metrics: dict[str, dict], path: Path) -> Path:
    """Success rate with and without the guard, and the veto confusion counts, per abort mode."""
    fig = Figure(figsize=(8, 3.5))
    left, right = fig.subplots(1, 2)
    modes, x = list(metrics), np.arange(len(metrics))
    for offset, key, label in (
        (-0.2, "success_rate_unguarded", "unguarded"),
        (0.2, "success_rate_guarded", "guarded"),
    ):
        left.bar(x + offset, [metrics[m][key] for m in modes], width=0.4, label=label)
    left.set_xticks(x, modes)
    left.set(ylim=(0, 1), ylabel="success rate", title="Grasp success")
    left.legend(fontsize=8)
    keys = ("failures_prevented", "false_aborts", "missed_failures")
    for i, key in enumerate(keys):
        right.bar(
            x + (i - 1) * 0.27, [metrics[m][key] for m in modes], width=0.27, label=key.replace("_", " ")
        )
    right.set_xticks(x, modes)
    right.set(ylabel="episodes", title="Vetoes against the unguarded outcome")
    right.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def _episode_row(result: EpisodeResult) -> dict:
    row = asdict(result)
    row["latency_ms"] = latency_stats(row.pop("latencies_ms"))
    return row


def run_closed_loop(config: ClosedLoopConfig, guard: ContactGuard | None = None) -> ClosedLoopReport:
    """Runs every episode unguarded and under each abort mode, writes the report; returns it.

    ``guard`` defaults to ``ContactGuard.from_pretrained(config.guard_dir)``. Writes ``closed_loop.json``,
    ``closed_loop.md``, ``closed_loop.png``, ``decisions.jsonl`` and ``timeline_<episode>.png`` in
    ``output_dir``: first into a staging folder there, moved into place once all are written (an earlier
    run's files are replaced only then). Refuses an ``output_dir`` holding files it did not write
    (FileExistsError). On KeyboardInterrupt the staging folder is removed and the interrupt re-raised.
    """
    check_output_dir(config.output_dir)
    if config.num_threads is not None:
        torch.set_num_threads(config.num_threads)
    if guard is None:
        if config.guard_dir is None:
            raise ValueError("guard_dir is required: a guard directory (contactguard-fit) or a Hub repo id.")
        guard = ContactGuard.from_pretrained(
            config.guard_dir, device=config.device, latency_budget_ms=config.latency_budget_ms
        )
    config.output_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".closed_loop.partial-", dir=config.output_dir))
    final_log = config.output_dir / "decisions.jsonl"
    log = DecisionLog(staging / "decisions.jsonl", guard.trigger, guard.config.k_pre, final_path=final_log)
    try:
        report = _run_and_report(config, guard, log, staging)
        with _sigint_deferred():
            commit_outputs(staging, config.output_dir, [t["file"] for t in report.timelines])
    finally:
        log.abandon()
        shutil.rmtree(staging, ignore_errors=True)
    return report


def _run_and_report(
    config: ClosedLoopConfig, guard: ContactGuard, log: DecisionLog, staging: Path
) -> ClosedLoopReport:
    runner = ClosedLoopRunner(config, guard, log)
    start = time.perf_counter()
    results: dict[str | None, list[EpisodeResult]] = {None: [], **{m: [] for m in config.abort_modes}}
    logger.info(
        "running %d episodes, unguarded and %s; results go to %s once complete",
        config.n_episodes, ", ".join(config.abort_modes), config.output_dir,
    )  # fmt: skip
    for index in tqdm(range(config.n_episodes), desc="contactguard-closed-loop", unit="episode"):
        for abort_mode in results:
            results[abort_mode].append(runner.run(index, abort_mode))
    log.close()
    mode = config.abort_modes[0]
    timelines = closed_loop_timelines(log.path, results[None], results[mode], config.timelines_per_kind)
    paths = write_timelines(timelines, staging, fps=config.scene.fps)
    report = ClosedLoopReport(
        config=json.loads(json.dumps(asdict(config), default=str)),
        guard={**_guard_info(guard), "dir": str(config.guard_dir)},
        metrics={m: mode_metrics(results[None], results[m]) for m in config.abort_modes},
        episodes=[_episode_row(r) for rows in results.values() for r in rows],
        decision_log=str(log.final_path),
        seconds=time.perf_counter() - start,
        timelines=[
            {"file": path.name, "episode": t.episode, "abort_mode": mode, "label": t.label}
            for t, path in zip(timelines, paths, strict=True)
        ],
    )
    write_report(report, staging)
    return report


def episode_label(unguarded: EpisodeResult, guarded: EpisodeResult) -> str | None:
    """How the closed loop scores a guarded episode against the unguarded one of its seed (see
    ``mode_metrics``): ``prevented``, ``false abort``, ``missed``, ``correct pass``; None when undecided."""
    if guarded.first_verdict == "abort":
        return "false abort" if unguarded.success else "prevented"
    if guarded.first_verdict == "pass":
        return "correct pass" if unguarded.success else "missed"
    return None


def closed_loop_timelines(
    log_path: Path, unguarded: list[EpisodeResult], guarded: list[EpisodeResult], per_kind: int
) -> list[EpisodeTimeline]:
    """The guarded episodes to draw: the first ``per_kind`` of each kind, from the decision log."""
    chosen: dict[int, str] = {}
    for kind in TIMELINE_KINDS:
        labelled = [b.index for a, b in zip(unguarded, guarded, strict=True) if episode_label(a, b) == kind]
        chosen.update({index: kind for index in labelled[:per_kind]})
    if not chosen:
        return []
    mode = guarded[0].abort_mode
    by_index = {r.index: r for r in unguarded}
    timelines = [t for t in read_timelines(log_path) if t.abort_mode == mode and t.episode in chosen]
    for timeline in timelines:
        timeline.label = chosen[timeline.episode]
        reference = by_index[timeline.episode]
        unguarded_outcome = "held" if reference.success else f"failed ({reference.failure_kind})"
        timeline.note = f"unguarded run of the same seed: grasp {unguarded_outcome}"
    return sorted(timelines, key=lambda t: (TIMELINE_KINDS.index(t.label), t.episode))


# ----- the output folder --------------------------------------------------------------------------------------
def check_output_dir(output_dir: Path) -> None:
    """Refuses an existing folder with entries this command does not write (a user's files stay untouched)."""
    if not output_dir.exists():
        return
    if not output_dir.is_dir():
        raise FileExistsError(f"output_dir={output_dir} is a file, not a folder.")
    foreign = sorted(p.name for p in output_dir.iterdir() if not OWN_NAME.fullmatch(p.name))
    if foreign:
        shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
        raise FileExistsError(
            f"output_dir={output_dir} holds files contactguard-closed-loop did not write ({shown}); "
            "choose a new or empty folder, or one an earlier run of this command wrote."
        )


def commit_outputs(staging: Path, output_dir: Path, timelines: list[str]) -> None:
    """Moves a finished run's files from ``staging`` into ``output_dir`` (each move atomic, the Markdown
    report last); removes the timelines an earlier run listed in its closed_loop.json that this run did not
    draw."""
    previous = output_dir / "closed_loop.json"
    stale: set[str] = set()
    if previous.is_file():
        try:
            stale = {t["file"] for t in json.loads(previous.read_text()).get("timelines", [])}
        except (ValueError, KeyError, TypeError):
            stale = set()
    for name in [*timelines, *REPORT_FILES]:
        os.replace(staging / name, output_dir / name)
    for name in stale - set(timelines):
        if OWN_NAME.fullmatch(name) and name.startswith("timeline_"):
            (output_dir / name).unlink(missing_ok=True)


@contextmanager
def _sigint_deferred():
    """Ctrl-C waits until the block is done (the few renames that put a finished report in place)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    interrupted = []
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.append(True))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if interrupted:
            logger.warning("Ctrl-C while moving the finished report into place: finished that first.")


def _guard_info(guard: ContactGuard) -> dict:
    cfg = guard.config
    return {
        "tau": guard.tau,
        "k_pre": cfg.k_pre,
        "horizon": cfg.horizon,
        "fps": cfg.fps,
        "world_model_fingerprint": guard.fingerprint,
    }


def write_report(report: ClosedLoopReport, output_dir: Path) -> dict[str, Path]:
    """closed_loop.json, closed_loop.md and closed_loop.png in ``output_dir``; returns their paths."""
    paths = {kind: Path(output_dir) / f"closed_loop.{kind}" for kind in ("json", "md", "png")}
    paths["json"].write_text(json.dumps(asdict(report), indent=2) + "\n")
    paths["md"].write_text(report.to_markdown())
    plot_closed_loop(report.metrics, paths["png"])
    return paths
