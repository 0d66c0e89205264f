"""contactguard-train-predictor (``train_predictor.run``): the command on a saved world model, resume after an
interrupt, and bad input."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers.datasets import make_dataset
from helpers.fit_data import make_fit_data
from helpers.world_model import TINY_POLICY, build_world_model
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.policies.act.configuration_act import ACTConfig
from safetensors.torch import load_file

import lerobot_contactguard.train_predictor as stage
from lerobot_contactguard.attempts import DatasetSource, LabelConfig
from lerobot_contactguard.features import encode_labelled_attempts
from lerobot_contactguard.fit import FitConfig, fit_guard
from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.guard.parts import check_forecaster
from lerobot_contactguard.robots.trigger import TriggerConfig
from lerobot_contactguard.train_predictor import STATE_FILE, TrainPredictorConfig, run
from lerobot_contactguard.world_model import load_world_model, save_world_model
from lerobot_contactguard.world_model.forecaster import ForecasterConfig
from lerobot_contactguard.world_model.latent_training import PredictorTrainingConfig

SMALL = PredictorTrainingConfig(
    horizon=5, steps=120, batch_size=32, eval_every=40, val_fraction=0.25, lr=1e-3
)
RESUMED = PredictorTrainingConfig(**{**vars(SMALL), "steps": 40, "eval_every": 20})
"""Shorter: a resume needs a checkpoint before the end, not a trained predictor."""


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A blob dataset whose frames move under the actions, and a saved contactguard_wm for it."""
    tmp = tmp_path_factory.mktemp("stage2")
    make_dataset(tmp / "data", n_episodes=8, n_frames=30, action_dim=14, step=0.1)
    world_model, _, _ = build_world_model(tmp / "data", **TINY_POLICY)
    save_world_model(world_model.eval(), tmp / "wm")
    return tmp


def _config(source: Path, out: Path, **overrides) -> TrainPredictorConfig:
    return TrainPredictorConfig(
        world_model=source / "wm", datasets=[source / "data"], output_dir=out, num_workers=0, **overrides
    )


