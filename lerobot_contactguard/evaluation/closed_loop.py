"""The closed-loop report: lerobot-eval runs of a policy, unguarded and guarded, read and scored side by side.

A closed-loop comparison (``lerobot_contactguard.closed_loop`` runs it on the benchmark) is one lerobot-eval
run of the base policy and one of its guarded composition per abort mode, on the same seeds. Each run's folder
holds lerobot-eval's ``eval_info.json``, the benchmark env's ``outcomes.jsonl`` (one line per episode: seeds,
closure frame, outcome, failure kind) and, guarded, the guarded policy's ``decisions.jsonl`` (``DecisionLog``).
``read_run`` turns a folder into one ``EpisodeResult`` per episode; ``mode_metrics`` scores a guarded run
against the unguarded one episode by episode, with ``first_decision_tradeoff``: what any other tau would have
given on the same episodes, against ``OperatingTargets``. ``ClosedLoopReport`` writes closed_loop.json / .md /
.png, and ``timeline.py`` draws a few episodes (prevented, missed, false abort, correct pass) as
``timeline_<episode>.png``.

The report is written atomically: everything goes to a hidden staging folder inside ``output_dir`` and is
moved into place only once complete (``commit_outputs``), so an interrupted run (Ctrl-C) leaves the previous
results as they were. A non-empty ``output_dir`` holding files the closed loop does not write is refused.
"""

from __future__ import annotations

import json
import logging
import os
import re
import signal
import threading
from collections import Counter
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from lerobot_contactguard.evaluation.metrics import brier_score, roc_auc
from lerobot_contactguard.evaluation.timeline import (
    EpisodeTimeline,
    eval_successes,
    read_records,
    read_timelines,
)

logger = logging.getLogger(__name__)

NO_CLOSURE = "no_closure"
"""Failure kind of an episode in which the gripper never closed (every closure was vetoed)."""
CUT_SHORT = "cut_short"
"""Failure kind of an episode that ended (``max_episode_s``) before its closure could be judged."""
OUTCOME_LOG = "outcomes.jsonl"
DECISION_LOG = "decisions.jsonl"
EVAL_INFO = "eval_info.json"
RUNS_DIR, POLICIES_DIR = "runs", "policies"
"""Sub-folders of a report: one lerobot-eval run per policy, and the policy directories they ran."""
REPORT_FILES = ("closed_loop.json", "closed_loop.png", "closed_loop.md")
"""What a run writes besides its timelines and folders, in the order it moves them into place (the
Markdown last)."""
OWN_NAME = re.compile(r"(closed_loop\.(json|md|png)|timeline_\w+\.png|runs|policies|\.closed_loop\.\w+-\w+)")
"""Names of the entries of an output folder the closed loop wrote (a killed run's staging folder included)."""
TIMELINE_KINDS = ("prevented", "missed", "false abort", "correct pass")
UNGUARDED = "unguarded"
"""Name of the unguarded run's folder."""
LABEL_KEYS = {"false abort": "false_aborts", "prevented": "prevented", "missed": "missed_failures"}
BY_MODE_KEYS = (
    "episodes",
    "successes_unguarded",
    "false_aborts",
    "failures_unguarded",
    "prevented",
    "missed_failures",
)
"""Columns of ``by_perturbation_mode``: a count of episodes each (and then its ``first_decision_auc``)."""


