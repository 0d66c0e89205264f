"""Fixtures of the guard tests: a tiny real ContactGuard with recorded metadata, and its saved directory."""

from pathlib import Path

import pytest
from helpers.tiny_guard import tiny_guard, tiny_probe, tiny_world_model

from lerobot_contactguard.guard import GuardMetadata

METADATA = GuardMetadata(
    task="transfer the cube",
    robot_type="contactguard_aloha_sim",
    dataset_repo_id="local/aloha_cube",
    world_model_training={"steps": 200, "batch_size": 8},
    probe_training={"attempts": 32, "failures": 16},
    offline_metrics={"test_auc": 0.9731, "balanced_accuracy": 0.91},
    closed_loop={"success_rate_guarded": 0.8, "false_aborts": 2},
)


@pytest.fixture(scope="module")
def guard():
    world_model = tiny_world_model()
    return tiny_guard(world_model, tiny_probe(world_model), metadata=METADATA)


@pytest.fixture(scope="module")
def saved(guard, tmp_path_factory) -> Path:
    return guard.save_pretrained(tmp_path_factory.mktemp("guard") / "contactguard-tiny")
