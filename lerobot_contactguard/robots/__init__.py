"""Robot facts, the lowest layer of the package: one file per robot (or per family sharing one layout).

Each robot file (every module here but ``presets`` and ``trigger``) states its facts as constants and lists
its :class:`TriggerPreset` and :class:`RobotPreset` objects in a module-level ``PRESETS`` tuple. This
package finds those files itself, so adding a robot is adding one file:

    TRIGGER_PRESETS   name -> TriggerPreset  (``--trigger.preset``; ``custom`` included)
    ROBOT_PRESETS     name -> RobotPreset    (the guarded policy's ``robot_preset``)

Nothing here imports the rest of ``lerobot_contactguard``.
"""

import importlib
import pkgutil
from types import ModuleType

from lerobot_contactguard.robots.presets import RobotPreset, TriggerPreset

_NOT_ROBOTS = ("presets", "trigger")

CUSTOM_TRIGGER = TriggerPreset(
    "custom", description="grippers, close_threshold, closed_below, hysteresis given by the user"
)


def _robot_modules() -> list[ModuleType]:
    """The robot files of this package, imported, in name order."""
    names = sorted(m.name for m in pkgutil.iter_modules(__path__) if m.name not in _NOT_ROBOTS)
    return [importlib.import_module(f"{__name__}.{name}") for name in names]


def _collect(modules: list[ModuleType], kind: type) -> dict:
    """name -> preset of ``kind`` over the modules' ``PRESETS``; a name given twice is an error."""
    found, where = {}, {}
    for module in modules:
        if not isinstance(getattr(module, "PRESETS", None), tuple):
            raise TypeError(f"Robot file {module.__name__} must list its presets in a tuple `PRESETS`.")
        for preset in (p for p in module.PRESETS if isinstance(p, kind)):
            if preset.name in found:
                raise ValueError(
                    f"{kind.__name__} {preset.name!r} is defined in {where[preset.name]} and {module.__name__}."
                )
            found[preset.name], where[preset.name] = preset, module.__name__
    return found


def _registries() -> tuple[dict[str, TriggerPreset], dict[str, RobotPreset]]:
    modules = _robot_modules()
    triggers = _collect(modules, TriggerPreset)
    if CUSTOM_TRIGGER.name in triggers:
        raise ValueError(f"Trigger preset name {CUSTOM_TRIGGER.name!r} is reserved for user settings.")
    triggers[CUSTOM_TRIGGER.name] = CUSTOM_TRIGGER
    robots = _collect(modules, RobotPreset)
    unknown = {r.name: r.trigger_preset for r in robots.values() if r.trigger_preset not in triggers}
    if unknown:
        raise ValueError(f"Robot presets name unknown trigger presets {unknown}; known: {sorted(triggers)}.")
    return triggers, robots


TRIGGER_PRESETS, ROBOT_PRESETS = _registries()

__all__ = ["ROBOT_PRESETS", "TRIGGER_PRESETS"]