@dataclass
class EpisodeResult:
    """One episode of one run, unguarded (``abort_mode`` None) or guarded with one abort mode.

    Attributes:
        index: episode number within the run; seed: lerobot-eval's env seed; episode_seed: the episode seed
            the env drew from it (cube pose, perturbation); mode: the perturbation mode drawn from it.
        abort_mode: None for the unguarded run.
        success, failure_kind: the judged outcome (failure kinds as the benchmark's, plus ``no_closure`` and
            ``cut_short``).
        closed: the gripper closed at least once. ticks: control ticks run.
        verdict: the guard's verdict on the episode's grasp: ``abort`` when it vetoed a closure before the
            first one executed (or none did), ``pass`` when the first closure ran with no veto before it, None
            when it made no decision.
        decisions, aborts: decisions (pass / abort; a re-sampled chunk's own verdicts excluded) and vetoes;
            replans: vetoes answered by running a re-sampled chunk (``replan``).
        unchecked_closures: closures executed without a passing decision, caught by the guarded policy's
            watchdog (should be 0).
        latencies_ms: wall time of every scored decision (rollout + probe, ms).
        first_p_fail: P(fail) of the guard's first scored decision on the grasp (before the first closure),
            or None; until then a guarded episode is the unguarded one, so it scores that episode's outcome.
    """

    index: int
    seed: int
    episode_seed: int
    mode: str | None
    abort_mode: str | None
    success: bool
    failure_kind: str | None
    closed: bool
    ticks: int
    verdict: str | None = None
    decisions: int = 0
    aborts: int = 0
    replans: int = 0
    unchecked_closures: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    first_p_fail: float | None = None


def read_run(
    run_dir: Path, abort_mode: str | None, mode_of: Callable[[int], str] | None = None
) -> list[EpisodeResult]:
    """The episodes of one lerobot-eval run folder (``eval_info.json``, ``outcomes.jsonl`` and, guarded,
    ``decisions.jsonl``), in the order they ran. ``mode_of(episode_seed)`` names each perturbation mode.

    Raises ValueError when the files disagree (episode counts, or a success lerobot-eval and the env's
    outcome log record differently).
    """
    run_dir = Path(run_dir)
    for name in (EVAL_INFO, OUTCOME_LOG):
        if not (run_dir / name).is_file():
            raise FileNotFoundError(
                f"{run_dir / name} not found: {run_dir} is not a finished closed-loop run."
            )
    successes = eval_successes(json.loads((run_dir / EVAL_INFO).read_text()))
    outcomes = read_records(run_dir / OUTCOME_LOG)
    if len(outcomes) != len(successes) or [o["success"] for o in outcomes] != successes:
        raise ValueError(
            f"{run_dir}: {EVAL_INFO} records {len(successes)} episodes, {OUTCOME_LOG} {len(outcomes)}, "
            "or their successes differ."
        )
    decisions: dict[int, list[dict]] = {}
    if abort_mode is not None:
        for record in read_records(run_dir / DECISION_LOG):
            if record.get("record", "decision") == "decision":
                decisions.setdefault(int(record["episode"]), []).append(record)
    return [
        _episode(index, row, abort_mode, decisions.get(index, []), mode_of)
        for index, row in enumerate(outcomes)
    ]


