"""Tiny LeRobot datasets with scripted grasps (Piper-like 7-d action/state), built in tmp_path.

Each closure ``(frame, held)`` drops the gripper command 100 -> 40 -> 20 -> 0 starting at ``frame`` (so the
piper trigger fires exactly at ``frame``), keeps it closed for ``hold`` frames, then reopens it. The
measured opening follows the command at ``rate`` per frame; when ``held`` an object of width ``width``
stops it, which leaves the lasting command/measurement gap that weak labels read.
"""

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

PIPER_NAMES = [f"joint{i}.pos" for i in range(1, 7)] + ["gripper.pos"]
CAMERAS = ("top", "wrist")


def gripper_tracks(
    n_frames: int,
    closures: Sequence[tuple[int, bool]],
    start_closed: bool = False,
    hold: int = 20,
    rate: float = 8.0,
    width: float = 35.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(command (T,), measured (T,)) gripper openings in Piper units (0 = closed, 100 = open)."""
    command = np.full(n_frames, 100.0)
    floor = np.zeros(n_frames)
    if start_closed:
        command[:10] = 0.0
    for frame, held in closures:
        command[frame : frame + hold] = 0.0
        command[frame : frame + 2] = [40.0, 20.0][: len(command[frame : frame + 2])]
        if held:
            floor[frame : frame + hold] = width
    measured = np.empty(n_frames)
    measured[0] = command[0]
    for t in range(1, n_frames):
        target = max(command[t - 1], floor[t - 1])
        measured[t] = measured[t - 1] + np.clip(target - measured[t - 1], -rate, rate)
    return command, measured


def make_grasp_dataset(
    root: str | Path,
    episodes: Sequence[dict],
    fps: int = 15,
    image_shape: tuple[int, int] = (24, 32),
    seed: int = 0,
) -> LeRobotDataset:
    """Writes a finalised dataset; each episode dict has ``n_frames``, ``closures`` [(frame, held)], and
    optionally ``start_closed``. Per-frame ``episode_success`` is the outcome of the latest closure."""
    height, width = image_shape
    features = {
        "action": {"dtype": "float32", "shape": (7,), "names": PIPER_NAMES},
        "observation.state": {"dtype": "float32", "shape": (7,), "names": PIPER_NAMES},
        "episode_success": {"dtype": "float32", "shape": (1,), "names": None},
        **{
            f"observation.images.{cam}": {
                "dtype": "image",
                "shape": (height, width, 3),
                "names": ["height", "width", "channels"],
            }
            for cam in CAMERAS
        },
    }
    dataset = LeRobotDataset.create("local/grasps", fps, features, root=root, use_videos=False)
    rng = np.random.default_rng(seed)
    for ep in episodes:
        n, closures = ep["n_frames"], ep["closures"]
        command, measured = gripper_tracks(n, closures, ep.get("start_closed", False))
        joints = np.cumsum(rng.normal(0, 1.0, size=(n, 6)), axis=0)
        success = np.zeros(n)
        for frame, held in closures:
            success[frame:] = float(held)
        for t in range(n):
            action = np.append(joints[t], command[t]).astype(np.float32)
            state = np.append(joints[t], measured[t]).astype(np.float32)
            shade = np.uint8(2.5 * measured[t])  # the wrist view sees the gripper opening
            frame = {
                "action": action,
                "observation.state": state,
                "episode_success": np.array([success[t]], dtype=np.float32),
                "observation.images.top": rng.integers(0, 255, size=(height, width, 3), dtype=np.uint8),
                "observation.images.wrist": np.full((height, width, 3), shade, dtype=np.uint8),
                "task": "pick",
            }
            dataset.add_frame(frame)
        dataset.save_episode()
    dataset.finalize()
    return dataset


SO101_NAMES = [
    f"{m}.pos" for m in ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll")
]
SO101_NAMES.append("gripper.pos")  # lerobot's so101_follower action order
SO101_HELD = (True, False, True)
"""Episode i of the SO-101 test dataset closes on an object (success) or on nothing (failure)."""
SO101_CLOSE_START = 25
"""Frame at which each SO-101 episode starts closing; the command first drops below 15 three frames later."""


def so101_gripper_tracks(held: bool, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(command (90,), measured (90,)) ``gripper.pos`` of one SO-101 grasp at 30 fps, as a real recording
    shows: open ~35 with jitter, a 6-frame close to ~1 on an object (the fingers stop at ~10) or to ~2 empty
    (they follow), a 40-frame hold, a 6-frame release."""
    open_value, closed = 35.0, 1.0 if held else 2.0
    command = np.concatenate(
        [
            open_value + rng.uniform(-2, 2, SO101_CLOSE_START),
            np.linspace(open_value, closed, 7)[1:],
            closed + rng.uniform(-0.2, 0.2, 40),
            np.linspace(closed, open_value, 7)[1:],
            open_value + rng.uniform(-2, 2, 13),
        ]
    )
    floor = np.where(command < 15.0, 10.0 if held else 0.0, 0.0)  # where an object stops the fingers
    measured = np.empty_like(command)
    measured[0] = command[0]
    for t in range(1, len(command)):
        target = max(command[t - 1], floor[t - 1])
        measured[t] = measured[t - 1] + np.clip(target - measured[t - 1], -8.0, 8.0)
    return command, measured


def make_so101_dataset(root: str | Path, held: Sequence[bool], seed: int = 0) -> LeRobotDataset:
    """Writes a finalised 30 fps SO-101-named dataset (action and state, no cameras), one grasp an episode;
    ``held[i]``: episode i's grasp closes on an object (success) or on nothing (failure)."""
    vector = {"dtype": "float32", "shape": (6,), "names": SO101_NAMES}
    features = {"action": dict(vector), "observation.state": dict(vector)}
    dataset = LeRobotDataset.create("local/so101_grasps", 30, features, root=root, use_videos=False)
    rng = np.random.default_rng(seed)
    for grasp in held:
        command, measured = so101_gripper_tracks(grasp, rng)
        joints = np.cumsum(rng.normal(0, 0.5, size=(len(command), 5)), axis=0)
        for t in range(len(command)):
            dataset.add_frame(
                {
                    "action": np.append(joints[t], command[t]).astype(np.float32),
                    "observation.state": np.append(joints[t], measured[t]).astype(np.float32),
                    "task": "pick",
                }
            )
        dataset.save_episode()
    dataset.finalize()
    return dataset


PIPER_ROOT = (Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "piper_pick_pen").resolve()
"""The real Piper recording, outside the repository (``<repo>/../shared/data/piper_pick_pen``)."""


def piper_root_or_skip() -> Path:
    """PIPER_ROOT, or skip the calling test where the recording is absent."""
    import pytest

    if not (PIPER_ROOT / "meta" / "info.json").is_file():
        pytest.skip(f"Piper recording not found at {PIPER_ROOT}")
    return PIPER_ROOT
