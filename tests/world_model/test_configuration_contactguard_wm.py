"""ContactGuardWMConfig: the paper's defaults, lerobot's data contract, validation, plugin discovery."""

import os
import subprocess
import sys

import pytest
from lerobot.optim import AdamWConfig, CosineDecayWithWarmupSchedulerConfig

from lerobot_contactguard.world_model import ContactGuardWMConfig


def test_defaults_are_the_papers_settings():
    cfg = ContactGuardWMConfig(device="cpu")
    assert (cfg.n_context, cfg.n_targets, cfg.latent_dim) == (3, 5, 192)
    assert (cfg.encoder_name, cfg.image_size, cfg.use_state) == ("vit_tiny_patch16_224", 224, False)
    assert (cfg.depth, cfg.heads, cfg.head_dim, cfg.ffn_dim, cfg.head_hidden_mult) == (4, 8, 64, 1024, 4)
    assert not cfg.residual and not cfg.open_loop_training  # the paper: direct, teacher-forced
    assert (cfg.sigreg_weight, cfg.sigreg_directions, cfg.sigreg_knots) == (0.09, 512, 17)
    assert cfg.contact_weight == 1.0  # the paper weighs every sample alike
    optimizer = cfg.get_optimizer_preset()
    assert isinstance(optimizer, AdamWConfig)
    assert (optimizer.lr, optimizer.weight_decay, optimizer.grad_clip_norm) == (5e-5, 1e-3, 1.0)
    scheduler = cfg.get_scheduler_preset()
    assert isinstance(scheduler, CosineDecayWithWarmupSchedulerConfig)
    assert scheduler.peak_lr == 5e-5


def test_delta_indices_give_context_then_targets():
    cfg = ContactGuardWMConfig(device="cpu", n_context=3, n_targets=5)
    assert cfg.observation_delta_indices == [-2, -1, 0, 1, 2, 3, 4, 5]
    assert cfg.action_delta_indices == [0, 1, 2, 3, 4]
    assert cfg.reward_delta_indices is None


def test_frame_stride_spaces_the_frames_and_takes_each_steps_last_action():
    cfg = ContactGuardWMConfig(device="cpu", n_context=3, n_targets=5, frame_stride=3)
    assert cfg.observation_delta_indices == [-6, -3, 0, 3, 6, 9, 12, 15]
    assert cfg.action_delta_indices == [2, 5, 8, 11, 14]
    assert cfg.n_frames == 8  # the stride costs no frames


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("n_context", 0, "`n_context` must be a positive integer, got 0"),
        ("latent_dim", -4, "`latent_dim` must be a positive integer, got -4"),
        ("frame_stride", 0, "`frame_stride` must be a positive integer, got 0"),
        ("sigreg_knots", 1, "`sigreg_knots` must be >= 2 (trapezoid rule), got 1"),
        ("sigreg_weight", -0.1, "`sigreg_weight` must be >= 0, got -0.1"),
        ("optimizer_lr", 0.0, "`optimizer_lr` must be > 0, got 0.0"),
        ("camera_keys", [], "`camera_keys` must name at least one view"),
        ("view_fusion", "max", "`view_fusion` must be one of ('mean', 'concat'), got 'max'"),
        (
            "forecast_landmarks",
            -1,
            "`forecast_landmarks` must be an integer >= 0 (0: the linear forecaster), got -1",
        ),
        (
            "forecast_segments",
            0,
            "`forecast_segments` must be an integer >= 1 (parts of the forecaster's chunk), got 0",
        ),
        ("contact_weight", 0.0, "`contact_weight` must be > 0 (1: every sample weighs alike), got 0.0"),
        ("contact_min_change", -1.0, "`contact_min_change` must be > 0 (normalised action units), got -1.0"),
        ("contact_action_names", [], "`contact_action_names` must name at least one gripper action"),
    ],
)
def test_bad_values_are_rejected_by_name(field, value, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        ContactGuardWMConfig(device="cpu", **{field: value})


def test_lerobot_plugin_discovery_registers_contactguard_wm():
    """lerobot's own register_third_party_plugins imports the installed distribution and registers the type."""
    code = (
        "import sys\n"
        "from lerobot.configs.policies import PreTrainedConfig\n"
        "from lerobot.utils.import_utils import register_third_party_plugins\n"
        "assert 'contactguard_wm' not in PreTrainedConfig.get_known_choices()\n"
        "register_third_party_plugins()\n"
        "assert 'lerobot_policy_contactguard' in sys.modules\n"
        "from lerobot.policies.factory import get_policy_class, make_policy_config\n"
        "print(get_policy_class('contactguard_wm').__name__, type(make_policy_config('contactguard_wm')).__name__)\n"
    )
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.split()[-2:] == ["ContactGuardWMPolicy", "ContactGuardWMConfig"]


@pytest.mark.parametrize(
    "name", ["contactguard_wm_paper.json", "contactguard_wm_cpu.json", "contactguard_wm_cpu48.json"]
)
def test_configs_parse_as_lerobot_train_configs(name):
    """The package's configs/*.json, found as an installed wheel finds them (importlib.resources), are
    `lerobot-train --config_path` files: lerobot's own parser reads them."""
    from importlib.resources import as_file, files

    import draccus
    from lerobot.configs.train import TrainPipelineConfig

    with as_file(files("lerobot_contactguard.configs") / name) as path, draccus.config_type("json"):
        cfg = draccus.parse(TrainPipelineConfig, str(path), args=["--policy.device=cpu"])
    assert isinstance(cfg.policy, ContactGuardWMConfig)
    assert cfg.policy.push_to_hub is False and cfg.policy.n_context == 3 and cfg.policy.n_targets == 5
    if "paper" in name:  # the paper's file states the paper's defaults
        defaults = ContactGuardWMConfig(device="cpu")
        for field in (
            "image_size", "depth", "ffn_dim", "sigreg_weight", "sigreg_directions", "optimizer_lr", "residual",
            "open_loop_training",
        ):  # fmt: skip
            assert getattr(cfg.policy, field) == getattr(defaults, field), field
        assert cfg.batch_size == 64
    else:
        assert cfg.num_workers == 1 and cfg.policy.image_size < 224  # one loader process beside the update
        assert cfg.policy.residual and cfg.policy.open_loop_training
        assert cfg.policy.view_fusion == "concat"  # the wrist view's contact must not be averaged away


def test_contact_actions_are_the_gripper_names_or_the_named_ones():
    names = ["waist.pos", "left_gripper.pos", "elbow.pos", "Right_Gripper.pos"]
    cfg = ContactGuardWMConfig(device="cpu", contact_weight=4.0, action_feature_names=names)
    assert cfg.contact_action_indices() == [1, 3]
    named = ContactGuardWMConfig(
        device="cpu", contact_weight=4.0, action_feature_names=names, contact_action_names=["elbow.pos"]
    )
    assert named.contact_action_indices() == [2]


@pytest.mark.parametrize(
    ("names", "contact_names", "message"),
    [
        (None, None, "needs the action names"),
        (["joint_0.pos", "joint_1.pos"], None, r"no action name contains 'gripper' \(\['joint_0.pos'"),
        (
            ["joint_0.pos"],
            ["claw.pos"],
            r"contact_action_names 'claw.pos' is not among the action names \['joint_0.pos'\]: name the gripper",
        ),
    ],
)
def test_contact_actions_that_cannot_be_found_are_named(names, contact_names, message):
    cfg = ContactGuardWMConfig(
        device="cpu", contact_weight=4.0, action_feature_names=names, contact_action_names=contact_names
    )
    with pytest.raises(ValueError, match=message):
        cfg.contact_action_indices()
