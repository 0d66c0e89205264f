"""One picture per guarded episode, from a decision log (``DecisionLog``'s JSON lines).

The log of ``lerobot-rollout`` / ``lerobot-eval`` with a ``contactguard_guarded`` policy (``--policy.decision_log``)
and the ``decisions.jsonl`` of ``contactguard-closed-loop`` hold the same records: ``decision`` lines (tick,
P(fail), tau, verdict, closure offset, ...) and, per episode, an ``episode`` line with the executed gripper
command of every tick and the ticks at which it closed. ``plot_timeline`` draws an episode: P(fail) at each
decision against tau, aborts, the gripper command against the trigger's threshold, the executed closures,
and the outcome when the runner knew it (the closed loop) or was told it (``lerobot-eval``'s
``eval_info.json``, see ``apply_eval_info``).

Logs written before episode records existed still plot: episodes are split where the tick goes back, and the
gripper panel is left out.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

OUTCOME_COLORS = {
    "prevented": "#2ca02c",
    "correct pass": "#2ca02c",
    "missed": "#d62728",
    "false abort": "#ff7f0e",
}


@dataclass
class EpisodeTimeline:
    """The records of one episode (of one abort mode, in the closed loop).

    Attributes:
        episode: the runner's episode index; abort_mode: the guarded run's abort mode (None: not recorded).
        decisions: its decision records, in order.
        ticks: control ticks run (None: no episode record).
        gripper: per gripper, the executed command of every tick (robot units); [] without an episode record.
        gripper_names, close_threshold, closed_below: the trigger, when recorded.
        closures: ticks at which an executed command closed a gripper.
        success, failure_kind: the outcome, when the runner knew it.
        label: how the closed loop scores the episode (``prevented``, ``missed``, ``false abort``,
            ``correct pass``), or None.
        note: a line of extra context for the title (e.g. the unguarded outcome of the same seed).
    """

    episode: int
    abort_mode: str | None = None
    decisions: list[dict[str, Any]] = field(default_factory=list)
    ticks: int | None = None
    gripper: list[list[float]] = field(default_factory=list)
    gripper_names: list[str] = field(default_factory=list)
    close_threshold: float | None = None
    closed_below: bool = True
    closures: list[int] = field(default_factory=list)
    success: bool | None = None
    failure_kind: str | None = None
    label: str | None = None
    note: str | None = None

    @property
    def aborts(self) -> int:
        return sum(d["verdict"] == "abort" for d in self.decisions)

    def outcome_text(self) -> str:
        if self.success is None:
            return "outcome not recorded"
        return "grasp held" if self.success else f"grasp failed ({self.failure_kind})"


def read_records(path: str | Path) -> list[dict[str, Any]]:
    """Every JSON line of a decision log; names the line that is not JSON."""
    records = []
    for number, line in enumerate(Path(path).read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}:{number} is not a JSON line of a decision log: {err}") from err
    return records


def read_timelines(path: str | Path) -> list[EpisodeTimeline]:
    """The episodes of a decision log, in the order they ran (those with decisions or an episode record)."""
    timelines: dict[tuple[int, str | None], EpisodeTimeline] = {}
    inferred, last_tick = 0, None
    for record in read_records(path):
        kind = record.get("record", "decision")
        if kind == "decision":
            if "episode" not in record:  # an older log: a new episode where the tick goes back
                if last_tick is not None and record["tick"] < last_tick:
                    inferred += 1
                last_tick = record["tick"]
            episode = int(record.get("episode", inferred))
            key = (episode, record.get("abort_mode"))
            timelines.setdefault(key, EpisodeTimeline(episode, key[1])).decisions.append(record)
        elif kind == "episode":
            key = (int(record["episode"]), record.get("abort_mode"))
            timeline = timelines.setdefault(key, EpisodeTimeline(*key))
            timeline.ticks = record["ticks"]
            timeline.gripper = record.get("gripper", [])
            timeline.gripper_names = record.get("gripper_names") or []
            timeline.close_threshold = record.get("close_threshold")
            timeline.closed_below = record.get("closed_below", True)
            timeline.closures = record.get("closures", [])
            timeline.success = record.get("success")
            timeline.failure_kind = record.get("failure_kind")
    return list(timelines.values())


def run_summary(path: str | Path) -> dict[str, Any] | None:
    """The log's last summary record, or None."""
    summaries = [r for r in read_records(path) if r.get("record") == "summary"]
    return summaries[-1] if summaries else None