def _episode(
    index: int, row: dict, abort_mode: str | None, records: list[dict], mode_of: Callable[[int], str] | None
) -> EpisodeResult:
    closed = row["closure_frame"] is not None
    kind = row["failure_kind"] if row["judged"] else (CUT_SHORT if closed else NO_CLOSURE)
    own = [r for r in records if r.get("source") != "replan"]  # the plan's and the watchdog's decisions
    before = [r for r in own if not closed or r["tick"] <= row["closure_frame"]]  # on the first grasp
    verdicts = [r["verdict"] for r in before]
    verdict = "abort" if "abort" in verdicts else ("pass" if "pass" in verdicts else None)
    scored = [r["p_fail"] for r in before if r.get("p_fail") is not None]
    return EpisodeResult(
        index=index,
        seed=int(row["seed"]) if row["seed"] is not None else index,
        episode_seed=int(row["episode_seed"]),
        mode=mode_of(int(row["episode_seed"])) if mode_of else None,
        abort_mode=abort_mode,
        success=bool(row["success"]),
        failure_kind=None if row["success"] else kind,
        closed=closed,
        ticks=int(row["frames"]),
        verdict=verdict,
        decisions=len(own),
        aborts=sum(r["verdict"] == "abort" for r in own),
        replans=sum(r.get("outcome") == "replan" for r in own),
        unchecked_closures=sum(r.get("source") == "watchdog" for r in records),
        latencies_ms=[r["latency_ms"] for r in records if r.get("p_fail") is not None],
        first_p_fail=float(scored[0]) if scored else None,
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


def mode_metrics(
    unguarded: list[EpisodeResult],
    guarded: list[EpisodeResult],
    tau: float,
    targets: OperatingTargets | None = None,
) -> dict:
    """Closed-loop metrics of one abort mode from paired episodes (same index = same episode seed), the
    guard's ``tau`` and the ``targets`` (default ``OperatingTargets()``) its ``first_decision_tradeoff`` is
    read against.

    An episode is *aborted* when the guard vetoed a closure before the first one executed. Against the unguarded outcome of the
    same seed: failures prevented (aborted, unguarded failed), false aborts (aborted, unguarded succeeded),
    missed failures (passed, unguarded failed), correct passes. What the guarded run's outcomes come to, per
    episode against the unguarded one: ``successes_lost`` (unguarded succeeded, guarded did not: what the false
    aborts and anything else the guard changed cost) and ``failures_recovered`` (unguarded failed, guarded
    succeeded: a ``replan`` whose re-sample the guard passed, or a ``pause_resume`` that resumed into a
    success). ``pause_resume`` also scores the vetoes against the outcome it recorded by resuming the vetoed
    chunk (the paper's protocol).
    """
    if [r.episode_seed for r in unguarded] != [r.episode_seed for r in guarded]:
        raise ValueError("unguarded and guarded episodes must pair up by episode seed, in the same order.")
    failed, first = [not r.success for r in unguarded], [r.first_p_fail for r in guarded]
    ok_a = np.array([r.success for r in unguarded], dtype=bool)
    ok_b = np.array([r.success for r in guarded], dtype=bool)
    aborted = np.array([r.verdict == "abort" for r in guarded], dtype=bool)
    passed = np.array([r.verdict == "pass" for r in guarded], dtype=bool)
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
        "successes_lost": int((ok_a & ~ok_b).sum()),
        "failures_recovered": int((~ok_a & ok_b).sum()),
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
        "first_decision_auc": first_decision_auc(failed, first),
        "first_decision_tradeoff": first_decision_tradeoff(failed, first, tau, targets or OperatingTargets()),
        "by_perturbation_mode": by_perturbation_mode(unguarded, guarded),
    }
    if guarded and guarded[0].abort_mode == "pause_resume":
        metrics["failures_prevented_resumed"] = int((aborted & ~ok_b).sum())
        metrics["false_aborts_resumed"] = int((aborted & ok_b).sum())
        metrics["resumed_agrees_with_unguarded"] = _rate(
            int((aborted & (ok_a == ok_b)).sum()), int(aborted.sum())
        )
    return metrics


def by_perturbation_mode(unguarded: list[EpisodeResult], guarded: list[EpisodeResult]) -> dict[str, dict]:
    """Where the vetoes fall: per perturbation mode of the paired episodes (sorted; empty when the runs record
    no modes), its episodes, the unguarded run's successes and failures, the guarded run's false aborts,
    prevented and missed failures among them (``episode_label``), and how well the first decisions separate
    the outcomes within the mode (``first_decision_auc``'s AUC; None with one outcome only): a sample rich in
    a mode the guard reads poorly reads lower as a whole."""
    rows: dict[str, Counter] = {}
    firsts: dict[str, list[tuple[bool, float | None]]] = {}
    for a, g in zip(unguarded, guarded, strict=True):
        if a.mode is None:
            return {}
        row = rows.setdefault(a.mode, Counter())
        row["episodes"] += 1
        row["successes_unguarded" if a.success else "failures_unguarded"] += 1
        label = episode_label(a, g)
        if label in LABEL_KEYS:
            row[LABEL_KEYS[label]] += 1
        firsts.setdefault(a.mode, []).append((not a.success, g.first_p_fail))
    return {
        mode: {
            **{k: rows[mode][k] for k in BY_MODE_KEYS},
            "first_decision_auc": first_decision_auc(*zip(*firsts[mode], strict=True))["auc"],
        }
        for mode in sorted(rows)
    }


def _scored_first_decisions(
    failed: Sequence[bool], first_p_fail: Sequence[float | None]
) -> tuple[np.ndarray, np.ndarray]:
    """The episodes whose grasp got a scored first decision: unguarded failed (N,) bool, first P(fail) (N,)."""
    pairs = [(bool(f), float(p)) for f, p in zip(failed, first_p_fail, strict=True) if p is not None]
    return np.array([f for f, _ in pairs], dtype=bool), np.array([q for _, q in pairs], dtype=np.float64)


