import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from attempts.grasp_data import make_grasp_dataset, piper_root_or_skip
from helpers.cli import command_error, main_error

from lerobot_contactguard.attempts import DatasetSource
from lerobot_contactguard.robots.trigger import TriggerConfig
from lerobot_contactguard.scripts.contactguard_attempts import AttemptsConfig, main, run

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


# ----- bad input a user meets (issue 13, cases 2, 11, 12, 15) -------------------------------------------------
@pytest.fixture(scope="module")
def grasp_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("attempts_cli") / "ds"
    make_grasp_dataset(
        root, [{"n_frames": 60, "closures": [(25, True)]}, {"n_frames": 60, "closures": [(30, False)]}]
    )
    return root


@pytest.mark.slow
def test_the_label_file_is_never_the_output_and_no_file_is_overwritten(grasp_root, tmp_path):
    labels = tmp_path / "hand.csv"
    labels.write_text("episode_index,attempt_index,label,annotator\n0,0,0,ann\n1,0,1,bob\n")
    before = labels.read_text()
    common = [f"--dataset.root={grasp_root}", "--k_pre=5", "--horizon=10", "--labels.source=file"]
    same = run_cli(*common, f"--labels.path={labels}", f"--output={labels}", "--overwrite=true")
    assert "is the label file --labels.path" in command_error(same, PROG)
    assert labels.read_text() == before

    mine = tmp_path / "mine.json"
    mine.write_text('{"my": "notes"}')
    refused = run_cli(*common, f"--labels.path={labels}", f"--output={mine}")
    assert "exists; choose a new file, or pass --overwrite=true" in command_error(refused, PROG)
    forced = run_cli(*common, f"--labels.path={labels}", f"--output={mine}", "--overwrite=true")
    assert "was not written by contactguard-attempts" in command_error(forced, PROG)
    assert mine.read_text() == '{"my": "notes"}'

    out = tmp_path / "attempts.csv"
    assert run_cli(*common, f"--labels.path={labels}", f"--output={out}").returncode == 0
    again = run_cli(*common, f"--labels.path={labels}", f"--output={out}", "--overwrite=true")
    assert again.returncode == 0, again.stderr  # its own output may be replaced
    assert [r["label"] for r in csv.DictReader(out.open())] == ["0", "1"]


@pytest.mark.slow
def test_a_window_the_probe_cannot_read_is_refused_before_any_work(tmp_path):
    result = run_cli(f"--dataset.root={tmp_path / 'not_read'}", "--k_pre=40", "--horizon=10")
    assert "`horizon` (K=10) must exceed `k_pre` (40)" in command_error(result, PROG)


@pytest.mark.slow
def test_an_episode_the_dataset_lacks_is_named(grasp_root):
    result = run_cli(f"--dataset.root={grasp_root}", "--dataset.episodes=[99]", "--k_pre=5", "--horizon=10")
    message = command_error(result, PROG)
    assert "--dataset.episodes=[99]" in message and "has episodes 0..1, not [99]" in message


def test_a_truncated_parquet_file_is_named(grasp_root, tmp_path, capsys):
    root = Path(shutil.copytree(grasp_root, tmp_path / "ds"))
    (data,) = sorted((root / "data").rglob("*.parquet"))
    data.write_bytes(data.read_bytes()[:300])
    message = main_error(main, [f"--dataset.root={root}", "--k_pre=5", "--horizon=10"], capsys, PROG)
    assert f"{data} is not a readable parquet file" in message


def test_a_dataset_copied_without_its_videos_names_them(tmp_path, capsys):
    root = Path(
        shutil.copytree(piper_root_or_skip(), tmp_path / "piper", ignore=shutil.ignore_patterns("*.mp4"))
    )
    message = main_error(main, [f"--dataset.root={root}", "--trigger.preset=piper"], capsys, PROG)
    assert "lacks" in message and "video file(s)" in message and ".mp4" in message and "videos/" in message


def test_a_bad_label_value_names_the_file_and_the_row(grasp_root, tmp_path, capsys):
    labels = tmp_path / "labels.csv"
    labels.write_text("episode_index,attempt_index,label\n0,0,1\n1,0,0.7\n")
    argv = [
        f"--dataset.root={grasp_root}",
        "--k_pre=5",
        "--horizon=10",
        "--labels.source=file",
        f"--labels.path={labels}",
    ]
    message = main_error(main, argv, capsys, PROG)
    assert f"{labels}: row 1 (line 3) has label '0.7'" in message
