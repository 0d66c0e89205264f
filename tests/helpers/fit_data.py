"""Grasp datasets and a tiny world model for fitting guards (tests of ``fit.py`` and contactguard-fit).

``make_fit_data(base)`` writes ``train`` (3 episodes), ``val`` (2) and ``val_ok`` (1, successes only): every
train / val episode fails its closure at frame 12 and holds the one at frame 38 (weak labels, piper trigger);
and a world model ``wm`` built on train's features.
"""

from pathlib import Path

from attempts.grasp_data import make_grasp_dataset
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

from helpers.tiny_guard import tiny_world_model
from lerobot_contactguard.world_model import ContactGuardWMPolicy


def fit_world_model(meta: LeRobotDatasetMetadata, seed: int = 0) -> ContactGuardWMPolicy:
    """The tiny world model (as built, AdaLN-zero) for the dataset described by ``meta``."""
    return tiny_world_model(meta, seed=seed, adaln_std=None)


def make_fit_data(base: Path) -> Path:
    """The three datasets and ``wm/`` under ``base``; returns ``base``."""
    episode = {"n_frames": 50, "closures": [(12, False), (38, True)]}
    train = make_grasp_dataset(base / "train", [episode] * 3, seed=1)
    make_grasp_dataset(base / "val", [episode] * 2, seed=2)
    make_grasp_dataset(base / "val_ok", [{"n_frames": 50, "closures": [(35, True)]}], seed=3)
    fit_world_model(train.meta).save_pretrained(base / "wm")
    return base
