"""The guarded policy: ContactGuard around any chunked lerobot policy (policy type ``contactguard_guarded``).

Importing this package registers the config; the policy class is imported lazily (it loads the guard).
"""

from .configuration_contactguard_guarded import ABORT_MODES, ContactGuardGuardedConfig

__all__ = ["ABORT_MODES", "ContactGuardGuardedConfig", "GuardedPolicy"]


def __getattr__(name: str):
    if name in ("GuardedPolicy", "ContactGuardGuardedPolicy"):
        from . import modeling_contactguard_guarded

        return getattr(modeling_contactguard_guarded, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
