"""Grasp attempts: attempt extraction from LeRobot datasets, labels, and ``find_attempts`` (both, from a
dataset root; the trigger is in ``robots/``)."""

from lerobot_contactguard.attempts.extract import (
    DatasetSource,
    GraspAttempt,
    SkippedClosure,
    check_window,
    extract_attempts,
)
from lerobot_contactguard.attempts.find import FoundAttempts, find_attempts
from lerobot_contactguard.attempts.labels import LabelConfig, WeakLabelConfig, label_attempts

__all__ = [
    "DatasetSource",
    "FoundAttempts",
    "GraspAttempt",
    "LabelConfig",
    "SkippedClosure",
    "WeakLabelConfig",
    "check_window",
    "extract_attempts",
    "find_attempts",
    "label_attempts",
]
