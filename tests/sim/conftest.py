"""Fixtures for the simulated benchmark: one tiny benchmark generated through the CLI, one episode runner."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

TINY_PX = 32
"""Image size of the test benchmark (px): cheap to render, still real images."""

BENCHMARK_EPISODES = {"world_model": 2, "probe_train": 4, "probe_val": 1, "probe_test": 2}
BENCHMARK_SEED = 0


def benchmark_flags(output_dir: Path, **overrides) -> list[str]:
    """``contactguard-sim`` flags of the tiny test benchmark."""
    flags = {
        "output_dir": output_dir,
        "seed": BENCHMARK_SEED,
        "workers": 1,
        "scene.image_height": TINY_PX,
        "scene.image_width": TINY_PX,
        **{f"{split}_episodes": n for split, n in BENCHMARK_EPISODES.items()},
        **overrides,
    }
    return [f"--{key}={value}" for key, value in flags.items()]


@pytest.fixture(scope="session")
def benchmark_root(tmp_path_factory) -> Path:
    """Output root of a tiny benchmark (4 splits, 3 cameras at 32 px) written by ``contactguard-sim``."""
    from lerobot_contactguard.scripts.contactguard_sim import main

    root = tmp_path_factory.mktemp("benchmark") / "out"
    main(benchmark_flags(root))
    return root


@pytest.fixture(scope="session")
def runner():
    """An episode runner with only the top camera at 32 px (for single-episode checks)."""
    from lerobot_contactguard.sim.episode import EpisodeRunner
    from lerobot_contactguard.sim.outcome import OutcomeConfig
    from lerobot_contactguard.sim.scene import SceneConfig
    from lerobot_contactguard.sim.scripted_policy import ScriptedPickConfig

    scene = SceneConfig(image_height=TINY_PX, image_width=TINY_PX, cameras=("top",))
    return EpisodeRunner(scene, ScriptedPickConfig(), OutcomeConfig(), n_action_steps=25)


def load_split(root: Path, split: str):
    """A split read back through lerobot's own loader."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(f"local/contactguard_sim_{split}", root=root / split)
