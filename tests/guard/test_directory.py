"""The guard directory on the Hub without the Hub: local round trips, the offline Hub cache, a fresh process,
the exact files a push uploads, and the errors of a bad guard directory (the card: test_model_card.py)."""

import hashlib
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers.tiny_guard import CAMERAS, chunk, frames
from huggingface_hub import HfApi
from huggingface_hub import constants as hub_constants
from lerobot.processor import PolicyProcessorPipeline
from safetensors.torch import load_file, save_file

from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.guard.directory import GUARD_JSON, relative_files
from lerobot_contactguard.world_model import load_world_model

REPO_ID = "org/contactguard-tiny"
EXPECTED_FILES = [
    "README.md",
    "guard.json",
    "probe.json",
    "probe.safetensors",
    "world_model/config.json",
    "world_model/model.safetensors",
    "world_model/policy_postprocessor.json",
    "world_model/policy_postprocessor_step_0_unnormalizer_processor.safetensors",
    "world_model/policy_preprocessor.json",
    "world_model/policy_preprocessor_step_3_normalizer_processor.safetensors",
]


@pytest.fixture(scope="module")
def inputs():
    """Four ticks of observations and, per tick, a success and a failure chunk."""
    rng = np.random.default_rng(3)
    chunks = [chunk(kind, seed=tick) for tick in range(4) for kind in ("success", "failure")]
    return frames(rng, 4), chunks


def p_fails(guard, inputs) -> list[float]:
    observations, chunks = inputs
    guard.reset()
    result = []
    for tick, obs in enumerate(observations):
        guard.observe(obs)
        result += [guard.check(c).p_fail for c in chunks[2 * tick : 2 * tick + 2]]
    return result


def populate_hub_cache(cache: Path, repo_id: str, folder: Path) -> str:
    """Lays ``folder`` out as huggingface_hub caches a download: blobs, a snapshot of links, refs/main."""
    repo = cache / f"models--{repo_id.replace('/', '--')}"
    commit = hashlib.sha1(repo_id.encode()).hexdigest()
    for name in relative_files(folder):
        data = (folder / name).read_bytes()
        blob = repo / "blobs" / hashlib.sha256(data).hexdigest()
        blob.parent.mkdir(parents=True, exist_ok=True)
        blob.write_bytes(data)
        link = repo / "snapshots" / commit / name
        link.parent.mkdir(parents=True, exist_ok=True)
        link.symlink_to(os.path.relpath(blob, link.parent))
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text(commit)
    return commit


# ----- the directory -----------------------------------------------------------------------------------------
def test_save_pretrained_writes_the_hub_layout_in_safetensors_and_json_only(saved):
    files = relative_files(saved)
    assert files == EXPECTED_FILES
    assert all(name.endswith((".json", ".safetensors", ".md")) for name in files)  # never pickle


def test_guard_json_records_what_the_guard_expects(guard, saved):
    info = json.loads((saved / GUARD_JSON).read_text())
    assert info["format_version"] == 1 and info["package_version"] == "0.1.0"
    assert (info["tau"], info["k_pre"], info["horizon"], info["fps"]) == (guard.tau, 15, 30, 50)
    assert info["trigger"] == guard.trigger.to_dict() and info["trigger"]["gripper_indices"] == [6, 13]
    assert info["camera_keys"] == CAMERAS and info["action_names"] == guard.action_names
    assert info["world_model_fingerprint"] == guard.world_model.fingerprint()
    assert info["probe_metrics"]["auc"] == guard.probe.val_metrics["auc"]
    assert info["metadata"]["offline_metrics"] == {"test_auc": 0.9731, "balanced_accuracy": 0.91}
    assert (info["fail_safe_verdict"], info["latency_budget_ms"]) == ("abort", None)
    assert info["world_model"]["n_context"] == 3 and info["world_model"]["latent_dim"] == 16


def test_local_round_trip_gives_the_same_guard_and_p_fail(guard, saved, inputs):
    loaded = ContactGuard.from_pretrained(saved)
    assert loaded.fingerprint == guard.fingerprint
    assert (loaded.config, loaded.trigger, loaded.metadata) == (guard.config, guard.trigger, guard.metadata)
    assert (loaded.camera_keys, loaded.action_names, loaded.tau) == (
        guard.camera_keys,
        guard.action_names,
        guard.tau,
    )
    expected = p_fails(guard, inputs)
    assert {p > guard.tau for p in expected} == {True, False}  # the inputs exercise both verdicts
    np.testing.assert_allclose(
        p_fails(loaded, inputs), expected, atol=1e-6
    )  # probe weights stored as float32


