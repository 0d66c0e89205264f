from pathlib import Path

import numpy as np
import pytest
from helpers.fit_data import make_fit_data

from lerobot_contactguard.attempts import DatasetSource, LabelConfig
from lerobot_contactguard.features import encode_labelled_attempts
from lerobot_contactguard.fit import FitConfig, fit_guard
from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.robots.trigger import TriggerConfig
from lerobot_contactguard.world_model import load_world_model


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    return make_fit_data(tmp_path_factory.mktemp("fit"))


def _config(base: Path, out: Path, val: str = "val", fit_on: str = "forecast") -> FitConfig:
    return FitConfig(
        fit_on=fit_on,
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
        "fit_on": "forecast",  # the paper's: the probe reads z_hat_{t+K} of the training attempts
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


def test_fit_on_future_fits_the_probe_on_the_training_attempts_real_future_latents(setup):
    forecast = fit_guard(_config(setup, setup / "guard_forecast"))
    future = fit_guard(_config(setup, setup / "guard_future", fit_on="future"))
    wm = load_world_model(setup / "wm")
    trigger = TriggerConfig(preset="piper").build(wm.config.action_feature_names)
    train = encode_labelled_attempts(
        wm, DatasetSource(root=setup / "train"), trigger, LabelConfig(source="weak"), 5, 10, future=True
    )
    np.testing.assert_allclose(future.probe.mean, train.future_latent().mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(forecast.probe.mean, train.predicted_latent(wm).mean(0), rtol=1e-5, atol=1e-6)
    assert not np.allclose(future.probe.mean, forecast.probe.mean)
    assert future.probe.metadata["fit_on"] == "future" and forecast.probe.metadata["fit_on"] == "forecast"
    assert future.metadata.probe_training["fit_on"] == "future"
    loaded = ContactGuard.from_pretrained(setup / "guard_future")  # the guard reads the forecast as ever
    assert loaded.probe.metadata["fit_on"] == "future" and loaded.tau == pytest.approx(future.tau)


def test_an_unknown_fit_on_is_named(setup):
    with pytest.raises(ValueError, match=r"--fit_on must be one of \['forecast', 'future'\], got 'real'"):
        _config(setup, setup / "guard_bad", fit_on="real")
