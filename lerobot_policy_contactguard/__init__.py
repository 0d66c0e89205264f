"""Entry module that lerobot's plugin discovery imports (distribution ``lerobot_policy_contactguard``).

Importing it registers the ``contactguard_wm`` and ``contactguard_guarded`` policy types and the
``contactguard_aloha_sim`` robot with lerobot's config registries, and, where the Piper plugin is installed,
makes its robot disconnect its cameras (``lerobot_contactguard.robots.piper.disconnect_piper_cameras_too``).
"""

import importlib.util

import lerobot_contactguard  # noqa: F401  (registration happens on import)

if importlib.util.find_spec("lerobot_robot_piper") is not None:
    from lerobot_contactguard.robots.piper import disconnect_piper_cameras_too

    disconnect_piper_cameras_too()
