"""Fixed facts about the simulated ALOHA benchmark: rates, scenes, cameras, failure kinds, file names.

The robot's own facts (the 14 action names, gripper indices, open / closed values and the close threshold)
live in ``lerobot_contactguard.robots.aloha_sim``.
"""

SIM_FPS = 50
"""Control rate of gym-aloha's physics (Hz): one control step is 0.02 s of simulated time."""

TASKS = ("transfer_cube",)
"""Scenes the benchmark supports (gym-aloha task names)."""

CAMERA_NAMES = ("top", "left_wrist", "right_wrist")
"""MuJoCo cameras of the gym-aloha scene that the benchmark renders, in dataset order."""

FAILURE_KINDS = ("miss", "edge_pinch", "pushed_away", "slip")
"""Failure kinds, named as in the paper; success has failure kind ``None``."""

ATTEMPTS_FILE = "meta/contactguard_attempts.jsonl"
"""Per-attempt metadata, relative to a dataset root."""

MANIFEST_FILE = "meta/contactguard_split.json"
"""Generation manifest of one split (config, seeds, progress), relative to a dataset root."""

SPLITS = ("world_model", "probe_train", "probe_val", "probe_test")
"""Dataset splits in generation order; the index of a split enters its episode seeds."""

# TEMPORARY, for the merge of issue #11 only: evaluation/closed_loop.py, sim/env.py, sim/gym_env.py and
# sim/scripted_policy.py are being rewritten on another branch and still import these robot facts from here.
# Once their imports read `lerobot_contactguard.robots.aloha_sim`, revert the commit that added these lines.
from lerobot_contactguard.robots.aloha_sim import (  # noqa: E402, F401
    GRIPPER_CLOSE_THRESHOLD,
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    JOINT_NAMES,
)
