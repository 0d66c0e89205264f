"""contactguard-closed-loop as a user runs it: the console command on a saved guard directory."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: shared test helpers
from helpers.closed_loop_guard import save_guard

from lerobot_contactguard.scripts.contactguard_closed_loop import main

ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}
COMMAND = str(Path(sys.executable).with_name("contactguard-closed-loop"))
SCENE_FLAGS = ["--scene.image_height=16", "--scene.image_width=16", "--scene.cameras=[top]"]

pytestmark = pytest.mark.slow


def test_the_command_runs_every_abort_mode_and_writes_the_report(tmp_path):
    guard_dir = save_guard(tmp_path / "guard", tau=0.0)
    out = tmp_path / "report"
    flags = [
        f"--guard_dir={guard_dir}", f"--output_dir={out}", "--n_episodes=1", "--pause_s=0.2",
        "--max_episode_s=4", "--replan_attempts=1", "--hold_steps=5", "--num_threads=1", *SCENE_FLAGS,
    ]  # fmt: skip
    proc = subprocess.run([COMMAND, *flags], env=ENV, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads((out / "closed_loop.json").read_text())
    assert list(report["metrics"]) == ["pause_resume", "hold", "replan"]
    assert report["config"]["pause_s"] == 0.2 and report["config"]["scene"]["cameras"] == ["top"]
    assert report["guard"]["tau"] == 0.0 and report["guard"]["fps"] == 25
    assert report["metrics"]["replan"]["replans"] == 1
    assert report["metrics"]["hold"]["outcomes_guarded"] == {"no_closure": 1}
    decisions = [json.loads(line) for line in (out / "decisions.jsonl").read_text().splitlines()]
    assert {d["abort_mode"] for d in decisions[:-1]} == {"pause_resume", "hold", "replan"}
    assert len(decisions) - 1 == sum(m["decisions"] for m in report["metrics"].values())
    assert "| `hold` |" in proc.stdout and (out / "closed_loop.png").is_file()


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--abort_modes=[stop]"], "abort_modes"),
        (["--n_episodes=0"], "n_episodes=0"),
        ([], "guard_dir is required"),
        (["--guard_dir=/nonexistent/guard"], "neither a local guard directory"),
    ],
)
def test_bad_flags_end_with_a_message(flags, message, monkeypatch, tmp_path):
    monkeypatch.setattr(sys, "argv", ["contactguard-closed-loop", f"--output_dir={tmp_path}", *flags])
    with pytest.raises(SystemExit, match=message):
        main()
