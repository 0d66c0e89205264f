"""Fixtures for the simulated benchmark: one tiny benchmark generated through the CLI, one episode runner."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers.sim import TINY_PX, benchmark_flags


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
