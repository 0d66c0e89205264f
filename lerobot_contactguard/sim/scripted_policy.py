"""Our chunked scripted pick policy for the right arm: approach, descend, close, lift, hold.

At ``reset`` it plans a whole joint-space trajectory (T, 14) from the cube position and a
``Perturbation`` (the left arm stays at its start pose with its gripper open) (IK along straight Cartesian
segments); ``plan_chunk`` then hands out ACT-like chunks of ``chunk_size`` frames. The gripper goes from open
to closed inside one chunk.

A chunk that resumes the plan after the arm left it (``resume=True``: after a guard held the arm) blends from
the measured state; a regular re-plan follows the plan exactly. Blending at every re-plan would write the
measured arm state, pushed or dragged by the contact, into the executed actions a few frames after the
closure: recorded chunks would then carry the grasp's outcome, which a chunk planned before the contact (what a
guard judges) cannot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lerobot_contactguard.robots.aloha_sim import GRIPPER_CLOSED, GRIPPER_OPEN
from lerobot_contactguard.sim.kinematics import RightArmIK, top_down_rotation
from lerobot_contactguard.sim.perturbations import Perturbation

RIGHT_ARM = slice(7, 13)
RIGHT_GRIPPER = 13
LEFT_GRIPPER = 6


@dataclass
class ScriptedPickConfig:
    """Timing and geometry of the nominal grasp (durations in seconds of simulated time).

    Attributes:
        chunk_size: frames per planned chunk, as ACT's ``chunk_size``. Default 50.
        blend_frames: frames over which a resuming chunk blends from the measured arm state into the plan.
            Default 5.
        approach_s: start pose -> above the cube (s). Default 1.0.
        descend_s: above the cube -> grasp pose (s). Default 0.5.
        close_s: gripper ramp open -> closed (s). Default 0.24.
        settle_s: pause with the gripper closed before lifting (s). Default 0.16.
        lift_s: lift duration (s). Default 0.5.
        hold_s: hold in the air, where the outcome is judged (s). Default 0.6.
        min_after_closure_s: the hold is extended so that at least this much follows the closure, also
            for late closures (room for a 1 s world-model rollout after the anchor) (s). Default 1.2.
        pregrasp_height: grasp point height above the grasp pose at the end of the approach (m). Default 0.08.
        grasp_height: nominal grasp point height above the cube centre (m). Default 0.004.
        lift_height: how far the grasp point rises during the lift (m). Default 0.10.
    """

    chunk_size: int = 50
    blend_frames: int = 5
    approach_s: float = 1.0
    descend_s: float = 0.5
    close_s: float = 0.24
    settle_s: float = 0.16
    lift_s: float = 0.5
    hold_s: float = 0.6
    min_after_closure_s: float = 1.2
    pregrasp_height: float = 0.08
    grasp_height: float = 0.004
    lift_height: float = 0.10

    def __post_init__(self) -> None:
        if not 1 <= self.chunk_size <= 1000:
            raise ValueError(f"chunk_size={self.chunk_size} frames is out of range; expected 1..1000.")
        if self.blend_frames < 0:
            raise ValueError(f"blend_frames={self.blend_frames} must be >= 0.")
        for name in (
            "approach_s",
            "descend_s",
            "close_s",
            "settle_s",
            "lift_s",
            "hold_s",
            "min_after_closure_s",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}={getattr(self, name)} s must be > 0.")
        if self.pregrasp_height <= 0 or self.lift_height <= 0:
            raise ValueError(
                f"pregrasp_height={self.pregrasp_height} m and lift_height={self.lift_height} m must be > 0."
            )


def _min_jerk(n: int) -> np.ndarray:
    """(n,) smooth 0 -> 1 profile ending at 1."""
    s = np.arange(1, n + 1) / n
    return 10 * s**3 - 15 * s**4 + 6 * s**5


class ScriptedPickPolicy:
    """Plans and hands out chunks of one grasp; ``reset`` before every episode."""

    def __init__(self, physics, fps: int, config: ScriptedPickConfig | None = None):
        self.config = config or ScriptedPickConfig()
        self.fps = fps
        self._ik = RightArmIK(physics)
        self._plan: np.ndarray | None = None  # (T, 14)

    def _frames(self, seconds: float, speed: float = 1.0) -> int:
        return max(1, round(seconds * self.fps / speed))

    def _segment(self, start: np.ndarray, end: np.ndarray, rot: np.ndarray, q: np.ndarray, n: int):
        """IK along a straight line start -> end (3,), min-jerk timing: (n, 6) joint angles."""
        out = []
        for s in _min_jerk(n):
            q = self._ik.solve(start + s * (end - start), rot, q)
            out.append(q)
        return np.array(out)

    def reset(
        self, start_state: np.ndarray, cube_position: np.ndarray, perturbation: Perturbation, seed: int
    ) -> None:
        """Plan the episode from the measured 14-d ``start_state`` and the cube centre (3,) in metres."""
        cfg, pert = self.config, perturbation
        rot = top_down_rotation(np.deg2rad(pert.yaw))
        offset = pert.lateral_offset * rot[:, 1] + pert.along_offset * rot[:, 2]
        grasp = cube_position + offset + np.array([0.0, 0.0, cfg.grasp_height + pert.height_offset])
        above = grasp + np.array([0.0, 0.0, cfg.pregrasp_height])
        lifted = grasp + np.array([0.0, 0.0, cfg.lift_height])

        q_start = np.asarray(start_state[RIGHT_ARM], dtype=float)
        q_above = self._ik.solve(above, rot, q_start)
        n_approach = self._frames(cfg.approach_s)
        approach = q_start + _min_jerk(n_approach)[:, None] * (q_above - q_start)
        descend = self._segment(above, grasp, rot, q_above, self._frames(cfg.descend_s, pert.approach_speed))
        n_close, n_settle = self._frames(cfg.close_s), self._frames(cfg.settle_s)
        dwell = np.repeat(descend[-1:], n_close + n_settle, axis=0)
        lift = self._segment(grasp, lifted, rot, descend[-1], self._frames(cfg.lift_s))
        close_start = len(approach) + len(descend) + pert.close_shift
        n_before_hold = len(approach) + len(descend) + len(dwell) + len(lift)
        n_hold = max(
            self._frames(cfg.hold_s), close_start + self._frames(cfg.min_after_closure_s) - n_before_hold
        )
        hold = np.repeat(lift[-1:], n_hold, axis=0)
        arm = np.concatenate([approach, descend, dwell, lift, hold])  # (T, 6)
        gripper = self._gripper_profile(len(arm), close_start, n_close, pert.grip)  # (T,)
        rng = np.random.default_rng(seed)
        arm = arm + self._smooth_noise(rng, len(arm), pert.noise)

        plan = np.repeat(np.asarray(start_state, dtype=float)[None], len(arm), axis=0)
        plan[:, RIGHT_ARM] = arm
        plan[:, RIGHT_GRIPPER] = gripper
        plan[:, LEFT_GRIPPER] = GRIPPER_OPEN  # the idle left arm keeps its gripper open
        self._plan = plan.astype(np.float32)

    def _gripper_profile(self, n_frames: int, close_start: int, n_close: int, grip: float) -> np.ndarray:
        """(n_frames,) normalised opening: open until ``close_start``, then a linear ramp over ``n_close``
        frames down to ``GRIPPER_CLOSED + grip``."""
        t = np.arange(n_frames) - close_start
        ramp = np.clip((t + 1) / n_close, 0.0, 1.0)
        return GRIPPER_OPEN + ramp * (GRIPPER_CLOSED + grip - GRIPPER_OPEN)

    def _smooth_noise(self, rng: np.random.Generator, n_frames: int, std: float) -> np.ndarray:
        """(n_frames, 6) low-pass Gaussian joint offsets with standard deviation ``std`` (rad)."""
        knots = rng.normal(0.0, std, size=(n_frames // 10 + 2, 6))
        x = np.arange(n_frames) / 10
        return np.stack([np.interp(x, np.arange(len(knots)), knots[:, j]) for j in range(6)], axis=1)

    @property
    def plan(self) -> np.ndarray:
        """(T, 14) the planned actions of the episode."""
        if self._plan is None:
            raise RuntimeError("ScriptedPickPolicy.plan read before reset().")
        return self._plan

    @property
    def n_frames(self) -> int:
        """Length of the planned episode in frames."""
        return 0 if self._plan is None else len(self._plan)

    def plan_chunk(self, state: np.ndarray, tick: int, resume: bool = False) -> np.ndarray:
        """(chunk_size, 14) actions for frames tick .. tick + chunk_size - 1, given the measured 14-d state.

        With ``resume`` (the arm may have left the plan) the right arm's first ``blend_frames`` steps fade
        from the measured joints into the plan; without it the chunk is the plan. Past the end of the plan
        the last action (holding in the air) repeats.
        """
        if self._plan is None:
            raise RuntimeError("ScriptedPickPolicy.plan_chunk called before reset().")
        if tick < 0:
            raise ValueError(f"tick={tick} must be >= 0.")
        idx = np.minimum(np.arange(tick, tick + self.config.chunk_size), len(self._plan) - 1)
        chunk = self._plan[idx].copy()  # (chunk_size, 14)
        blend = self.config.blend_frames
        if resume and blend:
            fade = np.clip(1.0 - np.arange(len(chunk)) / blend, 0.0, 1.0)[:, None]  # (chunk_size, 1)
            error = np.asarray(state[RIGHT_ARM], dtype=np.float32) - chunk[0, RIGHT_ARM]
            chunk[:, RIGHT_ARM] += fade * error
        return chunk
