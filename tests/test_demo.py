"""The demo pipeline's step runner: finished steps are skipped, redone ones keep their old output, failures
name their log; and the pipeline is wired to console scripts that are installed."""

import json
import sys
from pathlib import Path

import pytest

from lerobot_contactguard import demo
from lerobot_contactguard.demo import DONE_MARKER, DemoConfig, Step, build_steps, demo_environment, run_step
from lerobot_contactguard.fit import FIT_ON, TAU_FROM


def _writer(text: str) -> Step:
    code = f"import pathlib, sys; p = pathlib.Path(sys.argv[1]); p.mkdir(parents=True); (p / 'out.txt').write_text({text!r}); print({text!r})"
    return Step("write", "write a file", command=lambda out: [sys.executable, "-c", code, str(out)])


def test_a_finished_step_is_skipped_and_a_redone_one_keeps_the_old_output(tmp_path):
    env = demo_environment()
    first = run_step(_writer("first"), tmp_path, env, redo=False)
    assert first.ran and (tmp_path / "write" / DONE_MARKER).is_file()
    assert (tmp_path / "logs" / "write.log").is_file()

    again = run_step(_writer("second"), tmp_path, env, redo=False)
    assert not again.ran and again.seconds == round(first.seconds, 1)
    assert (tmp_path / "write" / "out.txt").read_text() == "first"

    redone = run_step(_writer("second"), tmp_path, env, redo=True)
    assert redone.ran
    assert (tmp_path / "write" / "out.txt").read_text() == "second"
    kept = [p for p in tmp_path.iterdir() if p.name.startswith("write.previous-")]
    assert len(kept) == 1 and (kept[0] / "out.txt").read_text() == "first"
    assert (kept[0] / "write.log").read_text() == "first\n"  # the earlier run's log goes with it
    assert (tmp_path / "logs" / "write.log").read_text() == "second\n"


def test_a_failing_step_names_its_log_and_leaves_no_marker(tmp_path):
    step = Step("broken", "fail", command=lambda out: [sys.executable, "-c", "raise SystemExit(3)"])
    with pytest.raises(RuntimeError, match=r"broken.*exit code 3.*broken\.log"):
        run_step(step, tmp_path, demo_environment(), redo=False)
    assert not (tmp_path / "broken" / DONE_MARKER).exists()


