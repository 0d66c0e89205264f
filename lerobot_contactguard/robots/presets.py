"""The two shapes a robot's facts take: a trigger preset (where its grippers close) and a robot preset.

Every robot file of this package builds its presets from these classes and lists them in ``PRESETS``;
``lerobot_contactguard.robots`` collects them into ``TRIGGER_PRESETS`` and ``ROBOT_PRESETS``.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TriggerPreset:
    """A named gripper-trigger setting; ``grippers`` are action names (preferred) or indices.

    Attributes:
        name: preset name, the value of ``--trigger.preset`` (key of ``TRIGGER_PRESETS``).
        grippers: gripper action names or indices; names are resolved against the dataset's action names.
        close_threshold: closed when past this value (robot units); None for ``custom`` (must be given).
        closed_below: smaller commands mean closed. Default True.
        hysteresis: opening margin beyond the threshold before a closure can count (robot units, >= 0).
            Default 0.0.
        action_dim: expected number of action values (checked when action names are known), or None.
        description: one line for docs and ``--help``.
        default_indices: gripper indices of the robot's standard layout, used when no action names are
            given to resolve ``grippers``.
    """

    name: str
    grippers: tuple[str | int, ...] = ()
    close_threshold: float | None = None
    closed_below: bool = True
    hysteresis: float = 0.0
    action_dim: int | None = None
    description: str = ""
    default_indices: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError(f"A trigger preset needs a name, got {self.name!r}.")
        if self.close_threshold is not None and not np.isfinite(self.close_threshold):
            raise ValueError(
                f"Preset {self.name!r}: `close_threshold` must be finite, got {self.close_threshold!r}."
            )
        if not (np.isfinite(self.hysteresis) and self.hysteresis >= 0):
            raise ValueError(
                f"Preset {self.name!r}: `hysteresis` must be finite and >= 0, got {self.hysteresis!r}."
            )


@dataclass(frozen=True)
class RobotPreset:
    """How a robot names its actions and what holding still with open grippers means for it.

    Attributes:
        name: preset name (key of ``ROBOT_PRESETS``).
        robot_type: the lerobot robot type that drives it (``--robot.type``, e.g. ``piper_follower``), or ``""``
            for a layout.
        action_names: the robot's action names, in the order policies output them.
        gripper_names: the gripper actions among ``action_names``.
        gripper_open: gripper command of a fully open gripper (robot units).
        trigger_preset: name of the robot's trigger preset (a key of ``TRIGGER_PRESETS``).
        fps: the usual control rate of recordings on this robot (Hz).
    """

    name: str
    robot_type: str
    action_names: tuple[str, ...]
    gripper_names: tuple[str, ...]
    gripper_open: float
    trigger_preset: str
    fps: float

    def __post_init__(self) -> None:
        missing = [g for g in self.gripper_names if g not in self.action_names]
        if missing:
            raise ValueError(
                f"Preset {self.name!r}: grippers {missing} are not among {list(self.action_names)}."
            )
        if len(set(self.action_names)) != len(self.action_names):
            raise ValueError(f"Preset {self.name!r}: duplicate action names in {list(self.action_names)}.")

    @property
    def gripper_indices(self) -> tuple[int, ...]:
        """Positions of the grippers in ``action_names``."""
        return tuple(self.action_names.index(g) for g in self.gripper_names)

    def check_action_names(self, names: Sequence[str], whose: str) -> None:
        """Raises naming the differences when ``names`` are not this robot's action names in order."""
        check_action_names(names, self.action_names, whose, f"the {self.name!r} preset")

    def hold_action(self, current: Mapping[str, float]) -> dict[str, float]:
        """The hold (and pause) action: every joint where ``current`` has it, every gripper open."""
        missing = [n for n in self.action_names if n not in self.gripper_names and n not in current]
        if missing:
            raise KeyError(f"Cannot hold: the current pose lacks {missing} (has {sorted(current)}).")
        return {
            n: self.gripper_open if n in self.gripper_names else float(current[n]) for n in self.action_names
        }

    def hold_vector(self, current: np.ndarray) -> np.ndarray:
        """``hold_action`` on a vector (A,) in ``action_names`` order -> (A,)."""
        held = np.array(current, dtype=np.float64, copy=True)
        held[list(self.gripper_indices)] = self.gripper_open
        return held


def check_action_names(
    names: Sequence[str], expected: Sequence[str], whose: str, expected_whose: str
) -> None:
    """Raises ValueError unless ``names``, the actions of ``whose`` (a dataset, a policy, a robot), are
    ``expected``, those of ``expected_whose`` (a world model, a preset), in order, naming the difference: the
    count, the names missing and unknown, or the order. The one action-name check of the package."""
    names, expected = list(names), list(expected)
    if names == expected:
        return
    whose = f"{whose[:1].upper()}{whose[1:]}"
    if len(names) != len(expected):
        raise ValueError(
            f"{whose} has {len(names)} action values {names}, {expected_whose} {len(expected)}: {expected}."
        )
    missing = [n for n in expected if n not in names]
    unknown = [n for n in names if n not in expected]
    detail = f"lacks {missing} and has {unknown}" if missing or unknown else "same names, other order"
    raise ValueError(
        f"{whose}'s actions {names} differ from those of {expected_whose}: {expected} ({detail})."
    )
