"""What every test shares: offline Hub and headless MuJoCo by default (set before any test module imports
huggingface_hub or mujoco), and the one-torch-thread fixture.

Shared helpers are imported as ``helpers.*`` (pyproject's pytest ``pythonpath = ["tests"]``)."""

import os
from collections.abc import Iterator

import pytest
import torch

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="module")
def one_torch_thread() -> Iterator[None]:
    """One intra-op torch thread for a module's tests (tiny models run faster so on a shared 2-core machine);
    the previous count afterwards."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
