"""Cross-fitted forecasts, in contactguard-eval's CV and in the forecaster study (``contactguard-bench
--only=[forecaster]``), on a small finished demo folder: a real benchmark from contactguard-sim, a tiny world
model, its second stage fitting the forecaster, and a guard contactguard-fit fits on it."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from helpers.cli import main_error
from helpers.closed_loop_guard import CAMERA
from helpers.sim import benchmark_flags
from helpers.tiny_guard import tiny_world_model
from sklearn.metrics import roc_auc_score

from lerobot_contactguard.attempts import DatasetSource, LabelConfig
from lerobot_contactguard.evaluation.forecaster_study import CONCAT, MEAN, MeanLogitProbes
from lerobot_contactguard.features import encode_labelled_attempts
from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.probe import FailureProbe, ProbeConfig
from lerobot_contactguard.scripts import contactguard_bench
from lerobot_contactguard.world_model import load_world_model, save_world_model

pytestmark = pytest.mark.slow
SPLITS = {
    "world_model_episodes": 2,
    "probe_train_episodes": 10,
    "probe_val_episodes": 8,
    "probe_test_episodes": 4,
}


@pytest.fixture(scope="module")
def demo_folder(tmp_path_factory) -> Path:
    """What contactguard-demo leaves after its second stage: simulate/, train_world_model/, train_predictor/."""
    from lerobot_contactguard.scripts.contactguard_fit import main as fit
    from lerobot_contactguard.scripts.contactguard_sim import main as simulate
    from lerobot_contactguard.scripts.contactguard_train_predictor import main as train_predictor

    run = tmp_path_factory.mktemp("study") / "demo"
    simulate(benchmark_flags(run / "simulate", **SPLITS))
    save_world_model(tiny_world_model(cameras=[CAMERA]), run / "train_world_model")
    datasets = ",".join(str(run / "simulate" / s) for s in ("world_model", "probe_train", "probe_val"))
    train_predictor(
        [
            f"--world_model={run / 'train_world_model'}",
            f"--datasets=[{datasets}]",
            f"--output_dir={run / 'train_predictor'}",
            "--num_workers=0",
            "--training.steps=2",
            "--training.eval_every=1",
            "--forecaster.fit=true",
            "--forecaster.landmarks=64",
            "--forecaster.folds=3",
            "--trigger.preset=aloha_sim",
        ]
    )
    fit(
        [
            f"--world_model={run / 'train_predictor'}",
            f"--train.root={run / 'simulate' / 'probe_train'}",
            f"--val.root={run / 'simulate' / 'probe_val'}",
            "--labels.source=sim",
            "--trigger.preset=aloha_sim",
            f"--output_dir={run / 'fit'}",
        ]
    )
    return run


def _light_eval(data: Path) -> list[str]:
    """contactguard-eval's splits of the benchmark in ``data`` and the flags that keep its run short."""
    return [
        f"--test=[{data / 'probe_test'}]",
        f"--train=[{data / 'probe_train'}]",
        f"--val=[{data / 'probe_val'}]",
        "--labels.source=sim",
        "--future_frames=false",
        "--baselines.direct_mlp=false",
        "--baselines.rnd=false",
    ]


