"""Grasp attempts: gripper triggers, attempt extraction from LeRobot datasets, and labels."""

from lerobot_contactguard.attempts.extract import (
    DatasetSource,
    GraspAttempt,
    SkippedClosure,
    check_window,
    extract_attempts,
)
from lerobot_contactguard.attempts.labels import LabelConfig, WeakLabelConfig, label_attempts
from lerobot_contactguard.attempts.trigger import (
    TRIGGER_PRESETS,
    ClosureEvent,
    GripperTrigger,
    TriggerConfig,
)

__all__ = [
    "TRIGGER_PRESETS",
    "ClosureEvent",
    "DatasetSource",
    "GraspAttempt",
    "GripperTrigger",
    "LabelConfig",
    "SkippedClosure",
    "TriggerConfig",
    "WeakLabelConfig",
    "check_window",
    "extract_attempts",
    "label_attempts",
]
