from pathlib import Path

import numpy as np
import pytest
from helpers.fit_data import make_fit_data
from sklearn.metrics import roc_auc_score
from sklearn.model_selection import StratifiedGroupKFold

from lerobot_contactguard.attempts import DatasetSource, LabelConfig
from lerobot_contactguard.features import encode_labelled_attempts
from lerobot_contactguard.fit import FitConfig, fit_guard
from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.probe import FailureProbe, ProbeConfig
from lerobot_contactguard.robots.trigger import TriggerConfig
from lerobot_contactguard.world_model import load_world_model


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    return make_fit_data(tmp_path_factory.mktemp("fit"))


def _config(base: Path, out: Path, val: str | None = "val", fit_on: str = "forecast", **kw) -> FitConfig:
    return FitConfig(
        fit_on=fit_on,
        world_model=base / "wm",
        train=DatasetSource(root=base / "train"),
        val=DatasetSource(root=None if val is None else base / val),
        trigger=TriggerConfig(preset="piper"),
        labels=LabelConfig(source="weak"),
        k_pre=5,
        horizon=10,
        output_dir=out,
        **kw,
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
        "tau_from": "val",  # the paper's: tau on the validation attempts
        "threshold": "youden",
        "tau_resamples": 300,  # the median of Youden's tau on 300 resamples of the validation split
        "calibration": guard.probe.calibration,  # P(fail) calibrated on the validation scores
        "C": 1.0,  # the paper's, fixed
        "train_root": str(setup / "train"),
        "train_episodes": None,  # every episode of train_root
        "val_root": str(setup / "val"),
        "val_episodes": None,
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


def _encoded(base: Path, split: str, future: bool | str = False):
    wm = load_world_model(base / "wm")
    trigger = TriggerConfig(preset="piper").build(wm.config.action_feature_names)
    return wm, encode_labelled_attempts(
        wm, DatasetSource(root=base / split), trigger, LabelConfig(source="weak"), 5, 10, future=future
    )


def test_tau_from_out_of_fold_keeps_the_probe_and_chooses_tau_on_held_out_folds(setup):
    by_val = fit_guard(_config(setup, setup / "guard_tau_val"))
    pooled = fit_guard(_config(setup, setup / "guard_tau_oof", tau_from="out_of_fold", tau_fold_seeds=[0, 1]))
    np.testing.assert_array_equal(pooled.probe.coef, by_val.probe.coef)  # the probe is fit on train alone
    # tau by hand: 5 folds of the 5 episodes (train's 3, val's 2), each fold's probe fit on the other
    # four episodes' forecasts and scoring the held-out one's
    wm, train = _encoded(setup, "train")
    _, val = _encoded(setup, "val")
    x = np.concatenate([train.predicted_latent(wm), val.predicted_latent(wm)])
    y = np.concatenate([train.labels, val.labels])
    groups = np.concatenate([train.episode_index, val.episode_index + train.episode_index.max() + 1])
    oof = np.full((2, len(y)), np.nan)
    for s in (0, 1):
        for fit_rows, held_out in StratifiedGroupKFold(5, shuffle=True, random_state=s).split(x, y, groups):
            oof[s, held_out] = (
                FailureProbe(ProbeConfig()).fit(x[fit_rows], y[fit_rows]).predict_proba(x[held_out])
            )
    expected = FailureProbe(ProbeConfig())
    raw_tau = expected.threshold_on_scores(y, oof, interval=True, out_of_fold=True)
    expected.calibrate(y, oof)  # the Platt map on the same out-of-fold scores, tau mapped through it
    assert (
        pooled.probe.calibration == pytest.approx(expected.calibration) and expected.calibration["slope"] > 0
    )
    assert pooled.tau == pytest.approx(expected.tau) and expected.tau != pytest.approx(raw_tau)
    # the same vetoes as the uncalibrated probe at its tau
    raw = FailureProbe(ProbeConfig()).fit(train.predicted_latent(wm), train.labels)
    np.testing.assert_array_equal(pooled.probe.predict_proba(x) > pooled.tau, raw.predict_proba(x) > raw_tau)
    m = pooled.probe.val_metrics
    assert (m["attempts"], m["fold_assignments"], m["n"]) == (10, 2, 20)
    assert (m["tau_low"], m["tau_high"]) == pytest.approx(
        (expected.val_metrics["tau_low"], expected.val_metrics["tau_high"])
    )
    loaded = ContactGuard.from_pretrained(setup / "guard_tau_oof")
    assert loaded.tau == pytest.approx(pooled.tau)
    assert loaded.probe.metadata["tau_from"] == "out_of_fold"
    assert loaded.metadata.probe_training["tau_from"] == "out_of_fold"
    assert (
        "out_of_fold_auc" in loaded.metadata.offline_metrics
        and "val_auc" not in loaded.metadata.offline_metrics
    )
    card = (setup / "guard_tau_oof" / "README.md").read_text()
    assert (
        "On the out-of-fold scores that chose tau (10 attempts under 2 fold assignments, 20 scores pooled)"
        in card
    )
    assert "P(fail) is calibrated on these scores (Platt: sigmoid(" in card


def test_a_c_grid_with_fit_on_future_is_chosen_on_the_out_of_fold_forecasts_it_is_scored_on(setup):
    grid = [0.001, 0.1, 1000.0]
    guard = fit_guard(
        _config(
            setup,
            setup / "guard_future_grid",
            fit_on="future",
            tau_from="out_of_fold",
            tau_fold_seeds=[0, 1],
            probe=ProbeConfig(C_grid=grid),
        )
    )
    # by hand: each C's out-of-fold P(fail), every fold's probe fit on the real z_{t+K} of the other
    # episodes' attempts and scoring the held-out ones' forecasts z_hat_{t+K}
    wm, train = _encoded(setup, "train", future="last")
    _, val = _encoded(setup, "val", future="last")
    future = np.concatenate([train.future_latent(), val.future_latent()])
    forecast = np.concatenate([train.predicted_latent(wm), val.predicted_latent(wm)])
    y = np.concatenate([train.labels, val.labels])
    groups = np.concatenate([train.episode_index, val.episode_index + train.episode_index.max() + 1])
    auc = {}
    for c in grid:
        oof = np.full((2, len(y)), np.nan)
        for s in (0, 1):
            for fit_rows, held_out in StratifiedGroupKFold(5, shuffle=True, random_state=s).split(
                future, y, groups
            ):
                probe = FailureProbe(ProbeConfig(C=c)).fit(future[fit_rows], y[fit_rows])
                oof[s, held_out] = probe.predict_proba(forecast[held_out])
        auc[c] = np.mean([roc_auc_score(y, row) for row in oof])
    assert guard.probe.cv_auc == pytest.approx(auc)
    best = max(auc.values())
    assert min(c for c in grid if auc[c] == best) == guard.probe.C
    assert guard.probe.C_chosen_by == "out-of-fold AUC of the forecasts of train and val"
    loaded = ContactGuard.from_pretrained(setup / "guard_future_grid")
    assert loaded.probe.C == guard.probe.C and loaded.probe.C_chosen_by == guard.probe.C_chosen_by
    assert loaded.metadata.probe_training["C_chosen_by"] == guard.probe.C_chosen_by
    assert (
        "C_chosen_by = `out-of-fold AUC of the forecasts"
        in (setup / "guard_future_grid" / "README.md").read_text()
    )


def test_tau_from_out_of_fold_needs_no_validation_split(setup):
    guard = fit_guard(_config(setup, setup / "guard_no_val", val=None, tau_from="out_of_fold", tau_folds=3))
    counts = guard.metadata.probe_training
    assert (counts["train_attempts"], counts["val_attempts"], counts["val_root"]) == (6, 0, None)
    assert guard.probe.val_metrics["attempts"] == 6 and guard.probe.val_metrics["fold_assignments"] == 5
    one = fit_guard(
        _config(setup, setup / "guard_one_seed", tau_from="out_of_fold", tau_folds=3, tau_fold_seeds=[3])
    )  # one fold assignment is still out of fold, and the card says so
    assert one.probe.val_metrics["fold_assignments"] == 1
    assert (
        "On the out-of-fold scores that chose tau (10 attempts under 1 fold assignment, 10 scores pooled)"
        in (setup / "guard_one_seed" / "README.md").read_text()
    )


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"tau_from": "test"}, r"--tau_from must be one of \['val', 'out_of_fold'\], got 'test'"),
        ({"val": None}, r"--tau_from=val chooses tau on the validation attempts: pass --val.root=DIR"),
        ({"cross_fit": Path("stage2")}, r"--cross_fit is read only by --tau_from=out_of_fold"),
        ({"tau_from": "out_of_fold", "tau_folds": 1}, r"--tau_folds must be >= 2, got 1"),
        ({"tau_from": "out_of_fold", "tau_fold_seeds": []}, r"--tau_fold_seeds must name at least one seed"),
        (
            {"fit_on": "future", "probe": ProbeConfig(C_grid=[0.1, 1.0])},
            r"--probe.C_grid=\[0.1, 1.0\] with --fit_on=future is chosen on out-of-fold forecasts .* pass "
            r"--tau_from=out_of_fold \(a CV on the real futures would choose the C that reads the future best",
        ),
    ],
)
def test_bad_tau_options_are_named(setup, kw, message):
    with pytest.raises(ValueError, match=message):
        _config(setup, setup / "guard_bad_tau", **kw)


