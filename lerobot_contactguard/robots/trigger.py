"""Gripper open-to-close triggers, shared by offline attempt extraction, the online guard, the guarded
policy's watchdog and the simulator's outcome monitor. Presets come from the robot files of this package.

Convention (the same offline and online): a gripper *closes* at the first frame whose command is past
``close_threshold`` in the closing direction (``< threshold`` when ``closed_below``, else ``> threshold``).
A closure only counts once the gripper has been seen *open*: past ``threshold + hysteresis`` in the opening
direction (``threshold - hysteresis`` when closing is upwards). After a closure the gripper must open that far
again before another closure can count, so a noisy command hovering around the threshold fires once.

A command that is already closed at the first frame of a sequence (or closes without ever being seen open) is
a closure event with ``armed=False``: it is reported by :meth:`GripperTrigger.scan`, never returned by
:meth:`GripperTrigger.closures` or :meth:`GripperTrigger.first_closure`. Online this means a planned chunk
whose first action is already closed has no closure to guard.

Frame by frame (:meth:`GripperTrigger.enters_closed`) a closure is a step from a command that is not closed
to one that is, without the hysteresis: what a watchdog on executed actions and the sim's outcome monitor
check on every tick.
"""

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import torch

from lerobot_contactguard.robots import TRIGGER_PRESETS
from lerobot_contactguard.robots.presets import TriggerPreset


@dataclass(frozen=True)
class ClosureEvent:
    """One crossing of a gripper command into the closed region.

    Attributes:
        frame: offset of the first closed frame in the scanned sequence (frames).
        gripper: action dimension of the gripper that closed.
        armed: True if the gripper had been seen open before; False for a sequence that starts closed
            (or closes from inside the hysteresis band without having been open), which is not an attempt.
    """

    frame: int
    gripper: int
    armed: bool


