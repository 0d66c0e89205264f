"""The benchmark's simulated bimanual ALOHA (gym-aloha's two ViperX arms): names and gripper convention.

Gripper convention (gym-aloha's, kept unchanged in datasets, the sim Robot and the gym env): the gripper
command and state (action / observation.state dims 6 and 13) are *normalised openings*, 1.0 = fully open,
0.0 = fully closed. A closure is the command crossing ``GRIPPER_CLOSE_THRESHOLD`` from above
(``GRIPPER_CLOSED_BELOW = True``); the ``aloha_sim`` trigger preset counts it once the command has been
above ``GRIPPER_CLOSE_THRESHOLD + GRIPPER_HYSTERESIS``.
"""

from lerobot_contactguard.robots.presets import TriggerPreset

ARMS = ("left", "right")
ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate", "gripper")
JOINT_NAMES = tuple(f"{arm}_{joint}.pos" for arm in ARMS for joint in ARM_JOINTS)
"""The 14 state / action names: 6 joint angles (rad) and the normalised gripper opening per arm."""

GRIPPER_ACTION_INDICES = (6, 13)
"""Indices of the left and right gripper in the 14-d state / action."""

GRIPPER_OPEN = 1.0
"""Normalised gripper command for fully open."""

GRIPPER_CLOSED = 0.0
"""Normalised gripper command for fully closed."""

GRIPPER_CLOSE_THRESHOLD = 0.5
"""A gripper command below this value counts as closed (closure = first crossing from above)."""

GRIPPER_CLOSED_BELOW = True
"""True: smaller gripper values are more closed."""

GRIPPER_HYSTERESIS = 0.1
"""Opening margin (normalised): a closure counts once the command was above 0.6. The scripted policy opens
to 1.0 and closes to 0.0 + grip in a ramp, so every attempt is armed; a command wavering around 0.5 fires
once."""

ALOHA_SIM_TRIGGER = TriggerPreset(
    "aloha_sim",
    tuple(JOINT_NAMES[i] for i in GRIPPER_ACTION_INDICES),
    GRIPPER_CLOSE_THRESHOLD,
    GRIPPER_CLOSED_BELOW,
    GRIPPER_HYSTERESIS,
    len(JOINT_NAMES),
    "ALOHA sim, 14-d, normalised gripper opening 0=closed 1=open",
    GRIPPER_ACTION_INDICES,
)

PRESETS = (ALOHA_SIM_TRIGGER,)
