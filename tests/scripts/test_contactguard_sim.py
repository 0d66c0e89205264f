"""``contactguard-sim`` bad input: one clear error line naming the bad value, exit code 2, nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers.cli import main_error

from lerobot_contactguard.scripts.contactguard_sim import main

PROG = "contactguard-sim"


@pytest.mark.parametrize(
    ("flag", "message"),
    [
        ("--scene.task=stack_blocks", "Unknown task 'stack_blocks'"),
        ("--scene.cameras=[top,front]", "Unknown camera name(s) ['front']"),
        ("--perturbations.mode_weights={teleport: 1.0}", "Unknown perturbation mode(s) ['teleport']"),
        ("--scene.action_repeat=3", "action_repeat=3"),
    ],
)
def test_bad_flags_exit_with_a_clear_error(tmp_path: Path, capsys, flag: str, message: str):
    out = tmp_path / "out"
    assert message in main_error(main, [f"--output_dir={out}", flag], capsys, PROG)
    assert not out.exists()


def test_existing_output_folder_is_refused(tmp_path: Path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "keep.txt").write_text("user data")
    err = main_error(main, [f"--output_dir={out}", "--workers=1"], capsys, PROG)
    assert "refusing to overwrite" in err and str(out) in err
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
