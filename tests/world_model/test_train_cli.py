"""`lerobot-train --policy.type=contactguard_wm` through the CLI, then strict reloads of its checkpoint."""

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from helpers.paths import PIPER_DATASET, REPO_ROOT
from lerobot.configs.policies import PreTrainedConfig
from safetensors.torch import load_file, save_file

from lerobot_contactguard.configs import config_path
from lerobot_contactguard.world_model import ContactGuardWMPolicy, load_world_model

pytestmark = pytest.mark.slow
TINY_FLAGS = [
    "--policy.image_size=32",
    '--policy.encoder_kwargs={"depth": 1, "patch_size": 8}',
    "--policy.depth=1",
    "--policy.sigreg_directions=64",
    "--batch_size=4",
    "--log_freq=1",
    "--save_freq=1000",
    "--wandb.enable=false",
]


def run_lerobot_train(*args: str) -> str:
    """lerobot-train with ``args``, offline on one thread; fails the test with its stderr on an error."""
    cmd = [str(Path(sys.executable).with_name("lerobot-train")), *args]
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    result = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600, cwd=REPO_ROOT)
    assert result.returncode == 0, result.stderr[-4000:]
    return result.stdout + result.stderr


def lerobot_train(dataset_root: Path, output_dir: Path, steps: int, *extra: str) -> str:
    return run_lerobot_train(
        "--policy.type=contactguard_wm",
        "--dataset.repo_id=local/x",
        f"--dataset.root={dataset_root}",
        "--policy.push_to_hub=false",
        f"--output_dir={output_dir}",
        "--num_workers=0",
        f"--steps={steps}",
        "--policy.device=cpu",
        *TINY_FLAGS,
        *extra,
    )


def _probe_inputs(policy: ContactGuardWMPolicy, size: tuple[int, int]) -> tuple[dict, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    obs = {key: torch.rand(2, 3, 3, *size, generator=gen) for key in policy.camera_keys}  # (B, T=C, 3, H, W)
    actions = torch.randn(2, 6, policy.action_dim, generator=gen)
    return obs, actions


def _latents_and_rollout(policy, obs, actions) -> tuple[torch.Tensor, torch.Tensor]:
    with torch.no_grad():
        z = policy.encode_observation(obs)  # (B, C, D)
        return z, policy.rollout(z, actions)


def test_lerobot_train_cli_three_cameras_then_strict_reload(tiny_dataset_root, tmp_path):
    out = tmp_path / "run"
    log = lerobot_train(tiny_dataset_root, out, 3, "--policy.view_fusion=concat")  # the CPU config's fusion
    assert "loss_pred" in log and "loss_sigreg" in log  # the policy's sub-losses reach lerobot's logger
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    config = json.loads((ckpt / "config.json").read_text())
    assert config["type"] == "contactguard_wm" and config["n_context"] == 3
    assert config["view_fusion"] == "concat"
    assert config["action_feature_names"] == [f"joint_{i}.pos" for i in range(14)]

    loaded = load_world_model(out)  # the run directory resolves to checkpoints/last
    strict = ContactGuardWMPolicy.from_pretrained(ckpt, strict=True)
    cfg = PreTrainedConfig.from_pretrained(ckpt)
    assert len(loaded.camera_keys) == 3 and loaded.action_dim == 14 and not loaded.training
    assert loaded.encoder.proj.in_features == 3 * loaded.encoder.backbone.num_features
    weights = load_file(ckpt / "model.safetensors")
    stats = json.loads((tiny_dataset_root / "meta" / "stats.json").read_text())
    torch.testing.assert_close(weights["action_mean"], torch.tensor(stats["action"]["mean"]))

    obs, actions = _probe_inputs(loaded, (24, 40))
    z1, r1 = _latents_and_rollout(loaded, obs, actions)
    z2, r2 = _latents_and_rollout(strict, obs, actions)
    assert torch.equal(z1, z2) and torch.equal(r1, r2)
    assert loaded.fingerprint() == strict.fingerprint()

    again = tmp_path / "again"
    loaded.save_pretrained(again)
    reloaded = load_world_model(again)
    z3, r3 = _latents_and_rollout(reloaded, obs, actions)
    assert torch.equal(z1, z3) and torch.equal(r1, r3)
    assert reloaded.fingerprint() == loaded.fingerprint()

    fresh = ContactGuardWMPolicy(cfg).eval()  # same architecture, untrained: different latents
    assert not torch.allclose(_latents_and_rollout(fresh, obs, actions)[0], z1)
    assert fresh.fingerprint() != loaded.fingerprint()

    weights.pop("action_std")  # a checkpoint missing a weight is refused, not silently re-initialised
    save_file(weights, again / "model.safetensors")
    with pytest.raises(RuntimeError, match="action_std"):
        load_world_model(again)
    with pytest.raises(FileNotFoundError, match=r"expected config\.json and model\.safetensors"):
        load_world_model(tmp_path)


@pytest.mark.skipif(not PIPER_DATASET.is_dir(), reason=f"{PIPER_DATASET} is absent")
def test_lerobot_train_on_the_real_piper_recording(tmp_path):
    dataset = tmp_path / "piper_pick_pen"
    shutil.copytree(PIPER_DATASET, dataset)  # lerobot may write beside a dataset: keep ../shared untouched
    out = tmp_path / "run"
    log = lerobot_train(dataset, out, 2, "--policy.contact_weight=4")  # its gripper: "gripper.pos"
    contact = [float(v) for v in re.findall(r"contact_windows:([0-9.]+)", log)]
    assert len(contact) == 2 and all(0.0 <= v <= 1.0 for v in contact)
    policy = load_world_model(out)
    assert policy.contact_index == [6] and policy.config.contact_weight == 4.0
    assert policy.camera_keys == ["observation.images.top", "observation.images.wrist"]
    assert policy.action_dim == 7
    assert policy.config.action_feature_names[-1] == "gripper.pos"
    obs, actions = _probe_inputs(policy, (240, 424))
    z, rolled = _latents_and_rollout(policy, obs, actions)
    assert z.shape == (2, 3, 192) and rolled.shape == (2, 6, 192) and torch.isfinite(rolled).all()


def test_the_repositorys_cpu_config_trains_through_lerobot_train(tiny_dataset_root, tmp_path):
    """The package's `contactguard_wm_cpu` config (what `make demo` trains) parses and runs, its options included."""
    out = tmp_path / "cpu_config"
    run_lerobot_train(
        f"--config_path={config_path('contactguard_wm_cpu')}",
        "--dataset.repo_id=local/x",
        f"--dataset.root={tiny_dataset_root}",
        f"--output_dir={out}",
        "--steps=2",
        "--batch_size=4",
        "--policy.image_size=32",  # scalar flags only: next to --config_path draccus does not parse lists
        "--save_freq=1000",
    )
    policy = load_world_model(out)
    assert policy.config.residual and policy.config.open_loop_training
    assert policy.config.n_context == 3 and policy.config.sigreg_weight == pytest.approx(0.36)
    context, actions = torch.randn(2, 3, 192), torch.randn(2, 6, 14)
    with torch.no_grad():
        open_loop, _ = policy.predict_open_loop(torch.cat([context, torch.zeros(2, 6, 192)], 1), actions)
        torch.testing.assert_close(open_loop, policy.rollout(context, actions))