def first_decision_auc(failed: Sequence[bool], first_p_fail: Sequence[float | None]) -> dict:
    """How well the guard's first P(fail) on each episode's grasp (None: not scored, left out) separates the
    unguarded outcomes of the same episodes (``failed``): ROC AUC (None with one outcome only) and the Brier
    score of those P(fail) (None without any) over the ``episodes`` that had a scored decision."""
    y, p = _scored_first_decisions(failed, first_p_fail)
    auc = roc_auc(y.astype(np.int64), p) if 0 < y.sum() < len(y) else None
    brier = brier_score(y.astype(np.int64), p) if len(y) else None
    return {"auc": auc, "brier": brier, "episodes": len(y), "failures": int(y.sum())}


@dataclass
class OperatingTargets:
    """The operating point a closed loop is read against (``--targets.*``): a guard worth deploying prevents
    at least ``prevention`` of the failures and aborts at most ``false_abort_rate`` of the successes.

    Attributes:
        prevention: fraction of the unguarded run's failures to prevent. Default 0.6.
        false_abort_rate: fraction of the unguarded run's successes that may be aborted. Default 0.1.
    """

    prevention: float = 0.6
    false_abort_rate: float = 0.1

    def __post_init__(self) -> None:
        for name in ("prevention", "false_abort_rate"):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise ValueError(f"targets.{name}={value!r} must be a fraction in [0, 1].")


def first_decision_tradeoff(
    failed: Sequence[bool], first_p_fail: Sequence[float | None], tau: float, targets: OperatingTargets
) -> dict:
    """What any tau would have given on these episodes: the grasp vetoed when its first P(fail) exceeds it.

    ``failed[i]``: the unguarded run's episode i failed; ``first_p_fail[i]``: the guarded run's first scored
    P(fail) on that grasp (None: not scored, left out). Until that decision a guarded episode is the
    unguarded one, so each threshold's prevented and false aborts follow from these pairs alone. The curve is
    read off the run's own outcomes: it says what a threshold *can* reach with this guard's scores, never
    which to choose (tau comes from the validation split).

    Returns ``points`` (one per threshold, from 0.0 = veto every grasp up to the highest P(fail) = veto
    none; each with tau, prevented, false_aborts, prevention_rate, false_abort_rate), ``at_tau`` (the
    guard's own tau), ``best_within_false_aborts`` (the most prevention with a false-abort rate within
    ``targets.false_abort_rate``), ``fewest_false_aborts`` (the fewest false aborts that prevent at least
    ``targets.prevention``), ``meets_targets`` (some threshold does both), ``episodes``, ``failures``; the
    points and the three picks are empty / None without both outcomes among the scored episodes.
    """
    y, p = _scored_first_decisions(failed, first_p_fail)  # (N,), (N,)
    result = {"episodes": len(y), "failures": int(y.sum()), "targets": asdict(targets)}
    if y.all() or not y.any():
        return {**result, "points": [], "at_tau": None, "best_within_false_aborts": None,
                "fewest_false_aborts": None, "meets_targets": None}  # fmt: skip

    def point(threshold: float) -> dict:
        return {"tau": float(threshold), **operating_point(p > threshold, y)}

    points = [point(t) for t in [0.0, *np.unique(p)]]
    return {**result, "points": points, "at_tau": point(tau), **operating_picks(points, targets)}


def operating_point(veto: np.ndarray, failed: np.ndarray) -> dict:
    """Prevented and false aborts (counts and rates) of vetoing the grasps ``veto`` (N,) bool, against the
    unguarded outcomes ``failed`` (N,) bool, which hold both outcomes."""
    prevented, false_aborts = int((veto & failed).sum()), int((veto & ~failed).sum())
    return {
        "prevented": prevented,
        "false_aborts": false_aborts,
        "prevention_rate": prevented / int(failed.sum()),
        "false_abort_rate": false_aborts / int((~failed).sum()),
    }