def test_the_pipeline_runs_installed_commands_in_order(tmp_path):
    steps = build_steps(DemoConfig(output_dir=tmp_path, variants=True))
    names = [s.name for s in steps]
    assert names == [
        "simulate", "train_world_model", "train_predictor", "train_single_view", "train_with_state",
        "attempts", "fit", "evaluate", "closed_loop", "package",
    ]  # fmt: skip
    for step in steps:
        if step.command is not None:
            argv = step.command(tmp_path / step.name)
            assert Path(argv[0]).is_file(), f"{step.name}: {argv[0]} is not installed"
    base = json.loads(DemoConfig(output_dir=tmp_path).world_model_config.read_text())
    for name, override in (
        ("train_single_view", {"camera_keys": ["observation.images.top"]}),
        ("train_with_state", {"use_state": True}),
    ):
        argv = next(s for s in steps if s.name == name).command(tmp_path / name)
        config_path = next(a.split("=", 1)[1] for a in argv if a.startswith("--config_path="))
        variant = json.loads(Path(config_path).read_text())
        assert variant == {**base, "policy": {**base["policy"], **override}}, name
        assert not any(a.startswith("--policy.camera_keys") for a in argv)
    evaluate = next(s for s in steps if s.name == "evaluate").command(tmp_path / "evaluate")
    assert any(a.startswith("--baselines.single_view_world_model=") for a in evaluate)
    closed_loop = next(s for s in steps if s.name == "closed_loop").command(tmp_path / "closed_loop")
    assert "--max_episode_s=10.0" in closed_loop and "--abort_modes=[hold,replan]" in closed_loop
    stage2 = next(s for s in steps if s.name == "train_predictor").command(tmp_path / "train_predictor")
    assert "--forecaster.fit=true" in stage2 and "--trigger.preset=aloha_sim" in stage2
    assert "--forecaster.k_pre=15" in stage2
    fit = next(s for s in steps if s.name == "fit").command(tmp_path / "fit")
    assert "--k_pre=15" in fit and "--fit_on=future" in fit  # the probe learns from the real futures
    assert demo.FIT_ON == FIT_ON  # the values the demo accepts are contactguard-fit's
    later = build_steps(
        DemoConfig(output_dir=tmp_path, k_pre=5)
    )  # the guard's anchor and the forecaster's move together
    assert "--forecaster.k_pre=5" in later[2].command(tmp_path / "train_predictor")
    assert "--k_pre=5" in next(s for s in later if s.name == "fit").command(tmp_path / "fit")
    assert demo.TAU_FROM == TAU_FROM and f"--tau_from={DemoConfig.tau_from}" in fit
    pooled = build_steps(DemoConfig(output_dir=tmp_path, tau_from="out_of_fold"))
    pooled_fit = next(s for s in pooled if s.name == "fit").command(tmp_path / "fit")
    assert "--tau_from=out_of_fold" in pooled_fit  # scored on forecasts of episodes the forecaster left out
    assert f"--cross_fit={tmp_path / 'train_predictor'}" in pooled_fit
    paper_tau = build_steps(DemoConfig(output_dir=tmp_path, tau_from="val"))
    paper_fit = next(s for s in paper_tau if s.name == "fit").command(tmp_path / "fit")
    assert "--tau_from=val" in paper_fit and not any(a.startswith("--cross_fit") for a in paper_fit)
    paper = build_steps(DemoConfig(output_dir=tmp_path, fit_on="forecast"))
    assert "--fit_on=forecast" in next(s for s in paper if s.name == "fit").command(tmp_path / "fit")
    plain = build_steps(DemoConfig(output_dir=tmp_path, forecaster=False))
    assert "--forecaster.fit=true" not in plain[2].command(tmp_path / "train_predictor")
    evaluate = next(s for s in build_steps(DemoConfig(output_dir=tmp_path)) if s.name == "evaluate")
    assert f"--cross_fit={tmp_path / 'train_predictor'}" in evaluate.command(tmp_path / "evaluate")
    plain_eval = next(s for s in plain if s.name == "evaluate").command(tmp_path / "evaluate")
    assert not any(a.startswith("--cross_fit") for a in plain_eval)
    without = [s.name for s in build_steps(DemoConfig(output_dir=tmp_path))]
    assert "train_single_view" not in without and "train_with_state" not in without


def test_bad_options_are_named(tmp_path):
    with pytest.raises(ValueError, match="nope"):
        DemoConfig(output_dir=tmp_path, redo=["nope"])
    with pytest.raises(FileNotFoundError, match=r"missing\.json"):
        DemoConfig(output_dir=tmp_path, world_model_config=tmp_path / "missing.json")
    with pytest.raises(ValueError, match=r"fit_on='real' must be one of \['forecast', 'future'\]"):
        DemoConfig(output_dir=tmp_path, fit_on="real")
    with pytest.raises(ValueError, match=r"tau_from='test' must be one of \['val', 'out_of_fold'\]"):
        DemoConfig(output_dir=tmp_path, tau_from="test")
    with pytest.raises(ValueError, match=r"k_pre=30 frames must be in 0\.\.29"):
        DemoConfig(output_dir=tmp_path, k_pre=30)
    with pytest.raises(ValueError, match="train_steps=0"):
        DemoConfig(output_dir=tmp_path, train_steps=0)
    with pytest.raises(ValueError, match="closed_loop_max_episode_s=0 s must be > 0"):
        DemoConfig(output_dir=tmp_path, closed_loop_max_episode_s=0)


def _lerobot_train_config(argv: list[str]):
    """The TrainPipelineConfig that lerobot's parser makes of a lerobot-train ``argv``: its --config_path file,
    then the other flags over it (as the package's config tests parse them)."""
    import draccus
    from lerobot.configs.train import TrainPipelineConfig

    import lerobot_policy_contactguard  # noqa: F401  (registers contactguard_wm, as lerobot's discovery does)

    path = next(a.split("=", 1)[1] for a in argv if a.startswith("--config_path="))
    flags = [a for a in argv[1:] if not a.startswith("--config_path=")]
    with draccus.config_type("json"):
        return draccus.parse(TrainPipelineConfig, path, args=flags)