@dataclass(frozen=True)
class GripperTrigger:
    """Finds gripper open-to-close transitions in action sequences (robot units).

    Attributes:
        gripper_indices: action dimensions holding gripper commands (one per arm), e.g. ``(6,)`` or ``(6, 13)``.
        close_threshold: command value at which the gripper counts as closed (robot units).
        closed_below: True if smaller commands mean more closed (Piper ``gripper.pos``: 0 = closed). Default True.
        hysteresis: margin beyond the threshold, in the opening direction, that a command must reach to count
            as open (robot units, >= 0). Default 0.0.
        gripper_names: action names of the grippers, for reports (same order as ``gripper_indices``), or None.
        preset: name of the preset the trigger was built from, for reports. Default ``"custom"``.
    """

    gripper_indices: tuple[int, ...]
    close_threshold: float
    closed_below: bool = True
    hysteresis: float = 0.0
    gripper_names: tuple[str, ...] | None = None
    preset: str = "custom"

    def __post_init__(self) -> None:
        if len(self.gripper_indices) == 0:
            raise ValueError("`gripper_indices` must name at least one action dimension, got ().")
        if any(not isinstance(i, int | np.integer) or i < 0 for i in self.gripper_indices):
            raise ValueError(
                f"`gripper_indices` must be non-negative integers, got {self.gripper_indices!r}."
            )
        if len(set(self.gripper_indices)) != len(self.gripper_indices):
            raise ValueError(f"`gripper_indices` has duplicates: {self.gripper_indices!r}.")
        if not np.isfinite(self.close_threshold):
            raise ValueError(f"`close_threshold` must be finite, got {self.close_threshold!r}.")
        if not (self.hysteresis >= 0 and np.isfinite(self.hysteresis)):
            raise ValueError(f"`hysteresis` must be a finite number >= 0, got {self.hysteresis!r}.")
        if self.gripper_names is not None and len(self.gripper_names) != len(self.gripper_indices):
            raise ValueError(
                f"`gripper_names` {self.gripper_names!r} must match `gripper_indices` {self.gripper_indices!r}."
            )
        object.__setattr__(self, "gripper_indices", tuple(int(i) for i in self.gripper_indices))

    # ----- construction ------------------------------------------------------------------------------
    @classmethod
    def from_preset(
        cls,
        name: str,
        action_names: Sequence[str] | None = None,
        **overrides: object,
    ) -> "GripperTrigger":
        """Builds a trigger from a preset in ``TRIGGER_PRESETS``, resolved against ``action_names``.

        Args:
            name: preset name, a key of ``TRIGGER_PRESETS`` (``aloha_sim``, ``koch``, ``piper``,
                ``piper_dual``, ``so100``, ``so101``, ``custom``).
            action_names: the dataset's / world model's action names; grippers given by name are looked up
                in it, and indices are checked against its length. None: use the preset's indices unchecked.
            **overrides: fields of :class:`TriggerPreset` to replace (``grippers``, ``close_threshold``,
                ``closed_below``, ``hysteresis``); ``custom`` needs ``grippers`` and ``close_threshold``.
        """
        preset = replace(trigger_preset(name), **{k: v for k, v in overrides.items() if v is not None})
        if not preset.grippers or preset.close_threshold is None:
            raise ValueError(
                f"Trigger preset {name!r} needs `grippers` (names or indices) and `close_threshold`; "
                f"got grippers={preset.grippers!r}, close_threshold={preset.close_threshold!r}."
            )
        if (
            preset.action_dim is not None
            and action_names is not None
            and len(action_names) != preset.action_dim
        ):
            raise ValueError(
                f"Trigger preset {name!r} expects {preset.action_dim} action values, the dataset has "
                f"{len(action_names)}: {list(action_names)}."
            )
        grippers = preset.grippers
        if action_names is None and preset.default_indices and overrides.get("grippers") is None:
            grippers = preset.default_indices  # no names to resolve against: the robot's standard layout
        indices, names = _resolve_grippers(grippers, action_names)
        return cls(
            indices,
            float(preset.close_threshold),
            bool(preset.closed_below),
            float(preset.hysteresis),
            names,
            name,
        )

    def to_dict(self) -> dict:
        """JSON-ready description (stored in guard.json)."""
        return {
            "preset": self.preset,
            "gripper_indices": list(self.gripper_indices),
            "gripper_names": None if self.gripper_names is None else list(self.gripper_names),
            "close_threshold": self.close_threshold,
            "closed_below": self.closed_below,
            "hysteresis": self.hysteresis,
        }

    @classmethod
    def from_dict(cls, data: dict) -> "GripperTrigger":
        """Inverse of :meth:`to_dict`."""
        names = data.get("gripper_names")
        return cls(
            tuple(data["gripper_indices"]),
            float(data["close_threshold"]),
            bool(data["closed_below"]),
            float(data["hysteresis"]),
            None if names is None else tuple(names),
            data.get("preset", "custom"),
        )

    # ----- detection ---------------------------------------------------------------------------------
    def is_closed(self, values: np.ndarray) -> np.ndarray:
        """Boolean mask of commands past the threshold in the closing direction."""
        return values < self.close_threshold if self.closed_below else values > self.close_threshold

    @property
    def open_level(self) -> float:
        """The command a gripper must pass, in the opening direction, to count as open (robot units)."""
        return self.close_threshold + (self.hysteresis if self.closed_below else -self.hysteresis)

    def is_open(self, values: np.ndarray) -> np.ndarray:
        """Boolean mask of commands past :attr:`open_level` in the opening direction."""
        return values > self.open_level if self.closed_below else values < self.open_level

    def enters_closed(
        self, previous: np.ndarray | torch.Tensor, current: np.ndarray | torch.Tensor
    ) -> np.ndarray:
        """Per gripper (G,): closed in ``current`` but not in ``previous``, two consecutive actions (A,)."""
        grippers = list(self.gripper_indices)
        now, before = _as_numpy(current)[grippers], _as_numpy(previous)[grippers]  # (G,), (G,)
        return self.is_closed(now) & ~self.is_closed(before)

    def scan(self, actions: np.ndarray | torch.Tensor) -> list[ClosureEvent]:
        """Every closure event in ``actions`` (T, A), ordered by frame then gripper, armed or not."""
        actions = _as_2d_numpy(actions)  # (T, A)
        if actions.shape[1] <= max(self.gripper_indices):
            raise ValueError(
                f"Actions have {actions.shape[1]} dimensions; the trigger reads gripper dimensions "
                f"{self.gripper_indices}."
            )
        events = [ev for dim in self.gripper_indices for ev in self._scan_one(actions[:, dim], dim)]
        return sorted(events, key=lambda ev: (ev.frame, ev.gripper))

    def _scan_one(self, values: np.ndarray, dim: int) -> list[ClosureEvent]:
        closed, opened = self.is_closed(values), self.is_open(values)  # (T,), (T,)
        events, armed, was_closed = [], False, False
        for frame in range(len(values)):
            if closed[frame] and not was_closed:
                events.append(ClosureEvent(frame, dim, armed))
                armed, was_closed = False, True
            elif opened[frame]:
                armed, was_closed = True, False
        return events

    def closures(self, actions: np.ndarray | torch.Tensor) -> list[int]:
        """Frames of every armed closure of an episode (T, A), one per frame even if two arms close together."""
        return sorted({ev.frame for ev in self.scan(actions) if ev.armed})

    def first_closure(self, actions: np.ndarray | torch.Tensor) -> int | None:
        """Offset of the first armed open-to-close crossing in a chunk (T, A), or None."""
        frames = self.closures(actions)
        return frames[0] if frames else None


