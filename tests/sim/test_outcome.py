"""Outcome rules on recorded cube trajectories, and the closure detection of GraspMonitor."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_contactguard.sim.outcome import GraspMonitor, OutcomeConfig, OutcomeTracker

FPS = 25
REST = np.array([0.1, 0.5, 0.02])


def _judge(heights, fingers, closure=5, shift=0.0):
    tracker = OutcomeTracker(OutcomeConfig(), FPS)
    tracker.start(REST)
    for t, (h, f) in enumerate(zip(heights, fingers, strict=True)):
        dx = shift if t >= closure - 2 else 0.0
        tracker.update(REST + np.array([dx, 0.0, h]), f)
    return tracker.judge(closure)


def test_failure_kinds_follow_height_contacts_and_push():
    n = 30
    lifted = [0.0] * 10 + [0.06] * 20
    assert _judge(lifted, [2] * n).failure_kind is None
    dropped = [0.0] * 10 + [0.06] * 8 + [0.0] * 12
    assert _judge(dropped, [2] * 18 + [0] * 12).failure_kind == "slip"
    assert _judge([0.0] * n, [0] * n, shift=0.03).failure_kind == "pushed_away"
    assert _judge([0.0] * n, [0] * 5 + [1] * 25).failure_kind == "edge_pinch"
    assert _judge([0.0] * n, [0] * n).failure_kind == "miss"
    assert _judge(lifted, [1] * n).failure_kind == "slip"  # lifted on one pad only: not held


def test_judge_needs_the_hold_window():
    with pytest.raises(ValueError, match="too short"):
        _judge([0.0] * 8, [0] * 8, closure=5)


def test_monitor_detects_the_first_open_to_closed_crossing():
    monitor = GraspMonitor(OutcomeConfig(), FPS)
    monitor.start(REST)
    action = np.ones(14)
    action[6] = 0.1  # a gripper closed from the start never counts as a closure
    for t in range(20):
        action[13] = 1.0 if t < 7 else 0.0
        monitor.update(action, REST, 0)
    assert monitor.closure_frame == 7
    assert monitor.outcome() is not None and monitor.outcome().failure_kind == "miss"


def test_bad_outcome_config():
    with pytest.raises(ValueError, match=r"hold_fraction=1\.5"):
        OutcomeConfig(hold_fraction=1.5)