def test_the_guards_cv_row_scores_forecasts_of_episodes_the_forecaster_left_out(demo_folder, tmp_path):
    from lerobot_contactguard.scripts.contactguard_eval import main as evaluate

    common = [
        f"--guard={demo_folder / 'fit'}",
        *_light_eval(demo_folder / "simulate"),
        "--cv.seeds=[0,1]",
        "--cv.n_folds=3",
        "--cv.n_bootstrap=100",
        "--cv.readout_every=0",
    ]
    evaluate([*common, f"--output_dir={tmp_path / 'seen'}"])
    evaluate(
        [*common, f"--cross_fit={demo_folder / 'train_predictor'}", f"--output_dir={tmp_path / 'crossfit'}"]
    )
    seen, crossfit = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("seen", "crossfit"))
    counts = crossfit["counts"]
    assert seen["cv_cross_fitted_attempts"] is None
    assert crossfit["cv_cross_fitted_attempts"] == counts["train"]["failures"] + counts["train"][
        "successes"
    ] + (
        counts["val"]["failures"] + counts["val"]["successes"]
    )  # every train and val attempt, none of the test split's (the forecaster never saw it)
    rows = {
        name: {r["name"]: r["seed_aucs"] for r in m["cross_validation"]}
        for name, m in (("seen", seen), ("crossfit", crossfit))
    }
    assert (
        rows["seen"]["Current latent"] == rows["crossfit"]["Current latent"]
    )  # only the guard's row changes
    assert rows["seen"]["ContactGuard"] != rows["crossfit"]["ContactGuard"]
    assert seen["held_out"] == crossfit["held_out"]  # the test split is scored as deployed either way
    report = (tmp_path / "crossfit" / "report.md").read_text()
    assert "by a refit of it without its episode's fold" in report
    assert "on the deployed forecaster's forecasts" in report  # a guard fit by default: on the forecasts


def test_a_guard_fit_on_the_real_futures_is_cross_validated_as_it_was_fit(demo_folder, tmp_path, capsys):
    from lerobot_contactguard.scripts.contactguard_eval import main as evaluate
    from lerobot_contactguard.scripts.contactguard_fit import main as fit

    data = demo_folder / "simulate"
    guards = {"forecast": demo_folder / "fit", "future": tmp_path / "fit_future"}
    fit(
        [
            f"--world_model={demo_folder / 'train_predictor'}",
            f"--train.root={data / 'probe_train'}",
            f"--val.root={data / 'probe_val'}",
            "--labels.source=sim",
            "--trigger.preset=aloha_sim",
            "--fit_on=future",
            f"--output_dir={guards['future']}",
        ]
    )
    common = [
        f"--test=[{data / 'probe_test'}]",
        f"--train=[{data / 'probe_train'}]",
        f"--val=[{data / 'probe_val'}]",
        "--labels.source=sim",
        "--baselines.direct_mlp=false",
        "--baselines.rnd=false",
        "--ablations.enabled=false",
        "--cv.seeds=[0,1]",
        "--cv.n_folds=3",
        "--cv.n_bootstrap=100",
        "--cv.readout_every=0",
        f"--cross_fit={demo_folder / 'train_predictor'}",
    ]
    refused = [*common, f"--guard={guards['future']}", "--future_frames=false", f"--output_dir={tmp_path}/x"]
    message = main_error(evaluate, refused, capsys, "contactguard-eval")
    assert "fit_on=future" in message and "--future_frames=false leaves those latents out" in message
    assert not (tmp_path / "x").exists()
    for name, guard in guards.items():
        evaluate([*common, f"--guard={guard}", f"--output_dir={tmp_path / name}"])
    metrics = {name: json.loads((tmp_path / name / "metrics.json").read_text()) for name in guards}
    rows = {name: {r["name"]: r["seed_aucs"] for r in m["cross_validation"]} for name, m in metrics.items()}
    assert rows["future"]["Current latent"] == rows["forecast"]["Current latent"]
    assert rows["future"]["ContactGuard"] != rows["forecast"]["ContactGuard"]  # its probe is refit on z_{t+K}
    report = (tmp_path / "future" / "report.md").read_text()
    assert (
        "its probe is fit, as contactguard-fit fit the guard's, on the training attempts' real z_{t+K}"
        in report
    )
    deployed = [a for a in common if not a.startswith("--cross_fit=")]  # scored on the deployed forecasts
    evaluate([*deployed, f"--guard={guards['future']}", f"--output_dir={tmp_path / 'deployed'}"])
    report = (tmp_path / "deployed" / "report.md").read_text()
    assert "fits each fold's probe on the training attempts' real z_{t+K}" in report
    metrics = json.loads((tmp_path / "deployed" / "metrics.json").read_text())
    cv = {r["name"]: r["seed_aucs"] for r in metrics["cross_validation"]}
    assert cv["ContactGuard"] != rows["future"]["ContactGuard"]  # the cross-fitted forecasts are others