def trigger_preset(name: str) -> TriggerPreset:
    """The preset called ``name``; an unknown name is an error that lists the known ones."""
    if name not in TRIGGER_PRESETS:
        raise ValueError(f"Unknown trigger preset {name!r}; choose one of {sorted(TRIGGER_PRESETS)}.")
    return TRIGGER_PRESETS[name]


def _resolve_grippers(
    grippers: Sequence[str | int], action_names: Sequence[str] | None
) -> tuple[tuple[int, ...], tuple[str, ...] | None]:
    """Gripper names or indices -> (indices, names or None)."""
    indices = []
    for g in grippers:
        if isinstance(g, str) and not g.lstrip("-").isdigit():
            if action_names is None:
                raise ValueError(
                    f"Gripper {g!r} is given by name, but no action names are known to resolve it."
                )
            fix = (
                f"choose the --trigger.preset of this robot (one of {sorted(TRIGGER_PRESETS)}) or name its "
                "gripper actions with --trigger.grippers."
            )
            indices += action_indices([g], action_names, "Gripper", fix)
        else:
            idx = int(g)
            if action_names is not None and not 0 <= idx < len(action_names):
                raise ValueError(
                    f"Gripper index {idx} is out of range for {len(action_names)} action values."
                )
            indices.append(idx)
    names = None if action_names is None else tuple(action_names[i] for i in indices)
    return tuple(indices), names


def action_indices(names: Sequence[str], action_names: Sequence[str], what: str, fix: str) -> list[int]:
    """The indices of ``names`` in ``action_names``, in order; names that are not among them are an error
    that calls them ``what`` (e.g. the flag they came from), lists the action names and ends with ``fix``."""
    unknown = [n for n in names if n not in action_names]
    if unknown:
        verb = "is" if len(unknown) == 1 else "are"
        raise ValueError(
            f"{what} {', '.join(map(repr, unknown))} {verb} not among the action names {list(action_names)}: "
            f"{fix}"
        )
    return [list(action_names).index(n) for n in names]


def _as_numpy(actions: np.ndarray | torch.Tensor) -> np.ndarray:
    if isinstance(actions, torch.Tensor):
        actions = actions.detach().cpu().numpy()
    return np.asarray(actions, dtype=np.float64)


def _as_2d_numpy(actions: np.ndarray | torch.Tensor) -> np.ndarray:
    actions = _as_numpy(actions)
    if actions.ndim != 2:
        raise ValueError(f"Expected actions of shape (T, A), got {actions.shape}.")
    return actions


@dataclass
class TriggerConfig:
    """Trigger options of the CLIs (``--trigger.preset=piper --trigger.close_threshold=40``).

    Attributes:
        preset: a key of ``TRIGGER_PRESETS``: ``aloha_sim``, ``koch``, ``piper``, ``piper_dual``, ``so100``,
            ``so101`` or ``custom``. Default ``piper``.
        grippers: gripper action names, or indices written as numbers (``[6,13]``); overrides the preset,
            required for ``custom``.
        close_threshold: closure threshold in robot units (overrides the preset; required for ``custom``).
        closed_below: smaller commands mean closed (overrides the preset).
        hysteresis: opening margin in robot units (overrides the preset).
    """

    preset: str = "piper"
    grippers: list[str] | None = None
    close_threshold: float | None = None
    closed_below: bool | None = None
    hysteresis: float | None = None

    def __post_init__(self) -> None:
        trigger_preset(self.preset)

    def build(self, action_names: Sequence[str] | None) -> GripperTrigger:
        """The trigger, resolved against ``action_names``."""
        return GripperTrigger.from_preset(
            self.preset,
            action_names,
            grippers=None if self.grippers is None else tuple(self.grippers),
            close_threshold=self.close_threshold,
            closed_below=self.closed_below,
            hysteresis=self.hysteresis,
        )
