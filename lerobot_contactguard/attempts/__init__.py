"""Grasp attempts: attempt extraction from LeRobot datasets, and labels (the trigger is in ``robots/``)."""

from lerobot_contactguard.attempts.extract import (
    DatasetSource,
    GraspAttempt,
    SkippedClosure,
    check_window,
    extract_attempts,
)
from lerobot_contactguard.attempts.labels import LabelConfig, WeakLabelConfig, label_attempts

__all__ = [
    "DatasetSource",
    "GraspAttempt",
    "LabelConfig",
    "SkippedClosure",
    "WeakLabelConfig",
    "check_window",
    "extract_attempts",
    "label_attempts",
]