def eval_successes(eval_info: dict[str, Any]) -> list[bool]:
    """Per-episode success from lerobot-eval's ``eval_info.json`` (its ``per_task`` metrics in order, or a
    ``per_episode`` list)."""
    if "per_episode" in eval_info:
        return [bool(e["success"]) for e in eval_info["per_episode"]]
    return [bool(s) for task in eval_info.get("per_task", []) for s in task["metrics"]["successes"]]


def apply_eval_info(timelines: list[EpisodeTimeline], eval_info: dict[str, Any]) -> None:
    """Sets each episode's outcome from lerobot-eval's result (episode i of the log = episode i of the eval:
    ``--eval.batch_size=1``, one task)."""
    successes = eval_successes(eval_info)
    for timeline in timelines:
        if timeline.success is None and timeline.episode < len(successes):
            timeline.success = successes[timeline.episode]
            timeline.failure_kind = None if timeline.success else "lerobot-eval: no success"


def plot_timeline(timeline: EpisodeTimeline, path: str | Path, fps: float | None = None) -> Path:
    """P(fail) at each decision against tau (top) and the gripper command (bottom) over the episode's ticks;
    executed closures as green lines, vetoes as red crosses. Returns ``path`` (PNG)."""
    has_gripper = bool(timeline.gripper)
    fig = Figure(figsize=(11, 5.2 if has_gripper else 3.4))
    if has_gripper:
        top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=[3, 2])
    else:
        top, bottom = fig.subplots(1, 1), None
    _plot_decisions(top, timeline)
    if bottom is not None:
        _plot_gripper(bottom, timeline)
    for axis in (top, bottom):
        if axis is None:
            continue
        for i, tick in enumerate(timeline.closures):
            axis.axvline(
                tick, color="#2ca02c", lw=1.2, ls="-", alpha=0.8, label="executed closure" if i == 0 else None
            )
    last = bottom if bottom is not None else top
    last.set_xlabel("control tick" + (f" ({fps:g} per second)" if fps else ""))
    if timeline.ticks:
        last.set_xlim(0, timeline.ticks)
    for axis in (top, bottom):
        if axis is not None and axis.get_legend_handles_labels()[0]:
            axis.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, borderaxespad=0)
    fig.suptitle(_title(timeline), fontsize=10, color=OUTCOME_COLORS.get(timeline.label or "", "black"))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return Path(path)


