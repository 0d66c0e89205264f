"""The ContactGuard latent world model, lerobot policy type ``contactguard_wm``."""

from .configuration_contactguard_wm import ContactGuardWMConfig
from .modeling_contactguard_wm import ContactGuardWMPolicy, load_world_model
from .processor_contactguard_wm import make_contactguard_wm_pre_post_processors

__all__ = [
    "ContactGuardWMConfig",
    "ContactGuardWMPolicy",
    "load_world_model",
    "make_contactguard_wm_pre_post_processors",
]