def test_runtime_settings_can_be_overridden_at_load(saved):
    loaded = ContactGuard.from_pretrained(saved, fail_safe_verdict="pass", latency_budget_ms=50.0)
    assert (loaded.config.fail_safe_verdict, loaded.config.latency_budget_ms) == ("pass", 50.0)


def test_the_world_model_folder_loads_on_its_own_with_its_processors(guard, saved):
    world_model = load_world_model(saved / "world_model")
    assert world_model.fingerprint() == guard.fingerprint
    pre = PolicyProcessorPipeline.from_pretrained(
        saved / "world_model", config_filename="policy_preprocessor.json"
    )
    action = torch.from_numpy(chunk("failure")[:1])  # (1, A)
    batch = pre({"action": action, **{key: torch.rand(3, 32, 32) for key in CAMERAS}})
    torch.testing.assert_close(batch["action"], world_model.normalize_actions(action))


# ----- push --------------------------------------------------------------------------------------------------
def test_push_uploads_exactly_the_listed_files(guard, monkeypatch):
    calls = {}

    def create_repo(self, repo_id, **kwargs):
        calls["create_repo"] = (repo_id, kwargs)

    def upload_folder(self, *, repo_id, folder_path, **kwargs):
        calls["files"] = relative_files(Path(folder_path))
        calls["card"] = (Path(folder_path) / "README.md").read_text()
        calls["upload"] = (repo_id, kwargs)
        return "commit-info"

    monkeypatch.setattr(HfApi, "create_repo", create_repo)
    monkeypatch.setattr(HfApi, "upload_folder", upload_folder)
    assert guard.push_to_hub(REPO_ID, private=True, commit_message="guard v1") == "commit-info"
    assert guard.files_to_push() == EXPECTED_FILES == calls["files"]
    assert calls["create_repo"] == (REPO_ID, {"private": True, "repo_type": "model", "exist_ok": True})
    assert calls["upload"] == (REPO_ID, {"commit_message": "guard v1", "revision": None})
    assert f'ContactGuard.from_pretrained("{REPO_ID}")' in calls["card"]


# ----- the offline Hub cache and a fresh process -------------------------------------------------------------
@pytest.fixture
def offline(monkeypatch):
    """HF_HUB_OFFLINE=1 for this process too (huggingface_hub reads the variable once, at import)."""
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(hub_constants, "HF_HUB_OFFLINE", True)


def test_offline_load_from_the_hub_cache(guard, saved, inputs, tmp_path, offline):
    cache = tmp_path / "hub"
    populate_hub_cache(cache, REPO_ID, saved)
    loaded = ContactGuard.from_pretrained(REPO_ID, cache_dir=cache)
    np.testing.assert_allclose(p_fails(loaded, inputs), p_fails(guard, inputs), atol=1e-6)
    with pytest.raises(FileNotFoundError, match="neither a local guard directory nor a Hub repo"):
        ContactGuard.from_pretrained("org/not-cached", cache_dir=cache)


def test_a_fresh_process_loads_the_guard_offline_and_gives_the_same_p_fail(saved, inputs, tmp_path):
    home = tmp_path / "hf_home"
    populate_hub_cache(home / "hub", REPO_ID, saved)
    observations, chunks = inputs
    tensors = {f"obs/{t}/{key}": obs[key] for t, obs in enumerate(observations) for key in CAMERAS}
    tensors |= {f"chunk/{i}": torch.from_numpy(c) for i, c in enumerate(chunks)}
    save_file(tensors, tmp_path / "inputs.safetensors")
    script = textwrap.dedent(f"""
        import json
        from safetensors.torch import load_file
        from lerobot_contactguard.guard import ContactGuard

        guard = ContactGuard.from_pretrained({REPO_ID!r})
        data = load_file({str(tmp_path / "inputs.safetensors")!r})
        result = []
        for tick in range({len(observations)}):
            guard.observe({{key: data[f"obs/{{tick}}/{{key}}"] for key in guard.camera_keys}})
            result += [guard.check(data[f"chunk/{{2 * tick + i}}"]).p_fail for i in (0, 1)]
        print("P_FAIL", json.dumps(result))
    """)
    env = {**os.environ, "HF_HOME": str(home), "HF_HUB_OFFLINE": "1"}
    env.pop("HF_HUB_CACHE", None)
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=180
    )
    assert out.returncode == 0, out.stderr[-3000:]
    line = next(line for line in out.stdout.splitlines() if line.startswith("P_FAIL"))
    in_process = p_fails(ContactGuard.from_pretrained(saved), inputs)
    assert json.loads(line.removeprefix("P_FAIL ")) == in_process  # the same loaded guard, bit for bit


# ----- a bad guard directory ---------------------------------------------------------------------------------
@pytest.fixture
def copy(saved, tmp_path) -> Path:
    return Path(shutil.copytree(saved, tmp_path / "copy"))


