"""DecisionLog: the JSON-lines record of a guarded run (what ``contactguard-timeline`` draws).

Three kinds of line, each with a ``record`` key:

- ``decision``: one per decision (pass, abort, fail-safe): a Decision's fields (``tick`` is the tick of the
  episode), the runner's context (``outcome``, ``source``, ``abort_mode``) and ``episode``.
- ``episode``: one per episode that ran at least one tick, written when it ends: ``episode``, ``ticks``, the
  executed gripper command of every tick (``gripper``: one list per gripper, robot units), the ticks at which
  an executed command closed a gripper (``closures``), the trigger's threshold and direction, and whatever the
  runner knows about the outcome (``success``, ``failure_kind``).
- ``summary``: the last line, the run's counts and decision latencies.
"""

import json
import logging
import time
from pathlib import Path
from typing import Any

from lerobot_contactguard.robots.trigger import GripperTrigger

logger = logging.getLogger(__name__)


def describe_trigger(trigger: GripperTrigger, k_pre: int | None = None) -> str:
    """``preset piper, threshold 50.0 on gripper.pos (closed below, hysteresis 5.0), k_pre 15``."""
    names = ", ".join(trigger.gripper_names or [f"action[{i}]" for i in trigger.gripper_indices])
    direction = "below" if trigger.closed_below else "above"
    text = (
        f"preset {trigger.preset}, threshold {trigger.close_threshold:g} on {names} "
        f"(closed {direction}, hysteresis {trigger.hysteresis:g})"
    )
    return text if k_pre is None else f"{text}, k_pre {k_pre}"


class DecisionLog:
    """JSON lines, one per decision (pass, abort, fail-safe), one per episode, and the end-of-run summary.

    Keeps running counts and the current episode's gripper trace only (one value per gripper and tick), so
    memory stays flat over long runs.

    Args:
        path: the JSON-lines file; None: ``outputs/contactguard/decisions_<time>.jsonl``.
        trigger: the guard's trigger (its threshold goes into episode records and the 0-decision warning).
        k_pre: the guard's k_pre, for the 0-decision warning.
        episode_context: fields every decision and episode record gets (e.g. ``{"abort_mode": "hold"}``).
    """

    def __init__(
        self,
        path: str | Path | None,
        trigger: GripperTrigger | None = None,
        k_pre: int | None = None,
        episode_context: dict[str, Any] | None = None,
    ):
        stamp = time.strftime("%Y%m%d_%H%M%S")
        self.path = Path(path) if path else Path("outputs/contactguard") / f"decisions_{stamp}.jsonl"
        self.trigger, self.k_pre = trigger, k_pre
        self.episode_context = dict(episode_context or {})
        self._file = None
        self.decisions = self.aborts = self.fail_safe = self.ticks = 0
        self.episode = 0  # index of the current episode (episodes that ran ticks)
        self._latency_sum = self._latency_max = 0.0
        self._gripper: list[list[float]] = []  # this episode: per tick, the executed gripper command(s)
        self._closures: list[int] = []
        self._unsummarised = False  # something was recorded since the last summary

    def write(self, record: dict[str, Any]) -> None:
        """Appends one decision record (a Decision's fields plus the guarded policy's context)."""
        self.decisions += 1
        self.aborts += record["verdict"] == "abort"
        self.fail_safe += bool(record["fail_safe"])
        self._latency_sum += record["latency_ms"]
        self._latency_max = max(self._latency_max, record["latency_ms"])
        self._unsummarised = True
        self._append({"record": "decision", "episode": self.episode, **self.episode_context, **record})

    def tick(self, gripper: list[float], closed: bool) -> None:
        """One executed action: its gripper command(s) (robot units); ``closed``: it closed a gripper."""
        if closed:
            self._closures.append(len(self._gripper))
        self._gripper.append([round(float(v), 4) for v in gripper])
        self.ticks += 1
        self._unsummarised = True

    def end_episode(self, **context: Any) -> None:
        """Writes the episode record (when the episode ran ticks) and starts the next episode.

        ``context``: what the runner knows (``episode``, ``abort_mode``, ``success``, ``failure_kind``...).
        """
        if not self._gripper:
            return
        record: dict[str, Any] = {
            "record": "episode",
            "episode": self.episode,
            "ticks": len(self._gripper),
            "gripper": [list(values) for values in zip(*self._gripper, strict=True)],
            "closures": self._closures,
        }
        if self.trigger is not None:
            record["gripper_names"] = list(self.trigger.gripper_names or [])
            record["close_threshold"] = self.trigger.close_threshold
            record["closed_below"] = self.trigger.closed_below
        self._append(record | self.episode_context | context)
        self._gripper, self._closures = [], []
        self.episode += 1

    def _append(self, record: dict[str, Any]) -> None:
        try:
            if self._file is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._file = self.path.open("a")
            self._file.write(json.dumps(record) + "\n")
            self._file.flush()
        except OSError as err:  # a full disk must not stop the robot
            logger.warning("ContactGuard: could not write %s: %s", self.path, err)

    def summary(self) -> dict[str, Any]:
        """Decisions, aborts, fail-safe decisions, ticks, mean and worst decision latency (ms)."""
        mean = self._latency_sum / self.decisions if self.decisions else None
        return {
            "decisions": self.decisions,
            "aborts": self.aborts,
            "fail_safe": self.fail_safe,
            "ticks": self.ticks,
            "mean_latency_ms": mean,
            "max_latency_ms": self._latency_max if self.decisions else None,
            "log": str(self.path),
        }

    def no_decision_message(self) -> str:
        """Why a run that ticked has no decision, with the trigger to check."""
        trigger = "" if self.trigger is None else f" ({describe_trigger(self.trigger, self.k_pre)})"
        return (
            f"ContactGuard: 0 decisions in {self.ticks} ticks: no planned closure reached the trigger{trigger}; "
            "if the policy did grasp, the trigger does not match its gripper commands."
        )

    def close(self) -> None:
        """Ends the episode, writes the summary record, logs the one-line summary (idempotent)."""
        self.end_episode()
        if not self._unsummarised:
            return
        self._unsummarised = False
        s = self.summary()
        self._append({"record": "summary", **s})
        if self._file is not None:
            self._file.close()
            self._file = None
        if s["decisions"] == 0:
            logger.warning(self.no_decision_message())
            return
        mean = "n/a" if s["mean_latency_ms"] is None else f"{s['mean_latency_ms']:.2f} ms"
        worst = "n/a" if s["max_latency_ms"] is None else f"{s['max_latency_ms']:.2f} ms"
        logger.info(
            "ContactGuard summary: %d decisions, %d aborts (%d fail-safe), decision latency mean %s, worst %s; "
            "log %s",
            s["decisions"], s["aborts"], s["fail_safe"], mean, worst, s["log"],
        )  # fmt: skip
