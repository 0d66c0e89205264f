"""ContactGuard: a pre-contact execution monitor for chunked LeRobot policies.

Importing the package registers its lerobot types: the policy types ``contactguard_wm`` (the world model),
``contactguard_guarded`` (a guarded policy) and ``contactguard_scripted`` (the benchmark's scripted pick
planner), the simulated robot ``contactguard_aloha_sim`` and the simulated env ``contactguard_aloha``. The public classes load lazily, so lerobot's plugin
discovery, which imports this package in every CLI, does not pay for them.
"""

from . import guarded, world_model  # noqa: F401  (register the lerobot policy types)
from .sim import config_robot, configuration_contactguard_scripted, env  # noqa: F401  (register the sim's types)
from .version import __version__

_LAZY = {
    "ContactGuard": "lerobot_contactguard.guard",
    "Decision": "lerobot_contactguard.guard",
    "GuardedPolicy": "lerobot_contactguard.guarded.modeling_contactguard_guarded",
    "FailureProbe": "lerobot_contactguard.probe",
    "GripperTrigger": "lerobot_contactguard.robots.trigger",
    "AttemptFeatures": "lerobot_contactguard.features",
    "ContactGuardWMConfig": "lerobot_contactguard.world_model",
    "ContactGuardWMPolicy": "lerobot_contactguard.world_model",
    "load_world_model": "lerobot_contactguard.world_model",
}

__all__ = [*_LAZY, "__version__"]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