def test_a_cross_fit_folder_without_a_second_stage_is_named_before_encoding(setup):
    with pytest.raises(FileNotFoundError, match=r"--cross_fit: .*wm has no train_predictor.json"):
        _config(setup, setup / "guard_bad_cf", tau_from="out_of_fold", cross_fit=setup / "wm")


def test_too_few_attempts_for_the_tau_folds_are_named(setup):
    with pytest.raises(ValueError, match=r"6-fold CV needs >= 6 attempts of each class, got \[5, 5\]"):
        fit_guard(_config(setup, setup / "guard_few", tau_from="out_of_fold", tau_folds=6))
    assert not (setup / "guard_few").exists()


def test_one_dataset_splits_by_episode_and_guard_json_records_the_episodes(setup):
    """train and val from one dataset's episodes: the attempts of each split's episodes only, recorded."""
    out = setup / "guard_one_dataset"
    cfg = _config(setup, out)
    cfg.train, cfg.val = (DatasetSource(root=setup / "train", episodes=e) for e in ([0, 1], [2]))
    guard = fit_guard(cfg)
    fitted = guard.metadata.probe_training
    assert (fitted["train_attempts"], fitted["val_attempts"]) == (4, 2)  # two attempts per episode
    assert (fitted["train_root"], fitted["val_root"]) == (str(setup / "train"),) * 2
    assert (fitted["train_episodes"], fitted["val_episodes"]) == ([0, 1], [2])
    assert ContactGuard.from_pretrained(out).metadata.probe_training == fitted


@pytest.mark.parametrize(
    "train_episodes, val_episodes, shared",
    [([0, 1], [1, 2], r"\[1\]"), (None, [2], r"\[2\]"), ([0], None, r"\[0\]")],
)
def test_a_validation_split_with_training_episodes_is_refused(setup, train_episodes, val_episodes, shared):
    """The same root and a shared episode (None: every episode) would choose tau on attempts the probe was fit
    on; the error names the episodes, before anything is encoded or written."""
    out = setup / "guard_overlap"
    with pytest.raises(
        ValueError, match=rf"--train.root=.*train and --val.root=.*train both read episodes {shared}"
    ):
        FitConfig(
            world_model=setup / "wm",
            train=DatasetSource(root=setup / "train", episodes=train_episodes),
            val=DatasetSource(root=setup / "train", episodes=val_episodes),
            trigger=TriggerConfig(preset="piper"),
            labels=LabelConfig(source="weak"),
            output_dir=out,
        )
    assert not out.exists()
