"""Grasp outcome labels read from the simulator: cube height and finger contacts after closure."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_contactguard.robots.aloha_sim import JOINT_NAMES
from lerobot_contactguard.robots.trigger import GripperTrigger

TRIGGER = GripperTrigger.from_preset("aloha_sim", JOINT_NAMES)
"""The ALOHA sim's trigger; the monitor reads its closed region step by step (``enters_closed``)."""


@dataclass
class OutcomeConfig:
    """When a grasp counts as held, and how failures are told apart.

    Attributes:
        lift_height: the cube centre must be at least this far above its resting height (m). Default 0.03.
        hold_s: length of the final window in which the cube must stay lifted with both finger pads on it
            (s). Default 0.4.
        hold_fraction: fraction of the hold window's frames that must satisfy that (tolerates contact
            flicker). Default 0.9.
        push_threshold: horizontal cube displacement before closure that counts as pushed away (m).
            Default 0.015.
    """

    lift_height: float = 0.03
    hold_s: float = 0.4
    hold_fraction: float = 0.9
    push_threshold: float = 0.015

    def __post_init__(self) -> None:
        if self.lift_height <= 0 or self.hold_s <= 0 or self.push_threshold <= 0:
            raise ValueError(
                f"lift_height={self.lift_height} m, hold_s={self.hold_s} s and "
                f"push_threshold={self.push_threshold} m must all be > 0."
            )
        if not 0 < self.hold_fraction <= 1:
            raise ValueError(f"hold_fraction={self.hold_fraction} must be in (0, 1].")


@dataclass
class Outcome:
    """The judged result of one grasp attempt."""

    success: bool
    failure_kind: str | None
    """None on success, else one of ``FAILURE_KINDS``."""
    max_lift: float
    """Highest cube rise above its resting height after closure (m)."""
    push_distance: float
    """Horizontal cube displacement between the episode start and closure (m)."""

    @property
    def label(self) -> int:
        """1 = failure, 0 = success (the probe's convention)."""
        return int(not self.success)


class OutcomeTracker:
    """Records the cube after every frame; ``judge`` labels the episode once it is over."""

    def __init__(self, config: OutcomeConfig, fps: int):
        self.config = config
        self.fps = fps
        self._positions: list[np.ndarray] = []  # each (3,)
        self._fingers: list[int] = []

    def start(self, cube_position: np.ndarray) -> None:
        """Forget the last episode; ``cube_position`` (3,) is the cube's resting position."""
        self._rest = np.asarray(cube_position, dtype=float).copy()
        self._positions, self._fingers = [], []

    def update(self, cube_position: np.ndarray, n_fingers: int) -> None:
        """Record the cube centre (3,) and the number of finger pads touching it after one frame."""
        self._positions.append(np.asarray(cube_position, dtype=float).copy())
        self._fingers.append(int(n_fingers))

    def judge(self, closure_frame: int) -> Outcome:
        """Label the recorded episode whose gripper command crossed the threshold at ``closure_frame``."""
        cfg = self.config
        positions = np.array(self._positions)  # (T, 3)
        fingers = np.array(self._fingers)  # (T,)
        n_hold = max(1, round(cfg.hold_s * self.fps))
        if len(positions) < closure_frame + n_hold:
            raise ValueError(
                f"Episode of {len(positions)} frames is too short to judge a closure at frame {closure_frame} "
                f"with a {n_hold}-frame hold window."
            )
        rise = positions[:, 2] - self._rest[2]  # (T,)
        held = (rise >= cfg.lift_height) & (fingers == 2)  # (T,)
        success = held[-n_hold:].mean() >= cfg.hold_fraction
        push = float(np.linalg.norm(positions[max(closure_frame - 1, 0), :2] - self._rest[:2]))
        after = slice(closure_frame, None)
        max_lift = float(rise[after].max())
        if success:
            kind = None
        elif max_lift >= cfg.lift_height and fingers[after][rise[after] >= cfg.lift_height].any():
            kind = "slip"
        elif push >= cfg.push_threshold:
            kind = "pushed_away"
        elif fingers[after].any():
            kind = "edge_pinch"
        else:
            kind = "miss"
        return Outcome(bool(success), kind, max_lift, push)


class GraspMonitor:
    """Watches an episode as it runs: the gripper commands give the closure, the tracker the outcome.

    The closure is the first frame whose command of either gripper enters the ``aloha_sim`` trigger's
    closed region from the frame before (``GripperTrigger.enters_closed``: below 0.5 after at or above it;
    a gripper that starts closed does not count).

    Shared by the dataset generator, the sim Robot and the gym env, so all three label alike.
    """

    def __init__(self, config: OutcomeConfig, fps: int):
        self.tracker = OutcomeTracker(config, fps)
        self.hold_frames = max(1, round(config.hold_s * fps))
        self.closure_frame: int | None = None
        self.n_frames = 0
        self._last_action: np.ndarray | None = None

    def start(self, cube_position: np.ndarray) -> None:
        """New episode; ``cube_position`` (3,) is the cube's resting position."""
        self.tracker.start(cube_position)
        self.closure_frame, self.n_frames = None, 0
        self._last_action: np.ndarray | None = None  # (14,) the previous frame's action

    def update(self, action: np.ndarray, cube_position: np.ndarray, n_fingers: int) -> None:
        """Record the frame's 14-d action and, after it was applied, the cube centre (3,) and contacts."""
        action = np.array(action, dtype=float)  # (14,), a copy: callers reuse their buffer
        if self.closure_frame is None and self._closes(action):
            self.closure_frame = self.n_frames
        self._last_action = action
        self.tracker.update(cube_position, n_fingers)
        self.n_frames += 1

    def _closes(self, action: np.ndarray) -> bool:
        """A gripper enters the closed region between the previous frame's action and ``action`` (14,)."""
        return self._last_action is not None and bool(TRIGGER.enters_closed(self._last_action, action).any())

    def outcome(self) -> Outcome | None:
        """The judged grasp, or None until a closure happened and its hold window has elapsed."""
        if self.closure_frame is None or self.n_frames < self.closure_frame + self.hold_frames:
            return None
        return self.tracker.judge(self.closure_frame)
