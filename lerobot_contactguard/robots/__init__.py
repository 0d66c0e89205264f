"""Robot presets: action names and the hold / pause action of the robots ContactGuard supports."""

from .piper import PIPER, PIPER_DUAL, RobotPreset

ROBOT_PRESETS: dict[str, RobotPreset] = {preset.name: preset for preset in (PIPER, PIPER_DUAL)}

__all__ = ["PIPER", "PIPER_DUAL", "ROBOT_PRESETS", "RobotPreset"]
