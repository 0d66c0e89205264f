import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from lerobot_contactguard.attempts import DatasetSource, TriggerConfig
from lerobot_contactguard.scripts.contactguard_attempts import AttemptsConfig, main, run

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: shared test helpers
from attempts.grasp_data import make_grasp_dataset, piper_root_or_skip
from helpers.cli import main_error

PROG = "contactguard-attempts"

ENV = {**os.environ, "HF_HUB_OFFLINE": "1"}


def run_cli(*args):
    cmd = [sys.executable, "-m", "lerobot_contactguard.scripts.contactguard_attempts", *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=300)


@pytest.mark.slow
def test_piper_recording_two_closures_weak_labels(tmp_path):
    out = tmp_path / "attempts.json"
    result = run_cli(
        f"--dataset.root={piper_root_or_skip()}",
        "--trigger.preset=piper",
        "--labels.source=weak",
        f"--output={out}",
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(out.read_text())
    first, second = report["attempts"]
    assert 150 <= first["closure_frame"] <= 180 and 215 <= second["closure_frame"] <= 240
    assert (first["label"], second["label"]) == (1, 0)
    assert first["weak"] and second["weak"]
    assert [s["closure_frame"] for s in report["skipped"]] == [0]
    assert report["trigger"]["gripper_names"] == ["gripper.pos"]
    table = result.stdout.splitlines()
    assert "failure" in table[1] and "success" in table[2]


@pytest.mark.slow
def test_csv_output_and_bad_input(tmp_path):
    root = tmp_path / "ds"
    make_grasp_dataset(root, [{"n_frames": 60, "closures": [(25, True)]}, {"n_frames": 40, "closures": []}])
    out = tmp_path / "a.csv"
    result = run_cli(
        f"--dataset.root={root}",
        "--labels.source=episode_field",
        "--k_pre=5",
        "--horizon=10",
        f"--output={out}",
    )
    assert result.returncode == 0, result.stderr
    rows = list(csv.DictReader(out.open()))
    assert [(r["episode_index"], r["closure_frame"], r["label"], r["label_source"]) for r in rows] == [
        ("0", "25", "0", "episode_field")
    ]
    none = run_cli(f"--dataset.root={root}", "--dataset.episodes=[1]")
    assert none.returncode != 0 and "No grasp attempts found" in none.stderr


def test_gripper_name_not_in_action_names(tmp_path):
    root = tmp_path / "ds"
    make_grasp_dataset(root, [{"n_frames": 20, "closures": [(10, True)]}])
    trigger = TriggerConfig(preset="custom", grippers=["hand.pos"], close_threshold=1.0)
    with pytest.raises(ValueError, match=r"'hand\.pos' is not among the action names"):
        run(AttemptsConfig(dataset=DatasetSource(root=root), trigger=trigger))


def test_cli_reports_bad_flags_in_one_line(capsys, tmp_path):
    argv = ["--trigger.preset=ur5", f"--dataset.root={tmp_path}"]
    assert "Unknown trigger preset 'ur5'" in main_error(main, argv, capsys, PROG)
