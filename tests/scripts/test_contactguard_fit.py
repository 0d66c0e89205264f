import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from helpers.cli import main_error
from helpers.fit_data import fit_world_model, make_fit_data
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.probe import FailureProbe
from lerobot_contactguard.scripts.contactguard_fit import main

ENV = {**os.environ, "HF_HUB_OFFLINE": "1"}


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    return make_fit_data(tmp_path_factory.mktemp("fit"))


def fit_args(base, out, val="val"):
    return [
        f"--world_model={base / 'wm'}", f"--train.root={base / 'train'}", f"--val.root={base / val}",
        "--trigger.preset=piper", "--labels.source=weak", "--k_pre=5", "--horizon=10", f"--output_dir={out}",
    ]  # fmt: skip


def run_cli(args):
    cmd = [sys.executable, "-m", "lerobot_contactguard.scripts.contactguard_fit", *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=300)


@pytest.mark.slow
def test_fit_writes_a_guard_directory_the_guard_loads(setup):
    out = setup / "guard"
    result = run_cli([*fit_args(setup, out), "--train.repo_id=org/grasps"])
    assert result.returncode == 0, result.stderr
    assert "val false-abort rate" in result.stdout and "tau on resampled val (90 %)" in result.stdout
    for name in (
        "guard.json",
        "probe.safetensors",
        "probe.json",
        "README.md",
        "world_model/config.json",
        "world_model/model.safetensors",
    ):
        assert (out / name).is_file(), name
    info, probe_meta = (
        json.loads((out / "guard.json").read_text()),
        json.loads((out / "probe.json").read_text()),
    )
    assert info["tau"] == probe_meta["tau"] and probe_meta["k_pre"] == 5 and probe_meta["horizon"] == 10
    assert probe_meta["threshold_method"] == "youden" and probe_meta["val_metrics"]["n"] == 4
    assert info["metadata"]["dataset_repo_id"] == "org/grasps"
    assert "datasets:\n- org/grasps" in (out / "README.md").read_text()
    guard = ContactGuard.from_pretrained(out)
    assert guard.tau == pytest.approx(probe_meta["tau"])
    assert guard.trigger.gripper_names == ("gripper.pos",)
    stats = [
        LeRobotDataset("local/grasps", root=setup / split).meta.stats["action"] for split in ("train", "val")
    ]
    assert info["action_range"]["min"] == np.minimum(stats[0]["min"], stats[1]["min"]).tolist()
    assert info["action_range"]["max"] == np.maximum(stats[0]["max"], stats[1]["max"]).tolist()
    assert guard.frame_shapes == {f"observation.images.{cam}": [24, 32] for cam in ("top", "wrist")}
    probe = FailureProbe.load(out, expected_fingerprint=guard.world_model.fingerprint())
    assert 0.0 <= probe.tau <= 1.0 and np.isfinite(probe.coef).all()
    # the validation scores calibrated P(fail); the summary and guard.json say with which map
    assert probe.calibration == info["metadata"]["probe_training"]["calibration"]
    summary = re.search(r"P\(fail\) calibrated on val +(.*)", result.stdout).group(1)
    assert summary == (
        "no (the scores rank backwards)"
        if probe.calibration is None
        else f"sigmoid({probe.calibration['slope']:.3g} x logit {probe.calibration['offset']:+.3g})"
    )

    other = fit_world_model(LeRobotDataset("local/grasps", root=setup / "train").meta, seed=1)
    with pytest.raises(ValueError, match="was fit on world model"):
        FailureProbe.load(out, expected_fingerprint=other.fingerprint())


@pytest.mark.slow
def test_a_c_grid_on_the_command_line_chooses_c_and_the_guard_records_it(setup):
    out = setup / "guard_grid"
    result = run_cli([*fit_args(setup, out), "--probe.C_grid=[0.01,1.0]", "--probe.cv_folds=2"])
    assert result.returncode == 0, result.stderr
    probe_meta = json.loads((out / "probe.json").read_text())
    chosen = probe_meta["C"]
    assert chosen in (0.01, 1.0) and sorted(probe_meta["cv_auc"]) == ["0.01", "1.0"]
    assert re.search(rf"probe C +{chosen:g} \(chosen by CV on train\)", result.stdout), result.stdout
    info = json.loads((out / "guard.json").read_text())
    assert info["metadata"]["probe_training"]["C"] == chosen
    assert f"C = `{chosen}`" in (out / "README.md").read_text()  # the model card says how it was fit
    assert chosen == ContactGuard.from_pretrained(out).probe.C


def test_cli_refuses_a_non_empty_output_dir(capsys, tmp_path):
    (tmp_path / "guard").mkdir()
    (tmp_path / "guard" / "notes.txt").write_text("keep me")
    argv = [f"--world_model={tmp_path}", f"--output_dir={tmp_path / 'guard'}"]
    assert "exists and is not empty" in main_error(main, argv, capsys, "contactguard-fit")
    assert (tmp_path / "guard" / "notes.txt").read_text() == "keep me"


def test_a_window_the_probe_cannot_read_is_refused_before_loading_anything(capsys, tmp_path):
    argv = [
        f"--world_model={tmp_path / 'absent'}",
        f"--output_dir={tmp_path / 'g'}",
        "--k_pre=40",
        "--horizon=10",
    ]
    message = main_error(main, argv, capsys, "contactguard-fit")
    assert "`horizon` (K=10) must exceed `k_pre` (40)" in message
    assert not (tmp_path / "g").exists()