def test_tau_from_out_of_fold_scores_forecasts_of_episodes_the_forecaster_left_out(
    demo_folder, tmp_path, capsys
):
    from lerobot_contactguard.scripts.contactguard_fit import main as fit

    data = demo_folder / "simulate"
    common = [
        f"--world_model={demo_folder / 'train_predictor'}",
        f"--train.root={data / 'probe_train'}",
        f"--val.root={data / 'probe_val'}",
        "--labels.source=sim",
        "--trigger.preset=aloha_sim",
        "--tau_from=out_of_fold",
        "--tau_folds=3",
        "--tau_fold_seeds=[0,1]",
    ]
    fit([*common, f"--cross_fit={demo_folder / 'train_predictor'}", f"--output_dir={tmp_path / 'crossfit'}"])
    assert "out-of-fold AUC" in capsys.readouterr().out
    fit([*common, f"--output_dir={tmp_path / 'seen'}"])
    assert "pass --cross_fit=<its contactguard-train-predictor folder>" in capsys.readouterr().err
    guards = {name: json.loads((tmp_path / name / "guard.json").read_text()) for name in ("crossfit", "seen")}
    probes = {name: json.loads((tmp_path / name / "probe.json").read_text()) for name in ("crossfit", "seen")}
    assert guards["crossfit"]["metadata"]["probe_training"]["cross_fit"] == str(
        demo_folder / "train_predictor"
    )
    assert "cross_fit" not in guards["seen"]["metadata"]["probe_training"]
    counts = guards["crossfit"]["metadata"]["probe_training"]
    assert probes["crossfit"]["val_metrics"]["attempts"] == counts["train_attempts"] + counts["val_attempts"]
    # the same folds and probes; only the held-out attempts' forecasts differ
    assert probes["crossfit"]["val_metrics"]["auc"] != probes["seen"]["val_metrics"]["auc"]
    default = json.loads((demo_folder / "fit" / "probe.json").read_text())  # tau from val, the same probe
    assert default["tau_from"] == "val" and probes["crossfit"]["tau_from"] == "out_of_fold"
    from lerobot_contactguard.scripts.contactguard_eval import main as evaluate

    evaluate(
        [
            f"--guard={tmp_path / 'crossfit'}",
            *_light_eval(data),
            "--ablations.enabled=false",
            "--cv.enabled=false",
            f"--output_dir={tmp_path / 'eval'}",
        ]
    )
    n = probes["crossfit"]["val_metrics"]["attempts"]
    note = f"The guard's tau was chosen on out-of-fold scores of its {n} training and validation attempts"
    assert note in (tmp_path / "eval" / "report.md").read_text()
    moved = tmp_path / "moved"  # the same datasets at paths the forecaster was not fit on
    for split in ("probe_train", "probe_val"):
        shutil.copytree(data / split, moved / split)
    elsewhere = [
        a.replace(str(data), str(moved)) if a.startswith(("--train.root", "--val.root")) else a
        for a in common
    ]
    argv = [*elsewhere, f"--cross_fit={demo_folder / 'train_predictor'}", f"--output_dir={tmp_path / 'x'}"]
    message = main_error(fit, argv, capsys, "contactguard-fit")
    assert "its forecaster was fit on none of the datasets of these attempts" in message
    assert str(moved / "probe_train") in message and not (tmp_path / "x").exists()


