"""AgileX Piper presets, in the action names lerobot-robot-wego-piper gives (robot type ``piper_follower``).

``piper_follower`` (lerobot_robot_piper/piper_follower.py): actions and joint observations
``joint1.pos ... joint6.pos`` scaled to -100..100 of each joint's range and ``gripper.pos`` 0..100 of the
0..68 mm stroke, 0 = closed. The dual-arm layout (two followers, ALOHA / Cobot Magic style, 14 values)
prefixes each arm's names with ``left_`` / ``right_``, as lerobot's bimanual robots do.
"""

import functools
import logging
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

logger = logging.getLogger(__name__)

PIPER_JOINTS = tuple(f"joint{i}.pos" for i in range(1, 7))
PIPER_GRIPPER = "gripper.pos"
PIPER_GRIPPER_OPEN = 100.0
"""``gripper.pos`` of a fully open Piper gripper (68 mm)."""


@dataclass(frozen=True)
class RobotPreset:
    """How a robot names its actions and what holding still with open grippers means for it.

    Attributes:
        name: preset name (key of ``ROBOT_PRESETS``).
        robot_type: the lerobot robot type that drives it (``piper_follower``), or ``""`` for a layout.
        action_names: the robot's action names, in the order policies output them.
        gripper_names: the gripper actions among ``action_names``.
        gripper_open: gripper command of a fully open gripper (robot units).
        trigger_preset: the GripperTrigger preset (lerobot_contactguard.attempts.trigger) for this robot.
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

    def check_action_names(self, names: list[str] | tuple[str, ...], whose: str) -> None:
        """Raises naming the differences when ``names`` are not this robot's action names in order."""
        if tuple(names) == self.action_names:
            return
        missing = [n for n in self.action_names if n not in names]
        extra = [n for n in names if n not in self.action_names]
        detail = f"missing {missing}, unknown {extra}" if missing or extra else "same names, other order"
        raise ValueError(
            f"{whose} has actions {list(names)}, the {self.name!r} preset expects {list(self.action_names)} "
            f"({detail})."
        )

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


PIPER = RobotPreset(
    "piper",
    "piper_follower",
    (*PIPER_JOINTS, PIPER_GRIPPER),
    (PIPER_GRIPPER,),
    PIPER_GRIPPER_OPEN,
    "piper",
    30.0,
)
PIPER_DUAL = RobotPreset(
    "piper_dual",
    "",
    tuple(f"{arm}_{name}" for arm in ("left", "right") for name in (*PIPER_JOINTS, PIPER_GRIPPER)),
    (f"left_{PIPER_GRIPPER}", f"right_{PIPER_GRIPPER}"),
    PIPER_GRIPPER_OPEN,
    "piper_dual",
    30.0,
)


def disconnect_piper_cameras_too() -> bool:
    """Make ``PiperFollower.disconnect`` also disconnect the robot's cameras; True once it does.

    lerobot-robot-wego-piper 0.3.1's ``disconnect`` shuts its camera thread pool down and disconnects the arm,
    but never the cameras. Their read threads (lerobot's cameras run one daemon thread each, which decodes
    frames in OpenCV with the GIL released) are then still running when ``lerobot-rollout`` exits; a thread
    caught inside ``cv2.imdecode`` by the interpreter's shutdown is killed in a C++ destructor and aborts the
    process ("terminate called without an active exception", SIGABRT) after the rollout has finished. The
    cameras are disconnected after the arm, each one on its own, so one failing camera does not keep the
    others running. Does nothing where the plugin is not installed; applying it twice is harmless.
    """
    try:
        from lerobot_robot_piper.piper_follower import PiperFollower
    except ImportError:
        return False
    original = PiperFollower.disconnect
    if getattr(original, "disconnects_cameras", False):
        return True

    @functools.wraps(original)
    def disconnect(self, *args, **kwargs):
        try:
            return original(self, *args, **kwargs)
        finally:
            for name, camera in getattr(self, "cameras", {}).items():
                if camera.is_connected or getattr(camera, "thread", None) is not None:
                    try:
                        camera.disconnect()
                    except Exception as err:  # the next camera still gets disconnected
                        logger.warning(
                            "Piper camera %r did not disconnect: %s: %s", name, type(err).__name__, err
                        )

    disconnect.disconnects_cameras = True
    PiperFollower.disconnect = disconnect
    return True