def _plot_decisions(axis: Any, timeline: EpisodeTimeline) -> None:
    decisions = timeline.decisions
    taus = sorted({d["tau"] for d in decisions})
    for i, tau in enumerate(taus):
        axis.axhline(tau, color="0.35", ls="--", lw=1.2, label=f"tau = {tau:.3g}" if i < 3 else None)
    for verdict, color, marker, label in (
        ("pass", "#1f77b4", "o", "P(fail), passed"),
        ("abort", "#d62728", "X", "P(fail), vetoed"),
    ):
        scored = [d for d in decisions if d["verdict"] == verdict and d.get("p_fail") is not None]
        if scored:
            axis.scatter(
                [d["tick"] for d in scored], [d["p_fail"] for d in scored], c=color, marker=marker, s=36,
                zorder=3, label=f"{label} ({len(scored)})",
            )  # fmt: skip
    planned = [d for d in decisions if d.get("p_fail") is not None and d.get("closure_offset") is not None]
    if planned:  # from each decision to the closure it judged (the closure offset)
        axis.hlines(
            [d["p_fail"] for d in planned], [d["tick"] for d in planned],
            [d["tick"] + d["closure_offset"] for d in planned], colors="0.6", lw=1, label="to the planned closure",
        )  # fmt: skip
        axis.scatter(
            [d["tick"] + d["closure_offset"] for d in planned], [d["p_fail"] for d in planned], c="0.6",
            marker="|", s=60,
        )  # fmt: skip
    unscored = [d for d in decisions if d.get("p_fail") is None]  # fail-safe decisions of the watchdog
    if unscored:
        axis.scatter(
            [d["tick"] for d in unscored], [1.02] * len(unscored), c="#ff7f0e", marker="v", s=36, zorder=3,
            label=f"fail-safe, unscored ({len(unscored)})",
        )  # fmt: skip
    if not decisions:
        axis.text(0.5, 0.5, "no decision in this episode", ha="center", va="center", transform=axis.transAxes)
    axis.set_ylim(-0.03, 1.08)
    axis.set_ylabel("P(fail)")
    axis.grid(alpha=0.3)


def _plot_gripper(axis: Any, timeline: EpisodeTimeline) -> None:
    names = timeline.gripper_names or [f"gripper {i}" for i in range(len(timeline.gripper))]
    for values, name in zip(timeline.gripper, names, strict=False):
        axis.plot(range(len(values)), values, lw=1.3, label=f"{name} command")
    if timeline.close_threshold is not None:
        side = "below" if timeline.closed_below else "above"
        axis.axhline(
            timeline.close_threshold,
            color="0.35",
            ls=":",
            lw=1.2,
            label=f"closed {side} {timeline.close_threshold:g}",
        )
    vetoes = sorted({d["tick"] for d in timeline.decisions if d["verdict"] == "abort"})
    many = len(vetoes) > 20  # a veto every few ticks (``hold``): faint lines, else dashed ones
    for i, tick in enumerate(vetoes):
        axis.axvline(
            tick, color="#d62728", lw=0.6 if many else 1, ls="-" if many else "--", alpha=0.2 if many else 0.7,
            label=(f"veto ({len(vetoes)} ticks)" if many else "veto") if i == 0 else None,
        )  # fmt: skip
    values = [v for series in timeline.gripper for v in series]
    if timeline.close_threshold is not None:
        values.append(timeline.close_threshold)
    low, high = min(values), max(values)
    pad = 0.08 * (high - low or 1.0)
    axis.set_ylim(low - pad, high + pad)
    axis.set_ylabel("gripper command")
    axis.grid(alpha=0.3)


def _title(timeline: EpisodeTimeline) -> str:
    mode = f" ({timeline.abort_mode})" if timeline.abort_mode else ""
    head = f"Episode {timeline.episode}{mode}"
    if timeline.label:
        head += f": {timeline.label}"
    n = len(timeline.decisions)
    counts = f"{n} decision{'s' if n != 1 else ''}, {timeline.aborts} vetoed"
    lines = [f"{head} | {counts} | {timeline.outcome_text()}"]
    if timeline.note:
        lines.append(timeline.note)
    return "\n".join(lines)


def write_timelines(
    timelines: list[EpisodeTimeline], output_dir: str | Path, fps: float | None = None
) -> list[Path]:
    """``timeline_<episode>.png`` per episode in ``output_dir`` (``timeline_<episode>_<abort mode>.png`` when
    the same episode ran under several abort modes); returns the paths."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    episodes = [t.episode for t in timelines]
    paths = []
    for timeline in timelines:
        suffix = f"_{timeline.abort_mode}" if episodes.count(timeline.episode) > 1 else ""
        paths.append(plot_timeline(timeline, output_dir / f"timeline_{timeline.episode}{suffix}.png", fps))
    return paths