def edit_guard_json(root: Path, **changes) -> None:
    info = json.loads((root / GUARD_JSON).read_text())
    (root / GUARD_JSON).write_text(json.dumps(info | changes))


def test_a_newer_format_version_is_refused(copy):
    edit_guard_json(copy, format_version=2, package_version="9.0.0")
    with pytest.raises(
        ValueError, match=r"format_version 2 .*lerobot_contactguard 9\.0\.0.* up to 1: upgrade"
    ):
        ContactGuard.from_pretrained(copy)


@pytest.mark.parametrize("name", ["guard.json", "probe.safetensors", "world_model/model.safetensors"])
def test_a_missing_file_is_named(copy, name):
    (copy / name).unlink()
    with pytest.raises(FileNotFoundError, match=name.split("/")[-1]):
        ContactGuard.from_pretrained(copy)


def test_altered_world_model_weights_fail_the_fingerprint_check(copy):
    weights = load_file(copy / "world_model" / "model.safetensors")
    weights["predictor.pos"] = weights["predictor.pos"] + 0.01
    save_file(weights, copy / "world_model" / "model.safetensors")
    with pytest.raises(ValueError, match=r"has fingerprint .* but .*guard\.json records"):
        ContactGuard.from_pretrained(copy)


def test_a_probe_fit_on_another_world_model_is_refused(copy):
    meta = json.loads((copy / "probe.json").read_text())
    (copy / "probe.json").write_text(json.dumps(meta | {"world_model_fingerprint": "0" * 64}))
    with pytest.raises(ValueError, match="fit on world model '0000"):
        ContactGuard.from_pretrained(copy)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"camera_keys": ["observation.images.top"]}, "records camera_keys=\\['observation.images.top'\\]"),
        ({"tau": 0.123}, "has tau=.*guard.json has tau=0.123"),
    ],
)
def test_guard_json_disagreeing_with_its_parts_is_refused(copy, changes, message):
    edit_guard_json(copy, **changes)
    with pytest.raises(ValueError, match=message):
        ContactGuard.from_pretrained(copy)


def test_a_folder_that_is_not_a_guard_and_a_missing_path_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"has no guard\.json: not a ContactGuard directory"):
        ContactGuard.from_pretrained(tmp_path)
    with pytest.raises(FileNotFoundError, match="neither a local guard directory"):
        ContactGuard.from_pretrained(tmp_path / "missing")


# ----- a damaged guard directory: the file and what is wrong, in one error (issue 13, case 13) -----------------
def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _drop_tau(root: Path) -> None:
    info = json.loads((root / GUARD_JSON).read_text())
    del info["tau"]
    (root / GUARD_JSON).write_text(json.dumps(info))


def _other_latent_dim(root: Path) -> None:
    config = json.loads((root / "world_model" / "config.json").read_text())
    (root / "world_model" / "config.json").write_text(json.dumps(config | {"latent_dim": 32}))


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (
            lambda root: _truncate(root / "probe.safetensors"),
            r"probe\.safetensors cannot be read .*truncated",
        ),
        (
            lambda root: _truncate(root / "world_model" / "model.safetensors"),
            r"model\.safetensors cannot be read .*truncated",
        ),
        (lambda root: _truncate(root / GUARD_JSON), r"guard\.json is not valid JSON"),
        (_drop_tau, r"guard\.json lacks \['tau'\]"),
        (lambda root: _truncate(root / "probe.json"), r"probe\.json is not valid JSON"),
        (
            _other_latent_dim,
            r"config\.json does not match the weights in .*model\.safetensors \(size mismatch",
        ),
    ],
)
def test_a_damaged_guard_directory_names_the_file_and_the_fault(copy, damage, message):
    damage(copy)
    with pytest.raises(ValueError, match=message):
        ContactGuard.from_pretrained(copy)


def test_the_training_range_and_frame_sizes_travel_in_guard_json(guard, tmp_path):
    shapes = {key: [32, 32] for key in CAMERAS}
    action_range = {"min": [-1.0] * 14, "max": [1.0] * 14}
    kept = ContactGuard(
        guard.world_model, guard.probe, guard.trigger, fps=50, action_range=action_range, frame_shapes=shapes
    )
    loaded = ContactGuard.from_pretrained(kept.save_pretrained(tmp_path / "g"))
    assert (loaded.action_range, loaded.frame_shapes) == (action_range, shapes)


def test_save_pretrained_never_overwrites_a_folder_of_yours(guard, tmp_path):
    (tmp_path / "README.md").write_text("my notes")
    with pytest.raises(FileExistsError, match=r"not empty and is not a guard directory.*README\.md"):
        guard.save_pretrained(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["README.md"]
    assert (tmp_path / "README.md").read_text() == "my notes"