def operating_picks(points: list[dict], targets: OperatingTargets) -> dict:
    """Of a trade-off's ``points`` (each an ``operating_point`` with its thresholds, among them one that vetoes
    nothing and one that vetoes every grasp): ``best_within_false_aborts`` (the most prevention within
    ``targets.false_abort_rate``; ties: the point listed last, i.e. the highest thresholds),
    ``fewest_false_aborts`` (the fewest false aborts that prevent at least ``targets.prevention``) and
    ``meets_targets`` (some point does both)."""
    within = [(i, q) for i, q in enumerate(points) if q["false_abort_rate"] <= targets.false_abort_rate]
    enough = [q for q in points if q["prevention_rate"] >= targets.prevention]
    best = max(within, key=lambda iq: (iq[1]["prevention_rate"], iq[0]))[1]
    fewest = min(enough, key=lambda q: (q["false_abort_rate"], -q["prevention_rate"]))
    return {
        "best_within_false_aborts": best,
        "fewest_false_aborts": fewest,
        "meets_targets": best["prevention_rate"] >= targets.prevention,
    }


def tradeoff_sentence(tradeoff: dict) -> str:
    """One Markdown sentence: the guard's tau, the two picks against the targets, and whether one tau meets
    both."""
    if tradeoff["at_tau"] is None:
        return "Any other tau: n/a (the scored first decisions have one outcome only)."
    t, at = tradeoff["targets"], tradeoff["at_tau"]
    best, fewest = tradeoff["best_within_false_aborts"], tradeoff["fewest_false_aborts"]
    verdict = "some tau meets both" if tradeoff["meets_targets"] else "no tau meets both"
    return (
        f"Any other tau, read off these first decisions (not a way to choose tau): at tau {at['tau']:.3f} "
        f"{_pct(at['prevention_rate'])} prevented with {_pct(at['false_abort_rate'])} false aborts; with false "
        f"aborts <= {_pct(t['false_abort_rate'])} at most {_pct(best['prevention_rate'])} prevented (tau "
        f"{best['tau']:.3f}); preventing >= {_pct(t['prevention'])} costs at least "
        f"{_pct(fewest['false_abort_rate'])} false aborts (tau {fewest['tau']:.3f}): {verdict}."
    )