def test_cross_fitting_a_world_model_its_folder_did_not_write_is_refused(demo_folder):
    from lerobot_contactguard.evaluation.cross_fit import CrossFitter

    other = load_world_model(demo_folder / "train_world_model")  # no forecaster
    with pytest.raises(ValueError, match=r"the guard's world model has none"):
        CrossFitter.from_stage2(other, demo_folder / "train_predictor")
    world_model = load_world_model(demo_folder / "train_predictor")
    world_model.forecaster.bias.add_(1.0)  # another fit: another fingerprint
    with pytest.raises(ValueError, match=r"wrote another world model"):
        CrossFitter.from_stage2(world_model, demo_folder / "train_predictor")
    with pytest.raises(FileNotFoundError, match=r"has no train_predictor.json"):
        CrossFitter.from_stage2(world_model, demo_folder / "simulate")


def test_a_stage2_whose_datasets_moved_is_named_and_nothing_is_created_at_their_paths(demo_folder, tmp_path):
    from lerobot_contactguard.evaluation.cross_fit import CrossFitter

    world_model = load_world_model(demo_folder / "train_predictor")
    gone = tmp_path / "outputs" / "demo" / "simulate" / "world_model"  # as recorded by a run elsewhere
    with pytest.raises(FileNotFoundError, match=r"which are not there") as error:
        CrossFitter.from_stage2(world_model, demo_folder / "train_predictor", roots=[gone])
    assert str(gone) in str(error.value) and not (tmp_path / "outputs").exists()


def test_each_form_is_judged_on_the_training_and_validation_attempts(demo_folder, tmp_path):
    rows = _study(demo_folder, tmp_path, "--forecaster_gamma_scales=[1.0,4.0]", "--forecaster_landmarks=64")
    assert [(r["form"], r["gamma_scale"], r.get("plan_residual")) for r in rows] == [
        ("z_t", None, None),
        ("linear", None, False),
        ("linear", None, True),
        ("kernel", 1.0, False),
        ("kernel", 4.0, False),
    ]
    labels = {}
    for split in ("probe_train", "probe_val"):
        rows_of = (demo_folder / "simulate" / split / "meta" / "contactguard_attempts.jsonl").read_text()
        labels[split] = len(rows_of.splitlines())
    for row in rows:  # every attempt of both labelled splits, none of the test split
        assert (row["train"], row["val"]) == (labels["probe_train"], labels["probe_val"])
        keys = ["val_auc", "cv_auc", "val_auc_crossfit", "cv_auc_crossfit"]
        if row["form"] != "z_t":  # the probe fit on the real z_{t+K}, scoring the same cross-fitted forecasts
            readouts = ("_future_fit", CONCAT, MEAN)  # the forecast alone, beside z_t in one probe, in two
            keys += [f"{split}_auc_crossfit{r}" for split in ("val", "cv") for r in readouts]
            # a CV's mean and spread over its 25 folds: on 18 attempts two probes can tie on the mean alone
            cv = {r: (row[f"cv_auc_crossfit{r}"], row[f"cv_auc_std_crossfit{r}"]) for r in ("", *readouts)}
            assert cv["_future_fit"] != cv[""]
            assert len(set(cv[r] for r in readouts)) == 3
        for key in keys:
            assert 0.0 <= row[key] <= 1.0, (row["form"], key)
    assert rows[0]["cv_auc_crossfit"] == rows[0]["cv_auc"]  # z_t has no forecaster to cross-fit
    # the kernel row at the run's own settings is the forecaster its second stage fit
    record = json.loads((demo_folder / "train_predictor" / "train_predictor.json").read_text())[
        "forecaster_fit"
    ]
    own = rows[3]
    assert own["alpha"] == record["alpha"] and own["gamma"] == pytest.approx(
        record["kernel"]["gamma"], rel=1e-3
    )
    assert own["cv_mse_at_k"] == pytest.approx(min(record["cv_mse"].values()), rel=1e-3)
    assert rows[4]["gamma"] == pytest.approx(4 * own["gamma"], rel=1e-3)
    assert rows[2]["cv_mse_at_k"] != rows[1]["cv_mse_at_k"]  # the plan residual: another fit
    assert rows[2]["plan_r2"] <= 1.0 and rows[1]["plan_r2"] is None
    assert rows[1]["landmarks"] == 0 and own["landmarks"] == 64
    stage2 = load_world_model(
        demo_folder / "train_predictor"
    )  # strict: the kernel forecaster's buffers saved
    assert stage2.forecaster.n_landmarks == 64 and stage2.forecaster.landmarks.abs().sum() > 0


