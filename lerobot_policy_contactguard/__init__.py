"""Entry module that lerobot's plugin discovery imports (distribution ``lerobot_policy_contactguard``).

Importing it registers the ``contactguard_wm`` and ``contactguard_guarded`` policy types and the
``contactguard_aloha_sim`` robot with lerobot's config registries.
"""

import lerobot_contactguard  # noqa: F401  (registration happens on import)
