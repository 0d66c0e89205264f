"""Fixed facts about the simulated ALOHA benchmark, in one place.

Gripper convention (gym-aloha's, kept unchanged in datasets, the Robot and the gym env): the gripper
command and state (action / observation.state dims 6 and 13) are *normalised openings*, 1.0 = fully open,
0.0 = fully closed. A closure is the command crossing ``GRIPPER_CLOSE_THRESHOLD`` from above
(``GRIPPER_CLOSED_BELOW = True``). This is what the ``aloha_sim`` trigger preset must use.
"""

SIM_FPS = 50
"""Control rate of gym-aloha's physics (Hz): one control step is 0.02 s of simulated time."""

TASKS = ("transfer_cube",)
"""Scenes the benchmark supports (gym-aloha task names)."""

CAMERA_NAMES = ("top", "left_wrist", "right_wrist")
"""MuJoCo cameras of the gym-aloha scene that the benchmark renders, in dataset order."""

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

FAILURE_KINDS = ("miss", "edge_pinch", "pushed_away", "slip")
"""Failure kinds, named as in the paper; success has failure kind ``None``."""

ATTEMPTS_FILE = "meta/contactguard_attempts.jsonl"
"""Per-attempt metadata, relative to a dataset root."""

MANIFEST_FILE = "meta/contactguard_split.json"
"""Generation manifest of one split (config, seeds, progress), relative to a dataset root."""

SPLITS = ("world_model", "probe_train", "probe_val", "probe_test")
"""Dataset splits in generation order; the index of a split enters its episode seeds."""
