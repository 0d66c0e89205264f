"""The ContactGuard latent world model, lerobot policy type ``contactguard_wm``.

Importing this package registers the config; the model and processor modules load on first use.
"""

from .configuration_contactguard_wm import ContactGuardWMConfig

__all__ = [
    "ContactGuardWMConfig",
    "ContactGuardWMPolicy",
    "load_world_model",
    "make_contactguard_wm_pre_post_processors",
    "save_world_model",
]

_LAZY = {
    "ContactGuardWMPolicy": "modeling_contactguard_wm",
    "load_world_model": "modeling_contactguard_wm",
    "save_world_model": "modeling_contactguard_wm",
    "make_contactguard_wm_pre_post_processors": "processor_contactguard_wm",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
