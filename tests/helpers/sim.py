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


def assert_same_split(root_a: Path, root_b: Path, split: str) -> None:
    """The ``split`` datasets under two output roots hold the same frames, images and attempt rows."""
    import torch

    from lerobot_contactguard.sim.constants import CAMERA_NAMES
    from lerobot_contactguard.sim.report import read_attempts

    a, b = load_split(root_a, split), load_split(root_b, split)
    assert (a.num_episodes, len(a)) == (b.num_episodes, len(b))
    for key in ("action", "observation.state", "episode_success", "episode_index", "frame_index"):
        assert torch.equal(torch.stack(list(a.hf_dataset[key])), torch.stack(list(b.hf_dataset[key]))), key
    for idx in (0, len(a) // 2, len(a) - 1):
        for cam in CAMERA_NAMES:
            assert torch.equal(a[idx][f"observation.images.{cam}"], b[idx][f"observation.images.{cam}"])
    assert read_attempts(root_a / split) == read_attempts(root_b / split)