# ----- the evaluation and its report ------------------------------------------------------------------------------
@dataclass
class ClosedLoopReport:
    """Everything one evaluation produced (``closed_loop.json``).

    Attributes:
        config: the closed loop's settings; guard: tau, k_pre, horizon, fps, fingerprint and directory.
        metrics: abort mode -> ``mode_metrics``; episodes: every run's ``EpisodeResult`` rows.
        runs: run name (``unguarded`` or an abort mode) -> its files relative to the report (``dir``,
            ``policy``, ``eval_info``, ``outcomes``, ``decisions``) and the lerobot-eval command it ran.
        seconds: wall time of the runs. timelines: the pictures (file, episode, abort_mode, label).
    """

    config: dict
    guard: dict
    metrics: dict[str, dict]
    episodes: list[dict]
    runs: dict[str, dict]
    seconds: float
    timelines: list[dict] = field(default_factory=list)

    def to_markdown(self) -> str:
        """The Markdown report: one table row per abort mode, then the details that need words."""
        g = self.guard
        lines = [
            "# ContactGuard closed loop: scripted pick policy, with and without the guard",
            "",
            f"Guard `{g['dir']}`: tau={g['tau']:.4f}, k_pre={g['k_pre']}, K={g['horizon']}, fps={g['fps']}; "
            f"{self.config['n_episodes']} seeded episodes (lerobot-eval seeds {self.config['seed']}.."
            f"{self.config['seed'] + self.config['n_episodes'] - 1}), {self.seconds:.0f} s. Every run is a "
            "`lerobot-eval` of a policy directory: the scripted policy (`contactguard_scripted`) unguarded, "
            "and composed with the guard (`contactguard_guarded`) once per abort mode.",
            "",
            "| abort mode | success unguarded | success guarded | aborted | prevented | false aborts | missed "
            "| decisions | decision ms mean / p95 / max |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        lines += [_markdown_row(mode, m) for mode, m in self.metrics.items()]
        lines += [
            "",
            "Prevented, false aborts and missed are scored against the unguarded run of the same seed.",
        ]
        for mode, m in self.metrics.items():
            first = m["first_decision_auc"]
            auc = "n/a" if first["auc"] is None else f"{first['auc']:.3f}"
            brier = "n/a" if first["brier"] is None else f"{first['brier']:.3f}"
            lines.append(
                f"- `{mode}`: outcomes guarded {m['outcomes_guarded']}, after an abort "
                f"{m['outcomes_after_abort']}; unchecked closures {m['unchecked_closures']}. The first P(fail) "
                f"on each grasp against the unguarded outcome of the same episode: AUC "
                f"{auc}, Brier score {brier} ({first['episodes']} episodes, {first['failures']} failures)."
            )
            lines.append(f"  {tradeoff_sentence(m['first_decision_tradeoff'])}")
            if "failures_prevented_resumed" in m:
                lines.append(
                    f"  Against the resumed chunks' own outcomes: prevented {m['failures_prevented_resumed']}, "
                    f"false aborts {m['false_aborts_resumed']}; resumed outcome = unguarded outcome in "
                    f"{_pct(m['resumed_agrees_with_unguarded'])} of aborted episodes."
                )
            successes = m["outcomes_unguarded"].get("success", 0)
            lines.append(
                f"  Episode by episode against the unguarded run: {m['failures_recovered']} of its "
                f"{m['episodes'] - successes} failures succeeded guarded, {m['successes_lost']} of its "
                f"{successes} successes did not."
            )
            if mode == "replan":
                lines.append(f"  Re-sampled chunks judged: {m['replans']}.")
        lines += self._by_mode_markdown()
        lines += self._runs_markdown()
        lines += self._timelines_markdown()
        return "\n".join(lines) + "\n"

    def _by_mode_markdown(self) -> list[str]:
        lines = []
        for mode, m in self.metrics.items():
            rows = m.get("by_perturbation_mode") or {}
            if not rows:
                continue
            lines += [
                "",
                f"## Where the vetoes fall (`{mode}`), by perturbation mode",
                "",
                "Each row: the episodes whose drawn perturbation is that mode; false aborts among the unguarded "
                "run's successes, prevented and missed among its failures; the first decisions' AUC within the "
                "mode (n/a: one outcome only).",
                "",
                "| perturbation mode | episodes | successes unguarded | false aborts | failures unguarded "
                "| prevented | missed | first-decision AUC |",
                "|---|---|---|---|---|---|---|---|",
            ]
            lines += [
                f"| {name} | " + " | ".join(str(row[k]) for k in BY_MODE_KEYS) + f" | {_auc(row)} |"
                for name, row in rows.items()
            ]
        return lines

    def _runs_markdown(self) -> list[str]:
        lines = [
            "",
            "## Runs",
            "",
            "| run | policy | eval_info | outcomes | decisions |",
            "|---|---|---|---|---|",
        ]
        for name, run in self.runs.items():
            cells = [f"`{name}`"] + [
                f"[{Path(run[key]).name}]({run[key]})" if run.get(key) else "-"
                for key in ("policy", "eval_info", "outcomes", "decisions")
            ]
            lines.append("| " + " | ".join(cells) + " |")
        first = next(iter(self.runs.values()), None)
        if first is not None:
            lines += ["", "Each run is, for example (the unguarded one):", "", "```", first["command"], "```"]
        return lines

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
            f"executed closures (green). `contactguard-timeline --log={RUNS_DIR}/{mode}/{DECISION_LOG}` draws any "
            "episode.",
            "",
        ]
        for t in self.timelines:
            lines += [f"![episode {t['episode']}: {t['label']}]({t['file']})", ""]
        return lines


def _pct(value: float | None) -> str:
    return "n/a" if value is None else f"{100 * value:.0f} %"


def _auc(row: dict) -> str:
    value = row["first_decision_auc"]
    return "n/a" if value is None else f"{value:.3f}"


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
    ]
    return "| " + " | ".join(cells) + " |"