def _command(world_model: Path, datasets: list[Path], out: Path, *flags: str) -> None:
    """contactguard-train-predictor as a user runs it (one decoding process); it must succeed."""
    result = subprocess.run(
        [
            str(Path(sys.executable).parent / "contactguard-train-predictor"),
            f"--world_model={world_model}",
            f"--datasets=[{','.join(map(str, datasets))}]",
            f"--output_dir={out}",
            "--num_workers=0",
            *flags,
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]


def test_the_stage_lowers_the_held_out_open_loop_error(source, tmp_path):
    _command(
        source / "wm",
        [source / "data"],
        tmp_path / "out",
        *(f"--training.{k}={v}" for k, v in vars(SMALL).items()),
    )
    summary = json.loads((tmp_path / "out" / "train_predictor.json").read_text())
    before, after = summary["open_loop_error_before"], summary["open_loop_error_after"]
    assert after["rollout"][-1] < 0.5 * before["rollout"][-1]
    assert summary["held_out_episodes"] == 2 and summary["best_step"] > 0
    trained = load_world_model(tmp_path / "out")  # strict: an ordinary contactguard_wm checkpoint
    assert trained.fingerprint() == summary["fingerprint"] != summary["source_fingerprint"]
    original = load_world_model(source / "wm")
    for name, value in original.state_dict().items():  # the encoder is frozen, the predictor is not
        same = torch.equal(value, trained.state_dict()[name])
        assert same if not name.startswith(("predictor.", "action_embedder.")) else True, name
    assert not torch.equal(original.predictor.head[2].weight, trained.predictor.head[2].weight)
    cached = load_file(str(next((tmp_path / "out" / "latents").glob("*.safetensors"))))
    assert cached["latents"].shape == (8 * 30, trained.config.latent_dim)
    assert "| k | rollout before |" in (tmp_path / "out" / "report.md").read_text()


def test_a_strided_first_stage_comes_out_stepping_one_frame(source, tmp_path):
    """A lerobot-train model at frame_stride 2 cannot be rolled out chunk-wise; the stage's output can."""
    strided, _, _ = build_world_model(source / "data", **TINY_POLICY, frame_stride=2)
    save_world_model(strided.eval(), tmp_path / "wm")
    first = load_world_model(tmp_path / "wm")
    context, chunk = torch.zeros(1, first.config.n_context, first.config.latent_dim), torch.zeros(1, 5, 14)
    with pytest.raises(ValueError, match="steps frame_stride=2 frames per action"):
        first.future_latent(context, chunk)
    out = tmp_path / "out"
    run(
        TrainPredictorConfig(
            world_model=tmp_path / "wm",
            datasets=[source / "data"],
            output_dir=out,
            num_workers=0,
            training=RESUMED,
        )
    )
    summary = json.loads((out / "train_predictor.json").read_text())
    trained = load_world_model(out)
    assert (summary["first_stage_frame_stride"], trained.config.frame_stride) == (2, 1)
    assert trained.future_latent(context, chunk).shape == (1, first.config.latent_dim)


def test_an_interrupted_run_resumes_to_the_same_weights(source, tmp_path, monkeypatch):
    whole = run(_config(source, tmp_path / "whole", training=RESUMED))

    def save_then_interrupt(out, cfg, state):  # Ctrl-C right after the first checkpoint was written
        save_state(out, cfg, state)
        raise KeyboardInterrupt

    save_state = stage._save_state
    with monkeypatch.context() as patch:
        patch.setattr(stage, "_save_state", save_then_interrupt)
        with pytest.raises(KeyboardInterrupt):
            run(_config(source, tmp_path / "cut", training=RESUMED))
    assert (tmp_path / "cut" / STATE_FILE).is_file() and not (tmp_path / "cut" / "model.safetensors").exists()
    with pytest.raises(FileExistsError, match="resume"):
        _config(source, tmp_path / "cut", training=RESUMED)
    resumed = run(_config(source, tmp_path / "cut", training=RESUMED, resume=True))
    assert resumed["fingerprint"] == whole["fingerprint"]
    assert [r["step"] for r in resumed["history"]] == [0, 20, 40]
    with pytest.raises(ValueError, match="other settings"):
        other = PredictorTrainingConfig(**{**vars(RESUMED), "lr": 5e-4})
        run(_config(source, tmp_path / "cut", training=other, resume=True))


def test_bad_inputs_name_what_is_wrong(source, tmp_path):
    act = tmp_path / "act"
    ACTConfig().save_pretrained(act)
    (act / "model.safetensors").write_bytes(b"")
    with pytest.raises(ValueError, match="'act' policy, expected 'contactguard_wm'"):
        run(TrainPredictorConfig(world_model=act, datasets=[source / "data"], output_dir=tmp_path / "a"))
    one_camera = tmp_path / "one_camera"
    make_dataset(one_camera, n_episodes=2, n_frames=10, cameras=("top",), action_dim=14)
    with pytest.raises(KeyError, match="left_wrist"):
        run(TrainPredictorConfig(world_model=source / "wm", datasets=[one_camera], output_dir=tmp_path / "b"))
    with pytest.raises(FileNotFoundError, match="not a LeRobot dataset"):
        TrainPredictorConfig(world_model=source / "wm", datasets=[tmp_path], output_dir=tmp_path / "c")
    with pytest.raises(ValueError, match="horizon"):
        PredictorTrainingConfig(horizon=0)
    wrong_trigger = _config(  # fails before any frame is encoded or step trained: nothing is written
        source, tmp_path / "e", forecaster=ForecasterConfig(fit=True), trigger=TriggerConfig(preset="piper")
    )
    with pytest.raises(
        ValueError,
        match=r"Gripper 'gripper\.pos' is not among the action names .*: choose the --trigger\.preset",
    ):
        run(wrong_trigger)
    assert not (tmp_path / "e" / "latents").exists()
    with_state, _, _ = build_world_model(source / "data", use_state=True, **TINY_POLICY)
    save_world_model(with_state.eval(), tmp_path / "with_state")
    with pytest.raises(ValueError, match="uses state"):
        run(
            TrainPredictorConfig(
                world_model=tmp_path / "with_state", datasets=[source / "data"], output_dir=tmp_path / "d"
            )
        )


def test_the_plan_residual_forecaster_is_fit_recorded_and_reloads_strictly(tmp_path):
    """--forecaster.plan_residual=true: the checkpoint's forecaster reads the chunk's residual from the plan its
    scene predicts (config.json and buffers), the record and report say so, and the guard's feature is it."""
    data = make_fit_data(tmp_path / "data")
    out = tmp_path / "out"
    flags = ["--training.horizon=10", "--training.steps=2", "--training.eval_every=1"]
    flags += ["--training.val_fraction=0.2", "--forecaster.fit=true", "--forecaster.plan_residual=true"]
    flags += [
        "--forecaster.k_pre=5",
        "--forecaster.jitter=2",
        "--forecaster.folds=3",
        "--trigger.preset=piper",
    ]
    _command(data / "wm", [data / "train", data / "val"], out, *flags)
    record = json.loads((out / "train_predictor.json").read_text())["forecaster_fit"]
    assert record["plan"]["alpha"] > 0 and record["plan"]["r2"] <= 1.0
    assert "from the plan that a ridge map of z_t predicts" in (out / "report.md").read_text()
    world_model = load_world_model(out)
    forecaster = world_model.forecaster
    assert world_model.config.forecast_plan_residual and forecaster.plan_residual
    d, a = int(world_model.config.latent_dim), world_model.action_dim
    assert forecaster.plan_weight.abs().sum() > 0 and forecaster.weight.shape == (d, d + 4 * a)
    trigger = TriggerConfig(preset="piper").build(world_model.config.action_feature_names)
    source = DatasetSource(root=data / "train")
    attempts = encode_labelled_attempts(world_model, source, trigger, LabelConfig(source="weak"), 5, 10)
    context, actions = torch.from_numpy(attempts.context), torch.from_numpy(attempts.actions)
    inputs = forecaster.features(context[:, -1], actions)  # (N, D + 4A): the residual is part of its input
    assert inputs.shape[1] == d + 4 * a and inputs[:, d + 2 * a :].abs().sum() > 0
    assert np.allclose(attempts.predicted_latent(world_model), forecaster(context[:, -1], actions).numpy())


def test_the_forecaster_is_fit_before_closures_and_the_fitted_guard_reads_it(tmp_path):
    """The command with --forecaster.fit=true on grasp datasets (closures at frames 12 and 38 of each of 5
    episodes), then contactguard-fit's fit_guard on its checkpoint: the guard's feature is the forecast."""
    data = make_fit_data(tmp_path / "data")
    out = tmp_path / "out"
    _command(
        data / "wm",
        [data / "train", data / "val"],
        out,
        "--training.horizon=10",
        "--training.steps=20",
        "--training.eval_every=10",
        "--training.val_fraction=0.2",
        "--forecaster.fit=true",
        "--forecaster.k_pre=5",
        "--forecaster.jitter=2",
        "--forecaster.folds=3",
        "--trigger.preset=piper",
    )
    record = json.loads((out / "train_predictor.json").read_text())["forecaster_fit"]
    assert record["windows"] == 5 * 2 * 5 and record["episodes"] == 5  # 2 closures x anchors 5 +- 2 before
    held = record["held_out"]
    assert held["windows"] == 10 and held["forecast"] < held["persistence"]
    assert record["kernel"] is None  # the default: the linear forecaster
    assert "## Linear forecaster" in (out / "report.md").read_text()

    world_model = load_world_model(out)  # strict: the forecaster's buffers are part of the checkpoint
    assert world_model.config.forecast_horizon == 10 and bool(world_model.forecaster.fitted)
    assert world_model.config.forecast_landmarks == 0 and world_model.forecaster.weight.abs().sum() > 0
    guard = fit_guard(
        FitConfig(
            world_model=out,
            train=DatasetSource(root=data / "train"),
            val=DatasetSource(root=data / "val"),
            trigger=TriggerConfig(preset="piper"),
            labels=LabelConfig(source="weak"),
            k_pre=5,
            horizon=10,
            output_dir=tmp_path / "guard",
        )
    )
    source = DatasetSource(root=data / "train")
    train = encode_labelled_attempts(world_model, source, guard.trigger, LabelConfig(source="weak"), 5, 10)
    context, actions = torch.from_numpy(train.context), torch.from_numpy(train.actions)
    forecast = world_model.forecaster(context[:, -1], actions).numpy()
    assert np.allclose(train.predicted_latent(world_model), forecast, atol=1e-6)
    with torch.no_grad():
        rollout = world_model.rollout(context, actions)[:, -1].numpy()
    assert not np.allclose(forecast, rollout, atol=1e-3)
    loaded = ContactGuard.from_pretrained(tmp_path / "guard")
    assert bool(loaded.world_model.forecaster.fitted)
    assert np.allclose(loaded.probe.predict_proba(forecast), guard.probe.predict_proba(forecast))
    with pytest.raises(ValueError, match=r"forecaster predicts z_\{t\+10\}.*horizon=12"):
        check_forecaster(world_model, 12)

    # A plan unlike any the forecaster was fit on (one joint jumping between its trained extremes every step):
    # its summary is clamped to the fitted range, so the forecast stays that of the nearest fitted plan, and
    # the decision's reason says so.
    recorded = actions[:1] * world_model.action_std + world_model.action_mean  # (1, K, A) robot units
    shaky = recorded.clone()
    low, high = (torch.tensor(loaded.action_range[b])[0] for b in ("min", "max"))
    shaky[0, :, 0] = torch.where(torch.arange(10) % 2 == 0, low, high)
    normalised = world_model.normalize_actions(shaky)
    assert int(world_model.forecaster.outside_range(normalised)[0]) >= 1
    assert int(world_model.forecaster.outside_range(actions[:1])[0]) == 0  # a recorded plan is inside
    summary = world_model.forecaster.features(context[:1, -1], normalised)[:, -2 * actions.shape[2] :]
    fs = world_model.forecaster
    assert torch.all((summary >= fs.summary_low) & (summary <= fs.summary_high))
    episode = LeRobotDataset("local/train", root=data / "train")
    for row in range(int(train.anchor_frame[0]) - 2, int(train.anchor_frame[0]) + 1):  # episode 0's context
        loaded.observe({key: episode[row][key] for key in loaded.camera_keys})
    decision = loaded.check(shaky[0])
    assert decision.verdict in ("pass", "abort") and not decision.fail_safe
    assert "outside the forecaster's fitted range, clamped to it" in decision.reason


def test_episodes_of_one_dataset_are_all_it_encodes_trains_and_records(source, tmp_path):
    """--episodes: one dataset's other episodes (its test episodes) are neither encoded nor trained on."""
    keep = [0, 2, 3, 5, 6, 7]
    _command(
        source / "wm",
        [source / "data"],
        tmp_path / "out",
        f"--episodes=[{','.join(map(str, keep))}]",
        "--training.horizon=5",
        "--training.steps=4",
        "--training.eval_every=2",
        "--training.val_fraction=0.25",
    )
    summary = json.loads((tmp_path / "out" / "train_predictor.json").read_text())
    assert summary["dataset_episodes"] == keep and summary["episodes"] == len(keep)
    assert summary["frames"] == len(keep) * 30
    cached = load_file(str(next((tmp_path / "out" / "latents").glob("*.safetensors"))))
    assert sorted(set(cached["episode"].tolist())) == keep  # the dataset's own episode indices


def test_episodes_per_dataset_select_each_roots_own(source, tmp_path):
    """--episodes with several --datasets roots: one entry per root, a list or null (all of it), as a user
    leaves out the test episodes of one recording and keeps every episode of another."""
    make_dataset(tmp_path / "more", n_episodes=3, n_frames=30, action_dim=14, step=0.1)
    out = tmp_path / "out"
    _command(
        source / "wm",
        [source / "data", tmp_path / "more"],
        out,
        "--episodes=[[0,2,3],null]",
        "--training.horizon=5",
        "--training.steps=2",
        "--training.eval_every=1",
        "--training.val_fraction=0.34",
    )
    summary = json.loads((out / "train_predictor.json").read_text())
    assert summary["dataset_episodes"] == [[0, 2, 3], None]
    assert summary["episodes"] == 6 and summary["frames"] == 6 * 30
    cached = {
        f.name: load_file(str(f))["episode"].unique().tolist()
        for f in (out / "latents").glob("*.safetensors")
    }
    assert cached == {"0_data.safetensors": [0, 2, 3], "1_more.safetensors": [0, 1, 2]}
    report = (out / "report.md").read_text()
    assert f"`{source / 'data'}` (episodes [0, 2, 3]), `{tmp_path / 'more'}` (all)" in report


def test_bad_episode_selections_are_named_before_anything_is_encoded(source, tmp_path):
    with pytest.raises(
        ValueError, match=r"--episodes=\[3, 8, 9\]: the dataset at .*data has episodes 0\.\.7, not \[8, 9\]"
    ):
        _config(source, tmp_path / "a", episodes=[3, 8, 9])
    two = {"world_model": source / "wm", "datasets": [source / "data"] * 2, "output_dir": tmp_path / "b"}
    with pytest.raises(
        ValueError,
        match=r"--episodes=\[0\] selects episodes of one dataset, but --datasets names 2 roots; give one",
    ):
        TrainPredictorConfig(**two, episodes=[0])
    with pytest.raises(
        ValueError, match=r"--episodes gives 1 episode list\(s\) for the 2 roots of --datasets"
    ):
        TrainPredictorConfig(**two, episodes=[[0]])
    with pytest.raises(ValueError, match=r"--episodes\[1\]=\[9\]: the dataset at .*data has episodes 0\.\.7"):
        TrainPredictorConfig(**two, episodes=[None, [9]])
    with pytest.raises(ValueError, match=r"not both"):
        TrainPredictorConfig(**two, episodes=[0, [1]])
    with pytest.raises(ValueError, match=r"hold 1 episode\(s\): .* needs at least 2"):
        _config(source, tmp_path / "c", episodes=[4])
    assert not any((tmp_path / d).exists() for d in "abc")
