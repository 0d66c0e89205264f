"""The tiny simulated benchmark the sim tests generate, and how to read a split back."""

from pathlib import Path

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


def load_split(root: Path, split: str):
    """A split read back through lerobot's own loader."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(f"local/contactguard_sim_{split}", root=root / split)