def plot_closed_loop(metrics: dict[str, dict], path: Path) -> Path:
    """Success rate with and without the guard, the veto confusion counts per abort mode, and every tau's
    prevention against its false aborts on the first decisions (the targets' corner shaded)."""
    fig = Figure(figsize=(12, 3.5))
    left, right, curve = fig.subplots(1, 3)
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
    _plot_tradeoff(curve, metrics)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def _plot_tradeoff(ax, metrics: dict[str, dict]) -> None:
    """Prevention rate against false-abort rate at every tau on each mode's first decisions."""
    for mode, m in metrics.items():
        tradeoff = m["first_decision_tradeoff"]
        if not tradeoff["points"]:
            continue
        targets = tradeoff["targets"]
        points = sorted(tradeoff["points"], key=lambda q: (q["false_abort_rate"], q["prevention_rate"]))
        line = ax.step(
            [q["false_abort_rate"] for q in points], [q["prevention_rate"] for q in points], where="post",
            label=f"{mode}: any tau",
        )[0]  # fmt: skip
        at = tradeoff["at_tau"]
        ax.plot(
            at["false_abort_rate"], at["prevention_rate"], "o", color=line.get_color(), label=f"{mode}: tau"
        )
    if ax.lines:
        ax.fill_between([0, targets["false_abort_rate"]], targets["prevention"], 1, color="green", alpha=0.15,
                        label="targets")  # fmt: skip
        ax.legend(fontsize=8, loc="lower right")
    ax.set(xlim=(-0.02, 1.02), ylim=(0, 1.02), xlabel="false-abort rate", ylabel="prevention rate",
           title="First decisions at any tau")  # fmt: skip


def _episode_row(result: EpisodeResult) -> dict:
    row = asdict(result)
    row["latency_ms"] = latency_stats(row.pop("latencies_ms"))
    return row


def episode_label(unguarded: EpisodeResult, guarded: EpisodeResult) -> str | None:
    """How the closed loop scores a guarded episode against the unguarded one of its seed (see
    ``mode_metrics``): ``prevented``, ``false abort``, ``missed``, ``correct pass``; None when undecided."""
    if guarded.verdict == "abort":
        return "false abort" if unguarded.success else "prevented"
    if guarded.verdict == "pass":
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
    by_index = {r.index: r for r in unguarded}
    outcomes = {r.index: r for r in guarded}
    timelines = [t for t in read_timelines(log_path) if t.episode in chosen]
    for timeline in timelines:
        timeline.label = chosen[timeline.episode]
        timeline.success = outcomes[timeline.episode].success
        timeline.failure_kind = outcomes[timeline.episode].failure_kind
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
    """Moves a finished run's files from ``staging`` into ``output_dir`` (the run and policy folders, the
    timelines, the Markdown report last; each move atomic, an earlier run's folder moved aside first and
    deleted after); removes the timelines an earlier run listed in its closed_loop.json that this one did
    not draw."""
    previous = output_dir / "closed_loop.json"
    stale: set[str] = set()
    if previous.is_file():
        try:
            stale = {t["file"] for t in json.loads(previous.read_text()).get("timelines", [])}
        except (ValueError, KeyError, TypeError):
            stale = set()
    for name in (RUNS_DIR, POLICIES_DIR):
        old = output_dir / name
        if old.exists():
            os.replace(old, staging / f".previous-{name}")
        os.replace(staging / name, old)
    for name in [*timelines, *REPORT_FILES]:
        os.replace(staging / name, output_dir / name)
    for name in stale - set(timelines):
        if OWN_NAME.fullmatch(name) and name.startswith("timeline_"):
            (output_dir / name).unlink(missing_ok=True)


@contextmanager
def sigint_deferred():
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


def write_report(report: ClosedLoopReport, output_dir: Path) -> dict[str, Path]:
    """closed_loop.json, closed_loop.md and closed_loop.png in ``output_dir``; returns their paths."""
    paths = {kind: Path(output_dir) / f"closed_loop.{kind}" for kind in ("json", "md", "png")}
    paths["json"].write_text(json.dumps(asdict(report), indent=2) + "\n")
    paths["md"].write_text(report.to_markdown())
    plot_closed_loop(report.metrics, paths["png"])
    return paths
