"""Generator throughput, for the project's benchmark script."""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from lerobot_contactguard.sim.generate import GenerationConfig, generate
from lerobot_contactguard.sim.scene import SceneConfig


def measure_generation_throughput(
    n_episodes: int = 8,
    workers: int = 2,
    image_size: int = 96,
    video: bool = True,
    seed: int = 0,
) -> dict:
    """Generate ``n_episodes`` (one split, in a temporary folder) and time it end to end.

    Returns a JSON-ready dict: ``frames``, ``episodes``, ``seconds``, ``frames_per_s``, ``episodes_per_s``
    and the settings. The time includes worker start-up, simulation, rendering and dataset writing.
    """
    if n_episodes < 1:
        raise ValueError(f"n_episodes={n_episodes} must be >= 1.")
    with tempfile.TemporaryDirectory(prefix="contactguard_sim_bench_") as tmp:
        cfg = GenerationConfig(
            output_dir=Path(tmp) / "out",
            world_model_episodes=n_episodes,
            probe_train_episodes=0,
            probe_val_episodes=0,
            probe_test_episodes=0,
            seed=seed,
            workers=workers,
            video=video,
        )
        cfg = replace(cfg, scene=SceneConfig(image_height=image_size, image_width=image_size))
        start = time.perf_counter()
        roots = generate(cfg)
        seconds = time.perf_counter() - start
        info = json.loads((roots["world_model"] / "meta" / "info.json").read_text())
        frames = int(info["total_frames"])
    return {
        "episodes": n_episodes,
        "frames": frames,
        "seconds": round(seconds, 2),
        "frames_per_s": round(frames / seconds, 1),
        "episodes_per_s": round(n_episodes / seconds, 3),
        "workers": workers,
        "image_size": image_size,
        "cameras": len(cfg.scene.cameras),
        "fps": cfg.scene.fps,
        "video": video,
    }