def test_extra_flags_reach_their_commands_and_the_demos_own_are_refused(tmp_path):
    """``--train_args`` and ``--predictor_args`` go to lerobot-train and contactguard-train-predictor as a user
    gives them on contactguard-demo's command line; a flag the demo sets itself is refused by name."""
    import draccus
    from helpers.datasets import make_dataset

    from lerobot_contactguard.train_predictor import TrainPredictorConfig

    for split in ("world_model", "probe_train", "probe_val"):  # the stage-2 parser checks its datasets
        make_dataset(tmp_path / "simulate" / split, n_episodes=1, n_frames=4, with_images=False)
    cfg = draccus.parse(
        DemoConfig,
        args=[
            f"--output_dir={tmp_path}",
            "--train_args=[--seed=2000]",
            # a list-valued flag inside the list is quoted, as on a shell: '...,"--forecaster.alphas=[0.1,1.0]"]'
            '--predictor_args=[--forecaster.plan_residual=true,"--forecaster.alphas=[0.1,1.0]"]',
        ],
    )
    steps = {s.name: s for s in build_steps(cfg)}
    train = steps["train_world_model"].command(tmp_path / "train_world_model")
    assert train[-1] == "--seed=2000" and sum(a.startswith("--seed=") for a in train) == 1
    assert _lerobot_train_config(train).seed == 2000  # lerobot's parser: the flag over the file
    stage2 = steps["train_predictor"].command(tmp_path / "train_predictor")
    parsed = draccus.parse(TrainPredictorConfig, args=stage2[1:])  # as the console script parses it
    assert parsed.forecaster.plan_residual and parsed.forecaster.fit and parsed.forecaster.k_pre == 15
    assert parsed.forecaster.alphas == [0.1, 1.0] and parsed.training.steps == 50
    assert DemoConfig(output_dir=tmp_path).predictor_args == []
    for name, flag, owner in (
        ("train_args", "--steps=800", "train_steps"),
        ("predictor_args", "--training.steps=100", "predictor_steps"),
        ("predictor_args", "--forecaster.k_pre=5", "k_pre"),
        ("sim_args", "--output_dir=elsewhere", "output_dir"),
        # read from the built command, not from a list: the demo's value is in the error
        (
            "train_args",
            "--policy.push_to_hub=true",
            "train_world_model command has '--policy.push_to_hub=false'",
        ),
        ("train_args", "--dataset.root=mine", rf"'--dataset.root={tmp_path / 'simulate' / 'world_model'}'"),
        (
            "predictor_args",
            "--trigger.preset=piper",
            "train_predictor command has '--trigger.preset=aloha_sim'",
        ),
    ):
        key = flag.split("=")[0]
        with pytest.raises(ValueError, match=rf"{name}: {key} is set by contactguard-demo .*{owner}"):
            DemoConfig(output_dir=tmp_path, **{name: [flag]})
    with pytest.raises(ValueError, match=r"train_args takes flags of the form '--key=value'; got 'seed'"):
        DemoConfig(output_dir=tmp_path, train_args=["seed"])


def test_fit_and_eval_flags_reach_their_commands_and_the_demos_own_are_refused(tmp_path):
    import draccus

    cfg = draccus.parse(
        DemoConfig,
        args=[
            f"--output_dir={tmp_path}",
            '--fit_args=["--probe.C_grid=[0.01,0.1,1.0]"]',
            '--eval_args=["--baselines.C_grid=[0.01,1.0]",--baselines.rnd=false]',
        ],
    )
    steps = {s.name: s for s in build_steps(cfg)}
    fit = steps["fit"].command(tmp_path / "fit")
    assert fit[-1] == "--probe.C_grid=[0.01,0.1,1.0]" and "--fit_on=future" in fit
    evaluate = steps["evaluate"].command(tmp_path / "evaluate")
    assert evaluate[-2:] == ["--baselines.C_grid=[0.01,1.0]", "--baselines.rnd=false"]
    for name, flag, owner in (
        ("fit_args", "--k_pre=5", "k_pre"),
        ("fit_args", "--tau_from=val", "tau_from"),
        ("fit_args", "--trigger.preset=piper", "fit command has '--trigger.preset=aloha_sim'"),
        ("eval_args", "--output_dir=elsewhere", "output_dir"),
        ("eval_args", "--guard=other", rf"evaluate command has '--guard={tmp_path / 'fit'}'"),
    ):
        key = flag.split("=")[0]
        with pytest.raises(ValueError, match=rf"{name}: {key} is set by contactguard-demo .*{owner}"):
            DemoConfig(output_dir=tmp_path, **{name: [flag]})