def test_the_mean_logit_readout_reads_what_each_half_reads():
    """Failures of two kinds, one seen only in z_t, one only in the latent: the mean of the two probes'
    logits reads both, each probe alone one."""
    rng = np.random.default_rng(0)
    n, d = 400, 4
    x = rng.normal(size=(n, 2 * d))  # (N, 2D): [z_t, latent]
    y = ((x[:, 0] > 1.0) | (x[:, d] > 1.0)).astype(int)
    train, test = slice(0, 300), slice(300, None)
    both = MeanLogitProbes().fit(x[train], y[train]).predict_proba(x[test])
    halves = [
        FailureProbe(ProbeConfig()).fit(x[train, half], y[train]).predict_proba(x[test, half])
        for half in (slice(0, d), slice(d, None))
    ]
    auc = roc_auc_score(y[test], both)
    assert auc > 0.85 and all(auc > roc_auc_score(y[test], p) + 0.1 for p in halves)
    assert ((both > 0) & (both < 1)).all()


def test_a_folder_without_a_finished_second_stage_is_named(tmp_path):
    from lerobot_contactguard.evaluation.cross_validation import CVConfig
    from lerobot_contactguard.evaluation.forecaster_study import study_forecasters

    with pytest.raises(
        FileNotFoundError, match=r"forecaster study.*train_predictor has no train_predictor.json"
    ):
        study_forecasters(tmp_path, [1.0], 64, CVConfig())


def test_the_linear_forecaster_is_judged_on_fewer_unlabelled_episodes(demo_folder, tmp_path, capsys):
    rows = _study(
        demo_folder,
        tmp_path,
        "--forecaster_gamma_scales=[]",
        "--forecaster_world_model_episodes=[0,2]",
        "--forecaster_segments=[3]",
        "--forecaster_distilled=true",
    )
    assert [(r["form"], r.get("world_model_episodes")) for r in rows] == [
        ("z_t", None),
        *[("linear", None)] * 4,
        ("linear", 0),
        ("linear", 2),
        ("distilled", None),
        ("distilled", None),
    ]
    assert [r.get("plan_residual") for r in rows[:7]] == [None, False, True, False, True, False, False]
    assert [r.get("segments") for r in rows[:7]] == [None, 1, 1, 3, 3, 1, 1]
    assert [r.get("student") for r in rows[7:]] == ["linear", "boosted"]
    assert all(0 <= r[k] <= 1 for r in rows[7:] for k in ("val_auc", "cv_auc"))
    every, _, parts, parts_residual, none, both = rows[1:7]
    assert parts["cv_mse_at_k"] != every["cv_mse_at_k"] != parts_residual["cv_mse_at_k"]  # other inputs
    scores = ["cv_mse_at_k", "val_auc_crossfit_future_fit", "cv_auc_crossfit_future_fit"]
    assert [both[k] for k in scores] == [every[k] for k in scores]  # both episodes of the split: all windows
    assert none["cv_mse_at_k"] != every["cv_mse_at_k"]  # fit without the world-model split's windows
    flags = _study_flags(demo_folder, tmp_path, "--forecaster_world_model_episodes=[3]")
    message = main_error(contactguard_bench.main, flags, capsys, "contactguard-bench")
    assert message.startswith("forecaster_world_model_episodes=3: ")
    assert message.endswith("world_model has windows in only 2 episodes.")


def _study_flags(demo_folder: Path, tmp_path: Path, *flags: str) -> list[str]:
    """``contactguard-bench --only=[forecaster]`` flags for ``demo_folder``, writing tmp_path/forecaster.json."""
    output = tmp_path / "forecaster.json"
    return [f"--output={output}", "--only=[forecaster]", f"--forecaster_runs=[{demo_folder}]", *flags]


