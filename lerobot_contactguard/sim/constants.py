"""Fixed facts about the simulated ALOHA benchmark: rates, scenes, cameras, failure kinds, file names.

The robot's own facts (the 14 action names, gripper indices, open / closed values and the close threshold)
live in ``lerobot_contactguard.robots.aloha_sim``.
"""

BENCHMARK_REVISION = 3
"""Revision of what a seed generates, kept in every split's manifest (a resume of another revision is refused).
2: a re-plan follows the plan (1 blended every re-plan from the measured arm, feeding the contact into the
recorded actions). 3: video encoded without the encoder's macroblock-tree rate control, so it repeats run to run
(2's h264 frames varied at a few frames of some episodes)."""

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

LABELLED_SPLITS = SPLITS[1:3]
"""The splits whose labels fit a guard's probe and tau (probe_train, probe_val); the test split only scores
it."""
