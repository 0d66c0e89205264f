"""Grasp perturbations: what the scripted policy gets wrong, and a seeded distribution over them."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

import numpy as np


@dataclass
class Perturbation:
    """Deviations of one grasp from the nominal scripted grasp. All zero / one: the nominal grasp.

    Attributes:
        lateral_offset: grasp point shift along the fingers' closing axis (m). Default 0.
        along_offset: grasp point shift across the fingers, along the pad width (m). Default 0.
        height_offset: grasp point shift up (+) or down (-) from the nominal height (m). Default 0.
        yaw: gripper rotation about the vertical axis relative to the cube (deg). Default 0.
        close_shift: frames by which closing starts late (+) or early (-) relative to reaching the grasp
            pose. Default 0.
        approach_speed: speed multiplier of the final descent onto the cube (1 = nominal, > 1 faster).
            Default 1.
        noise: standard deviation of a smooth random offset on the arm joint commands (rad). Default 0.
        grip: normalised gripper command the closure ramps down to (0 = fully closed, the nominal; up to
            0.45 = a weak grip that holds the cube with less force). Default 0.
    """

    lateral_offset: float = 0.0
    along_offset: float = 0.0
    height_offset: float = 0.0
    yaw: float = 0.0
    close_shift: int = 0
    approach_speed: float = 1.0
    noise: float = 0.0
    grip: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lateral_offset", "along_offset"):
            if abs(getattr(self, name)) > 0.15:
                raise ValueError(f"{name}={getattr(self, name)} m is out of range; expected |value| <= 0.15.")
        if not -0.01 <= self.height_offset <= 0.15:
            raise ValueError(f"height_offset={self.height_offset} m is out of range; expected -0.01..0.15.")
        if abs(self.yaw) > 90:
            raise ValueError(f"yaw={self.yaw} deg is out of range; expected -90..90.")
        if not 0.25 <= self.approach_speed <= 4.0:
            raise ValueError(f"approach_speed={self.approach_speed} is out of range; expected 0.25..4.")
        if not 0 <= self.noise <= 0.2:
            raise ValueError(f"noise={self.noise} rad is out of range; expected 0..0.2.")
        if not 0 <= self.grip <= 0.45:
            raise ValueError(f"grip={self.grip} is out of range; expected 0..0.45 (0 = fully closed).")
        self.close_shift = int(self.close_shift)

    def to_dict(self) -> dict[str, float | int]:
        """JSON-ready field values."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> Perturbation:
        """Inverse of ``to_dict``; unknown keys are an error."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"Unknown perturbation field(s) {unknown}; expected some of {sorted(known)}.")
        return cls(**values)


PERTURBATION_PRESETS: dict[str, Perturbation] = {
    "none": Perturbation(),
    "close_far_early": Perturbation(close_shift=-20),
    "close_late": Perturbation(close_shift=20),
    "lateral_miss": Perturbation(lateral_offset=0.07),
    "top_edge_pinch": Perturbation(height_offset=0.046),
    "lateral_push": Perturbation(lateral_offset=0.04),
    "shake": Perturbation(noise=0.08),
    "weak_grip": Perturbation(grip=0.44, noise=0.055),
}
"""Named single perturbations. ``close_far_early`` closes the gripper well above the cube (a sure miss)."""


def get_perturbation(name: str) -> Perturbation:
    """The preset called ``name``; a clear error for unknown names."""
    if name not in PERTURBATION_PRESETS:
        raise ValueError(f"Unknown perturbation {name!r}; expected one of {sorted(PERTURBATION_PRESETS)}.")
    return PERTURBATION_PRESETS[name]


def _default_mode_weights() -> dict[str, float]:
    return {
        "nominal": 0.36,
        "lateral": 0.1,
        "along": 0.05,
        "height": 0.09,
        "timing": 0.1,
        "shake": 0.08,
        "weak": 0.22,
    }


@dataclass
class PerturbationDistribution:
    """Seeded mixture over perturbation modes; each draw perturbs one aspect strongly and all mildly.

    Attributes:
        mode_weights: relative probability of each mode. ``nominal`` draws only the mild variation; the
            other modes (lateral, along, height, timing, shake, weak) also draw a large deviation of that
            aspect; ``weak`` is a weak grip with shaking (most slips). The defaults give about 40-50 %
            failures of all four kinds.
        jitter_offset: standard deviation of the mild grasp point jitter on every draw (m). Default 0.004.
        jitter_noise: upper bound of the uniform joint-noise level on every draw (rad). Default 0.01.
        yaw_range: |yaw| range on every draw (deg); the cube realigns in the fingers. Default (0, 20).
        speed_range: approach_speed range on every draw. Default (0.8, 1.6).
        lateral_range: |lateral_offset| range of the lateral mode (m). Default (0.025, 0.06).
        along_range: |along_offset| range of the along mode (m). Default (0.035, 0.06).
        height_range: height_offset range of the height mode (m). Default (0.035, 0.055).
        early_range: frames of early closing in the timing mode (drawn half of the time). Default (8, 16).
        late_range: frames of late closing in the timing mode (the other half). Default (10, 20).
        shake_range: joint-noise level of the shake mode (rad). Default (0.04, 0.1).
        weak_grip_range: ``grip`` range of the weak mode. Default (0.42, 0.45).
        weak_noise_range: joint-noise level of the weak mode (rad). Default (0.04, 0.07).
    """

    mode_weights: dict[str, float] = field(default_factory=_default_mode_weights)
    jitter_offset: float = 0.004
    jitter_noise: float = 0.01
    yaw_range: tuple[float, float] = (0.0, 20.0)
    speed_range: tuple[float, float] = (0.8, 1.6)
    lateral_range: tuple[float, float] = (0.025, 0.06)
    along_range: tuple[float, float] = (0.035, 0.06)
    height_range: tuple[float, float] = (0.035, 0.055)
    early_range: tuple[int, int] = (8, 16)
    late_range: tuple[int, int] = (10, 20)
    shake_range: tuple[float, float] = (0.04, 0.1)
    weak_grip_range: tuple[float, float] = (0.42, 0.45)
    weak_noise_range: tuple[float, float] = (0.04, 0.07)

    def __post_init__(self) -> None:
        known = set(_default_mode_weights())
        unknown = sorted(set(self.mode_weights) - known)
        if unknown:
            raise ValueError(f"Unknown perturbation mode(s) {unknown}; expected some of {sorted(known)}.")
        if any(w < 0 for w in self.mode_weights.values()) or sum(self.mode_weights.values()) <= 0:
            raise ValueError(f"mode_weights={self.mode_weights} must be >= 0 with a positive sum.")
        for name in (
            "yaw_range",
            "speed_range",
            "lateral_range",
            "along_range",
            "height_range",
            "early_range",
            "late_range",
            "shake_range",
            "weak_grip_range",
            "weak_noise_range",
        ):
            low, high = getattr(self, name)
            if not 0 <= low <= high:
                raise ValueError(f"{name}={(low, high)} must satisfy 0 <= low <= high.")
        if self.jitter_offset < 0 or self.jitter_noise < 0:
            raise ValueError(
                f"jitter_offset={self.jitter_offset} and jitter_noise={self.jitter_noise} must be >= 0."
            )

    def draw(self, seed: int, sample: int = 0) -> tuple[str, Perturbation]:
        """(mode, perturbation) of the episode with ``seed``: sample 0 is the one ``contactguard-sim`` records;
        sample s > 0 the s-th fresh draw for the same episode (a re-sample after a veto)."""
        return self.sample(np.random.default_rng(seed if sample == 0 else [seed, sample]))

    def sample(self, rng: np.random.Generator) -> tuple[str, Perturbation]:
        """Draw (mode name, perturbation) using ``rng`` only (deterministic for a seeded generator)."""
        modes = sorted(self.mode_weights)
        weights = np.array([self.mode_weights[m] for m in modes], dtype=float)
        mode = modes[rng.choice(len(modes), p=weights / weights.sum())]
        jitter = rng.normal(0.0, self.jitter_offset, size=3)
        sign = 1.0 if rng.random() < 0.5 else -1.0
        values: dict[str, float | int] = {
            "lateral_offset": jitter[0],
            "along_offset": jitter[1],
            "height_offset": abs(jitter[2]),
            "yaw": sign * rng.uniform(*self.yaw_range),
            "approach_speed": rng.uniform(*self.speed_range),
            "noise": rng.uniform(0.0, self.jitter_noise),
        }
        if mode == "lateral":
            values["lateral_offset"] += sign * rng.uniform(*self.lateral_range)
        elif mode == "along":
            values["along_offset"] += sign * rng.uniform(*self.along_range)
        elif mode == "height":
            values["height_offset"] += rng.uniform(*self.height_range)
        elif mode == "timing":
            low, high = self.early_range if sign < 0 else self.late_range
            values["close_shift"] = int(sign * rng.integers(low, high + 1))
        elif mode == "shake":
            values["noise"] = rng.uniform(*self.shake_range)
        elif mode == "weak":
            values["grip"] = rng.uniform(*self.weak_grip_range)
            values["noise"] = rng.uniform(*self.weak_noise_range)
        return mode, Perturbation(**{k: v if isinstance(v, int) else float(v) for k, v in values.items()})
