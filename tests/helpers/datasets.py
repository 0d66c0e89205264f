"""Tiny real LeRobot datasets for tests, built with ``LeRobotDataset.create`` in a temporary folder.

The images show a Gaussian blob whose position (``observation.state[:2]``) is driven by the action:
``position[f+1] = clip(position[f] + step * action[f, :2])``, so a world model can learn the dynamics.
"""

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset


def _blob(position: np.ndarray, height: int, width: int, colour: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 image of a Gaussian blob at ``position`` in [0, 1]^2, tinted ``colour``."""
    ys, xs = np.mgrid[0:height, 0:width]
    cy, cx = position[0] * (height - 1), position[1] * (width - 1)
    sigma = 0.12 * max(height, width)
    blob = np.exp(-((ys - cy) ** 2 + (xs - cx) ** 2) / (2 * sigma**2))  # (H, W)
    return (255 * blob[..., None] * colour).astype(np.uint8)


def make_dataset(
    root: str | Path,
    n_episodes: int = 2,
    n_frames: int = 24,
    cameras: Sequence[str] = ("top", "left_wrist", "right_wrist"),
    action_dim: int = 14,
    state_dim: int | None = None,
    image_shape: tuple[int, int] = (32, 40),
    fps: int = 30,
    step: float = 0.08,
    use_videos: bool = False,
    with_images: bool = True,
    repo_id: str = "local/contactguard_test",
    seed: int = 0,
) -> LeRobotDataset:
    """Write and return a finalised dataset at ``root`` (which must not exist yet).

    Args:
        root: dataset folder.
        n_episodes: episodes; n_frames: frames per episode.
        cameras: view names; features are ``observation.images.<name>`` (``"image"`` dtype, or ``"video"``
            with ``use_videos``). ``with_images=False`` writes none (for bad-input tests).
        action_dim: size of ``action`` (>= 2); state_dim: size of ``observation.state`` (default action_dim).
        image_shape: (H, W) pixels. fps: frames per second. step: blob displacement per unit action.
        seed: numpy seed of the random actions and start positions.
    """
    if action_dim < 2:
        raise ValueError(f"make_dataset needs action_dim >= 2 (the blob's velocity), got {action_dim}.")
    state_dim = action_dim if state_dim is None else state_dim
    height, width = image_shape
    dtype = "video" if use_videos else "image"
    features = {
        "action": {
            "dtype": "float32",
            "shape": (action_dim,),
            "names": [f"joint_{i}.pos" for i in range(action_dim)],
        },
        "observation.state": {
            "dtype": "float32",
            "shape": (state_dim,),
            "names": [f"joint_{i}.pos" for i in range(state_dim)],
        },
    }
    if with_images:
        for cam in cameras:
            features[f"observation.images.{cam}"] = {
                "dtype": dtype,
                "shape": (height, width, 3),
                "names": ["height", "width", "channels"],
            }
    dataset = LeRobotDataset.create(repo_id, fps, features, root=root, use_videos=use_videos)
    rng = np.random.default_rng(seed)
    colours = rng.uniform(0.4, 1.0, size=(len(cameras), 3))
    for _ in range(n_episodes):
        position = rng.uniform(0.2, 0.8, size=2)
        for _ in range(n_frames):
            action = rng.uniform(-1.0, 1.0, size=action_dim).astype(np.float32)
            state = np.zeros(state_dim, dtype=np.float32)
            state[: min(2, state_dim)] = position[: min(2, state_dim)]
            frame = {"action": action, "observation.state": state, "task": "move the blob"}
            if with_images:
                for cam, colour in zip(cameras, colours, strict=True):
                    frame[f"observation.images.{cam}"] = _blob(position, height, width, colour)
            dataset.add_frame(frame)
            position = np.clip(position + step * action[:2], 0.0, 1.0)
        dataset.save_episode()
    dataset.finalize()
    return dataset
