"""contactguard-closed-loop as a user runs it: the console command on a saved guard directory."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from helpers.cli import main_error
from helpers.closed_loop_guard import save_guard

from lerobot_contactguard.scripts import contactguard_closed_loop
from lerobot_contactguard.scripts.contactguard_closed_loop import main

ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}
PROG = "contactguard-closed-loop"
COMMAND = str(Path(sys.executable).with_name(PROG))
SCENE_FLAGS = ["--scene.image_height=16", "--scene.image_width=16", "--scene.cameras=[top]"]

pytestmark = pytest.mark.slow


def test_the_command_runs_every_abort_mode_and_writes_the_report(tmp_path):
    guard_dir = save_guard(tmp_path / "guard", tau=0.0)
    out = tmp_path / "report"
    flags = [
        f"--guard_dir={guard_dir}", f"--output_dir={out}", "--n_episodes=1", "--pause_s=0.2",
        "--max_episode_s=4", "--replan_attempts=1", "--hold_steps=5", "--num_threads=1", *SCENE_FLAGS,
    ]  # fmt: skip
    proc = subprocess.run([COMMAND, *flags], env=ENV, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads((out / "closed_loop.json").read_text())
    assert list(report["metrics"]) == ["pause_resume", "hold", "replan"]
    assert report["config"]["pause_s"] == 0.2 and report["config"]["scene"]["cameras"] == ["top"]
    assert report["guard"]["tau"] == 0.0 and report["guard"]["fps"] == 25
    assert report["metrics"]["replan"]["replans"] >= 1
    assert report["metrics"]["hold"]["outcomes_guarded"] == {"no_closure": 1}
    for mode, m in report["metrics"].items():
        records = [
            json.loads(line) for line in (out / "runs" / mode / "decisions.jsonl").read_text().splitlines()
        ]
        decisions = [r for r in records if r["record"] == "decision" and r["source"] != "replan"]
        assert {d["abort_mode"] for d in decisions} == {mode} and len(decisions) == m["decisions"]
        assert [r["record"] for r in records if r["record"] != "decision"] == ["episode", "summary"]
    assert "| `hold` |" in proc.stdout and (out / "closed_loop.png").is_file()
    progress = [line for line in proc.stderr.replace("\r", "\n").splitlines() if "episode" in line]
    assert any("contactguard-closed-loop: 100%" in line and "4/4" in line for line in progress), progress[-5:]
    assert any("1/4" in line for line in progress)  # episodes counted as each lerobot-eval run finishes them
    assert [t["file"] for t in report["timelines"]] == ["timeline_0.png"] and (
        out / "timeline_0.png"
    ).is_file()


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--abort_modes=[wait]"], "abort_modes"),
        (["--n_episodes=0"], "n_episodes=0"),
        ([], "guard_dir is required"),
        (["--guard_dir=/nonexistent/guard"], "neither a local guard directory"),
    ],
)
def test_bad_flags_end_with_a_message(flags, message, capsys, tmp_path):
    assert message in main_error(main, [f"--output_dir={tmp_path}", *flags], capsys, PROG)


def test_a_failed_lerobot_eval_run_is_one_error_line_and_exit_code_2(tmp_path, capsys, monkeypatch):
    def failed_run(config):
        raise RuntimeError(
            f"lerobot-eval exited with 1 (lerobot-eval ...); last lines of {config.output_dir}/log"
        )

    monkeypatch.setattr(contactguard_closed_loop, "run_closed_loop", failed_run)
    message = main_error(main, [f"--output_dir={tmp_path}", "--guard_dir=x"], capsys, PROG)
    assert message == f"lerobot-eval exited with 1 (lerobot-eval ...); last lines of {tmp_path}/log"


@pytest.mark.parametrize(
    ("interrupt", "cause"),
    [
        (KeyboardInterrupt(), "stopped by the user (Ctrl-C)"),
        (KeyboardInterrupt("signal SIGTERM"), "signal SIGTERM"),
    ],
)
def test_an_interrupt_says_that_nothing_was_written(interrupt, cause, tmp_path, capsys, monkeypatch):
    def interrupted_run(config):
        raise interrupt

    monkeypatch.setattr(contactguard_closed_loop, "run_closed_loop", interrupted_run)
    with pytest.raises(SystemExit) as info:
        main([f"--output_dir={tmp_path}", "--guard_dir=x"])
    assert info.value.code == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"{PROG}: interrupted: {cause}; nothing was written to {tmp_path} "
        "(the results of an earlier run there are unchanged)"
    )


def test_ctrl_c_ends_with_130_and_leaves_the_earlier_results(tmp_path):
    """A real SIGINT in the middle of the episodes: a one-line message, exit 130, the folder as it was."""
    guard_dir = save_guard(tmp_path / "guard", tau=0.0)
    out = tmp_path / "report"
    out.mkdir()
    earlier = {"closed_loop.md": "# an earlier report\n", "closed_loop.json": "{}\n"}
    for name, text in earlier.items():
        (out / name).write_text(text)
    flags = [
        f"--guard_dir={guard_dir}", f"--output_dir={out}", "--n_episodes=20", "--abort_modes=[hold]",
        "--num_threads=1", *SCENE_FLAGS,
    ]  # fmt: skip
    module = "lerobot_contactguard.scripts.contactguard_closed_loop"
    proc = subprocess.Popen(
        [sys.executable, "-m", module, *flags], env=ENV, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # not ignored, as in a background job
    )  # fmt: skip
    try:
        seen = []
        for line in proc.stderr:  # wait until the runs start
            seen.append(line)
            if "running 20 episodes with lerobot-eval" in line:
                break
        assert proc.poll() is None, "".join(seen)[-3000:]
        time.sleep(8.0)  # inside the first lerobot-eval run
        proc.send_signal(signal.SIGINT)
        stdout, rest = proc.communicate(timeout=60)
    finally:
        proc.kill()
    stderr = "".join(seen) + rest
    assert proc.returncode == 130, stderr[-3000:]
    interrupted = (
        f"{PROG}: interrupted: stopped by the user (Ctrl-C); nothing was written to {out} (the results"
    )
    assert interrupted in stderr
    assert "KeyboardInterrupt" not in stderr and "| `hold` |" not in stdout
    assert {
        p.name: p.read_text() for p in out.iterdir()
    } == earlier  # no staging folder, nothing half-written


def test_a_folder_with_other_files_is_refused(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    message = main_error(main, [f"--output_dir={tmp_path}", "--guard_dir=x"], capsys, PROG)
    assert "holds files contactguard-closed-loop did not write (notes.txt)" in message
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]
