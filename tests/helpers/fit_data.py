"""Grasp datasets and a tiny world model for fitting guards (tests of ``fit.py`` and contactguard-fit).

``make_fit_data(base)`` writes ``train`` (3 episodes), ``val`` (2) and ``val_ok`` (1, successes only): every
train / val episode fails its closure at frame 12 and holds the one at frame 38 (weak labels, piper trigger);
and a world model ``wm`` built on train's features.
"""

from pathlib import Path

import torch
from attempts.grasp_data import make_grasp_dataset
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from lerobot.policies.factory import make_policy

from lerobot_contactguard.world_model import ContactGuardWMPolicy
from lerobot_contactguard.world_model.configuration_contactguard_wm import ContactGuardWMConfig

TINY = {"depth": 1, "patch_size": 8, "embed_dim": 48, "num_heads": 2}


def tiny_world_model(meta: LeRobotDatasetMetadata, seed: int = 0) -> ContactGuardWMPolicy:
    """A one-block contactguard_wm (32 px, D=16) for the dataset described by ``meta``."""
    torch.manual_seed(seed)
    cfg = ContactGuardWMConfig(
        image_size=32, encoder_kwargs=TINY, latent_dim=16, depth=1, heads=2, head_dim=8, ffn_dim=32,
        device="cpu", push_to_hub=False,
    )  # fmt: skip
    return make_policy(cfg, ds_meta=meta).eval()


def make_fit_data(base: Path) -> Path:
    """The three datasets and ``wm/`` under ``base``; returns ``base``."""
    episode = {"n_frames": 50, "closures": [(12, False), (38, True)]}
    train = make_grasp_dataset(base / "train", [episode] * 3, seed=1)
    make_grasp_dataset(base / "val", [episode] * 2, seed=2)
    make_grasp_dataset(base / "val_ok", [{"n_frames": 50, "closures": [(35, True)]}], seed=3)
    tiny_world_model(train.meta).save_pretrained(base / "wm")
    return base
