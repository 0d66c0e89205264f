from pathlib import Path

import pytest
from helpers.fit_data import make_fit_data

from lerobot_contactguard.attempts import DatasetSource, LabelConfig
from lerobot_contactguard.fit import FitConfig, fit_guard
from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.robots.trigger import TriggerConfig


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    return make_fit_data(tmp_path_factory.mktemp("fit"))


def _config(base: Path, out: Path, val: str = "val") -> FitConfig:
    return FitConfig(
        world_model=base / "wm",
        train=DatasetSource(root=base / "train"),
        val=DatasetSource(root=base / val),
        trigger=TriggerConfig(preset="piper"),
        labels=LabelConfig(source="weak"),
        k_pre=5,
        horizon=10,
        output_dir=out,
    )


def test_fit_guard_records_what_it_was_fit_on_and_never_refits_into_its_directory(setup):
    out = setup / "guard"
    guard = fit_guard(_config(setup, out))
    assert guard.metadata.probe_training == {
        "train_attempts": 6,  # 3 episodes x (a failed closure at frame 12, a held one at 38)
        "train_failures": 3,
        "train_weak": 6,
        "val_attempts": 4,
        "val_failures": 2,
        "val_weak": 4,
        "threshold": "youden",
        "tau_resamples": 300,  # the median of Youden's tau on 300 resamples of the validation split
        "C": 1.0,  # the paper's, fixed
        "train_root": str(setup / "train"),
        "val_root": str(setup / "val"),
    }
    assert guard.metadata.offline_metrics["val_n"] == 4
    loaded = ContactGuard.from_pretrained(out)
    assert loaded.tau == pytest.approx(guard.tau) and loaded.metadata == guard.metadata
    with pytest.raises(ValueError, match="exists and is not empty"):
        _config(setup, out)


def test_single_class_validation_split_is_refused(setup):
    with pytest.raises(ValueError, match="validation split has a single class"):
        fit_guard(_config(setup, setup / "guard_single", "val_ok"))
    assert not (setup / "guard_single").exists()