def _study(demo_folder: Path, tmp_path: Path, *flags: str) -> list[dict]:
    """The rows ``contactguard-bench --only=[forecaster]`` writes for ``demo_folder`` with ``flags``."""
    contactguard_bench.main(_study_flags(demo_folder, tmp_path, *flags))
    return json.loads((tmp_path / "forecaster.json").read_text())["rows"]


def test_test_episodes_the_second_stage_was_fit_on_are_refused_before_encoding(demo_folder, tmp_path):
    """The second stage fit its forecaster on the world_model split: as a test split its forecasts could recall
    their real futures. The guard's probe never saw it, so only --cross_fit's record can tell."""
    from lerobot_contactguard.scripts.contactguard_eval import EvalConfig

    test = demo_folder / "simulate" / "world_model"
    with pytest.raises(
        ValueError, match=r"--test=.*world_model reads episodes \[0, 1\] that the second stage in"
    ):
        EvalConfig(
            guard=demo_folder / "fit",
            test=[test],
            cross_fit=demo_folder / "train_predictor",
            output_dir=tmp_path / "o",
        )
    assert not (tmp_path / "o").exists()


def test_a_second_stage_on_some_episodes_cross_fits_only_those(demo_folder, tmp_path):
    """contactguard-train-predictor --episodes, one entry per dataset: every episode of the unlabelled one, and
    of the labelled one all but those a user keeps for testing. The attempts of the episodes it left out keep
    the deployed forecast, the others are cross-fitted, and contactguard-eval takes them as test episodes with
    --cross_fit and refuses the others."""
    from lerobot_contactguard.evaluation.cross_fit import CrossFitter
    from lerobot_contactguard.scripts.contactguard_eval import EvalConfig
    from lerobot_contactguard.scripts.contactguard_train_predictor import main as train_predictor

    data = demo_folder / "simulate" / "probe_train"
    stage2 = tmp_path / "stage2"
    train_predictor(
        [
            f"--world_model={demo_folder / 'train_world_model'}",
            f"--datasets=[{demo_folder / 'simulate' / 'world_model'},{data}]",
            "--episodes=[null,[0,1,2,3,4,5,6]]",
            f"--output_dir={stage2}",
            "--num_workers=0",
            "--training.steps=1",
            "--training.eval_every=1",
            "--forecaster.fit=true",
            "--forecaster.folds=3",
            "--trigger.preset=aloha_sim",
        ]
    )
    world_model = load_world_model(stage2)
    guard = ContactGuard.from_pretrained(demo_folder / "fit")
    attempts = encode_labelled_attempts(
        world_model, DatasetSource(root=data), guard.trigger, LabelConfig(source="sim"), guard.config.k_pre,
        guard.config.horizon,
    )  # fmt: skip
    fitter = CrossFitter.from_stage2(world_model, stage2)
    left_out = attempts.episode_index >= 7
    assert left_out.any() and (~left_out).any()
    episodes = fitter.cache_episodes(attempts)
    assert (episodes[left_out] == -1).all() and (episodes[~left_out] >= 0).all()
    forecasts = fitter.forecasts(attempts)
    deployed = attempts.predicted_latent(world_model)
    assert np.allclose(forecasts[left_out], deployed[left_out])
    assert not np.allclose(forecasts[~left_out], deployed[~left_out])
    guard_and_test = {"guard": demo_folder / "fit", "test": [data], "cross_fit": stage2}
    EvalConfig(**guard_and_test, test_episodes=[7, 8, 9], output_dir=tmp_path / "o")
    with pytest.raises(
        ValueError, match=r"--test=.*probe_train reads episodes \[6\] that the second stage in"
    ):
        EvalConfig(**guard_and_test, test_episodes=[6, 7], output_dir=tmp_path / "o")
