"""``contactguard-sim`` bad input: one clear error line naming the bad value, exit code 2, nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest

from lerobot_contactguard.scripts.contactguard_sim import main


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
    with pytest.raises(SystemExit) as exit_info:
        main([f"--output_dir={out}", flag])
    assert exit_info.value.code == 2
    assert f"ERROR contactguard-sim: {message}" in capsys.readouterr().err
    assert not out.exists()


def test_existing_output_folder_is_refused(tmp_path: Path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "keep.txt").write_text("user data")
    with pytest.raises(SystemExit) as exit_info:
        main([f"--output_dir={out}", "--workers=1"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "refusing to overwrite" in err and str(out) in err
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
