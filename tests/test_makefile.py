"""`make setup`, as a new user runs it: a disk without room for the environment is named before pip starts."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_setup_names_the_folder_without_room_and_creates_no_environment(tmp_path: Path):
    venv = tmp_path / "venv"
    result = subprocess.run(
        ["make", "-C", str(REPO), "setup", f"VENV={venv}", "MIN_FREE_GB=1000000"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode != 0
    assert f"error: {tmp_path} has " in result.stdout, result.stdout + result.stderr
    assert "GiB free; a new" in result.stdout and "needs about 1000000 GiB" in result.stdout
    assert not venv.exists()
