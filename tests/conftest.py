"""What every test shares: offline Hub and headless MuJoCo by default (set before any test module imports
huggingface_hub or mujoco), the cores shared out between pytest-xdist workers, and the one-torch-thread fixture.

Shared helpers are imported as ``helpers.*`` (pyproject's pytest ``pythonpath = ["tests"]``)."""

import os
from collections.abc import Iterator

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
"""pytest-xdist workers running the suite (1 without xdist)."""
WORKER_THREADS = max(1, (os.cpu_count() or 1) // WORKERS)
"""Threads per worker: each worker's torch (and the processes it starts) gets its share of the cores, not all of
them, so that two workers on two cores do not run four threads (set before torch is imported)."""
if WORKERS > 1:
    os.environ.setdefault("OMP_NUM_THREADS", str(WORKER_THREADS))

import torch  # noqa: E402  (after OMP_NUM_THREADS)

if WORKERS > 1:
    torch.set_num_threads(min(torch.get_num_threads(), WORKER_THREADS))


@pytest.fixture(scope="module")
def one_torch_thread() -> Iterator[None]:
    """One intra-op torch thread for a module's tests (tiny models run faster so on a shared 2-core machine);
    the previous count afterwards."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
