"""The guard's decisions in lerobot's Rerun viewer, next to the robot's cameras.

``lerobot-rollout --display_data=true`` (and lerobot-record, lerobot-teleoperate) call lerobot's
``init_visualization("rerun")``, whose ``init_rerun`` runs ``rr.init(...)`` and spawns or connects a viewer:
from then on the process has an active Rerun recording, which lerobot's ``log_rerun_data`` logs the
cameras and joints to. ``RerunDecisionView`` logs each decision to that same recording, under
``contactguard/``:

- ``contactguard/p_fail/score`` (P(fail), points), ``contactguard/p_fail/tau`` (the threshold, a line) and
  ``contactguard/p_fail/abort`` (a red cross at each veto): one plot;
- ``contactguard/verdict``: a text line per decision, the verdict and its reason (WARN for a veto);
- ``contactguard/closure_offset`` (steps to the planned closure) and ``contactguard/latency_ms``.

Visualization is "on" exactly when lerobot's code would log: ``rerun`` has been imported by someone and has a
current recording. Nothing is imported otherwise (the check is a ``sys.modules`` lookup). lerobot sends a
blueprint that lists only its own views, so once it has, the view sends that blueprint again with a column of
the guard's views beside it. A failure to log is logged once as a warning and switches the view off: it
never reaches the control loop.
"""

import logging
import sys
from typing import Any

logger = logging.getLogger(__name__)

ROOT = "contactguard"
PLOT = f"{ROOT}/p_fail"
ENTITIES = {
    "p_fail": f"{PLOT}/score",
    "tau": f"{PLOT}/tau",
    "abort": f"{PLOT}/abort",
    "verdict": f"{ROOT}/verdict",
    "closure_offset": f"{ROOT}/closure_offset",
    "latency_ms": f"{ROOT}/latency_ms",
}
"""What is logged, by entity path."""


def active_recording() -> Any | None:
    """The Rerun recording lerobot's visualization logs to, or None (visualization off; imports nothing)."""
    rr = sys.modules.get("rerun")
    if rr is None or not hasattr(rr, "get_data_recording"):
        return None
    return rr.get_data_recording()


class RerunDecisionView:
    """Logs decision records to the active Rerun recording; does nothing when there is none."""

    def __init__(self) -> None:
        self.enabled = True
        self.logged = 0
        self._styled: set[str] = set()  # recording ids whose series styles were sent
        self._extended: Any = None  # the lerobot blueprint the guard's views were last added to

    def log(self, record: dict[str, Any]) -> None:
        """One decision record (a Decision's fields + ``outcome``); never raises."""
        if not self.enabled:
            return
        try:
            recording = active_recording()
            if recording is None:
                return
            self._log(sys.modules["rerun"], recording, record)
            self.logged += 1
        except Exception as err:  # the viewer is a convenience: the robot goes on without it
            self.enabled = False
            logger.warning(
                "ContactGuard: logging to the Rerun viewer failed (%s: %s); not logging there any more.",
                type(err).__name__, err,
            )  # fmt: skip

    def _log(self, rr: Any, recording: Any, record: dict[str, Any]) -> None:
        self._style(rr, recording)
        p_fail, tau, verdict = record.get("p_fail"), record["tau"], record["verdict"]
        abort = verdict == "abort"
        if p_fail is not None:
            rr.log(ENTITIES["p_fail"], rr.Scalars(p_fail), recording=recording)
        rr.log(ENTITIES["tau"], rr.Scalars(tau), recording=recording)
        if abort:
            rr.log(ENTITIES["abort"], rr.Scalars(1.0 if p_fail is None else p_fail), recording=recording)
        text = f"tick {record['tick']}: {verdict}"
        if record.get("outcome"):
            text += f" -> {record['outcome']}"
        text += f" ({record['reason']})"
        level = "WARN" if abort or record.get("fail_safe") else "INFO"
        rr.log(ENTITIES["verdict"], rr.TextLog(text, level=level), recording=recording)
        if record.get("closure_offset") is not None:
            rr.log(ENTITIES["closure_offset"], rr.Scalars(record["closure_offset"]), recording=recording)
        rr.log(ENTITIES["latency_ms"], rr.Scalars(record["latency_ms"]), recording=recording)
        self._extend_blueprint(recording)

    def _style(self, rr: Any, recording: Any) -> None:
        """Series names, colours and markers, once per recording (static)."""
        key = str(rr.get_recording_id(recording=recording))
        if key in self._styled:
            return
        styles = {
            "p_fail": rr.SeriesPoints(
                names="P(fail)", colors=[31, 119, 180], markers="circle", marker_sizes=4
            ),
            "tau": rr.SeriesLines(names="tau", colors=[120, 120, 120], widths=1.5),
            "abort": rr.SeriesPoints(names="abort", colors=[214, 39, 40], markers="cross", marker_sizes=8),
            "closure_offset": rr.SeriesPoints(names="closure in (steps)", markers="diamond", marker_sizes=4),
            "latency_ms": rr.SeriesPoints(names="decision latency (ms)", markers="square", marker_sizes=4),
        }
        for name, style in styles.items():
            rr.log(ENTITIES[name], style, static=True, recording=recording)
        self._styled.add(key)

    def _extend_blueprint(self, recording: Any) -> None:
        """Adds the guard's views beside lerobot's, whenever lerobot has sent a (new) blueprint.

        Without a blueprint of lerobot's the viewer places new entities itself and nothing is sent.
        """
        lerobot_viz = sys.modules.get("lerobot.utils.rerun_visualization")
        ours = getattr(getattr(lerobot_viz, "log_rerun_data", None), "blueprint", None)
        if ours is None or ours is self._extended:
            return
        import rerun.blueprint as rrb  # rerun is imported: this only binds the submodule

        guard_views = rrb.Vertical(
            rrb.TimeSeriesView(name="ContactGuard P(fail) vs tau", origin=PLOT),
            rrb.TextLogView(name="ContactGuard verdicts", origin=ENTITIES["verdict"]),
            rrb.TimeSeriesView(
                name="ContactGuard closure offset, latency",
                contents=[ENTITIES["closure_offset"], ENTITIES["latency_ms"]],
            ),
        )
        blueprint = rrb.Blueprint(rrb.Horizontal(ours.root_container, guard_views, column_shares=[3, 1]))
        sys.modules["rerun"].send_blueprint(blueprint, recording=recording)
        self._extended = ours
