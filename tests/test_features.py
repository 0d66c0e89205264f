import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch
from attempts.grasp_data import make_grasp_dataset, piper_root_or_skip
from helpers.tiny_guard import tiny_world_model
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_contactguard.attempts import DatasetSource, LabelConfig, extract_attempts, label_attempts
from lerobot_contactguard.features import UNLABELLED, AttemptFeatures, encode_labelled_attempts
from lerobot_contactguard.robots.trigger import GripperTrigger

K = 10


def tiny_features_model(meta, **overrides):
    """The tiny world model for ``meta``, every weight perturbed so that actions matter, as after training."""
    return tiny_world_model(meta, adaln_std=None, perturb_std=0.05, **overrides)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    episodes = [
        {"n_frames": 60, "closures": [(20, False), (45, True)]},
        {"n_frames": 50, "closures": [(25, True)]},
    ]
    dataset = make_grasp_dataset(tmp_path_factory.mktemp("feat") / "ds", episodes)
    trigger = GripperTrigger.from_preset("piper", dataset.meta.names["action"])
    attempts, _ = extract_attempts(dataset, trigger, k_pre=5, n_context=3, horizon=K)
    attempts = label_attempts(attempts, dataset, LabelConfig(source="weak"), trigger)
    return dataset, attempts, tiny_features_model(dataset.meta)


def test_shapes_labels_and_metadata(setup):
    dataset, attempts, wm = setup
    feats = AttemptFeatures.from_dataset(wm, dataset, attempts, batch_size=2, horizon=K)
    assert feats.context.shape == (3, 3, 16) and feats.actions.shape == (3, K, 7)
    assert feats.labels.tolist() == [1, 0, 0] and feats.weak.all()
    assert feats.episode_index.tolist() == [0, 0, 1] and feats.anchor_frame.tolist() == [15, 40, 20]
    assert feats.metadata["world_model_fingerprint"] == wm.fingerprint()
    assert feats.state is None


def test_context_is_the_encoded_history_and_actions_are_normalised(setup):
    dataset, attempts, wm = setup
    feats = AttemptFeatures.from_dataset(wm, dataset, attempts, batch_size=8, horizon=K)
    att = attempts[1]  # episode 0, anchor 40: frames 38, 39, 40
    items = [dataset[38 + i] for i in range(3)]
    obs = {k: torch.stack([it[k] for it in items])[None] for k in wm.camera_keys}  # (1, 3, 3, H, W)
    with torch.no_grad():
        expected = wm.encode_observation(obs)[0].numpy()  # (3, D)
    np.testing.assert_allclose(feats.context[1], expected, atol=1e-5)
    raw = np.stack([dataset[att.anchor_frame + k]["action"].numpy() for k in range(K)])
    stats = dataset.meta.stats["action"]
    np.testing.assert_allclose(
        feats.actions[1], (raw - stats["mean"]) / (stats["std"] + 1e-8), rtol=1e-4, atol=1e-4
    )


def test_current_and_predicted_latents(setup):
    dataset, attempts, wm = setup
    feats = AttemptFeatures.from_dataset(wm, dataset, attempts, horizon=K)
    np.testing.assert_array_equal(feats.current_latent(), feats.context[:, -1])
    with torch.no_grad():
        whole = wm.rollout(torch.from_numpy(feats.context), torch.from_numpy(feats.actions)).numpy()
    direct = whole[:, -1]
    np.testing.assert_allclose(feats.predicted_latent(wm, batch_size=2), direct, atol=1e-5)
    trajectory = feats.predicted_trajectory(wm, batch_size=2)  # (N, K, D), batched like the rollout
    assert trajectory.shape == (len(feats), K, whole.shape[-1])
    np.testing.assert_allclose(trajectory, whole, atol=1e-5)
    zero = feats.predicted_latent(wm, actions=np.zeros_like(feats.actions))
    assert not np.allclose(zero, direct)


def test_save_load_select(setup, tmp_path):
    dataset, attempts, wm = setup
    feats = AttemptFeatures.from_dataset(wm, dataset, attempts, horizon=K)
    feats.failure_kind[0] = "miss"
    loaded = AttemptFeatures.load(feats.save(tmp_path / "f"))
    np.testing.assert_array_equal(loaded.context, feats.context)
    assert loaded.failure_kind.tolist() == ["miss", "", ""] and loaded.metadata == feats.metadata
    sub = loaded.select(loaded.labels == 0)
    assert len(sub) == 2 and sub.episode_index.tolist() == [0, 1]
    assert feats.cause is None and loaded.cause is None  # weak labels record no cause

    causes = [
        dataclasses.replace(a, cause=c) for a, c in zip(attempts, ["lateral", None, "nominal"], strict=True)
    ]
    feats = AttemptFeatures.from_dataset(wm, dataset, causes, horizon=K)
    assert feats.cause.tolist() == ["lateral", "", "nominal"]
    loaded = AttemptFeatures.load(feats.save(tmp_path / "with_cause"))
    assert loaded.cause.tolist() == ["lateral", "", "nominal"]
    assert loaded.select(loaded.labels == 0).cause.tolist() == ["", "nominal"]


def test_unlabelled_and_state(setup):
    dataset, attempts, _ = setup
    wm = tiny_features_model(dataset.meta, use_state=True)
    unlabelled = [a.__class__(**{**a.to_dict(), "label": None}) for a in attempts]
    feats = AttemptFeatures.from_dataset(wm, dataset, unlabelled, horizon=K)
    assert (feats.labels == UNLABELLED).all() and len(feats.labelled()) == 0
    assert feats.state.shape == (3, 3, 7)
    assert feats.predicted_latent(wm).shape == (3, 16)


def test_bad_inputs(setup):
    dataset, attempts, wm = setup
    with pytest.raises(ValueError, match="No grasp attempts"):
        AttemptFeatures.from_dataset(wm, dataset, [], horizon=K)
    with pytest.raises(ValueError, match=r"needs frames 18\.\.59"):
        AttemptFeatures.from_dataset(wm, dataset, attempts[2:], horizon=40)


def test_piper_recording_video_frames():
    dataset = LeRobotDataset("local/piper_pick_pen", root=piper_root_or_skip())
    trigger = GripperTrigger.from_preset("piper", dataset.meta.names["action"])
    attempts, _ = extract_attempts(dataset, trigger, k_pre=15, n_context=3, horizon=30)
    wm = tiny_features_model(dataset.meta)
    feats = AttemptFeatures.from_dataset(wm, dataset, attempts, horizon=30)
    assert feats.context.shape == (2, 3, 16) and np.isfinite(feats.context).all()
    assert not np.allclose(feats.context[0], feats.context[1])


def test_future_latents_are_the_encoded_frames_after_the_anchor(setup):
    dataset, attempts, wm = setup
    late = attempts[2].__class__(**{**attempts[2].to_dict(), "closure_frame": 45, "anchor_frame": 40})
    feats = AttemptFeatures.from_dataset(wm, dataset, [attempts[1], late], horizon=K, future=True)
    assert feats.future.shape == (2, K, 16)
    start = 40 + 1  # episode 0, anchor 40: the future is frames 41 .. 50
    obs = {k: torch.stack([dataset[start + i][k] for i in range(K)])[None] for k in wm.camera_keys}
    with torch.no_grad():
        expected = wm.encode_observation(obs)[0].numpy()  # (K, D)
    np.testing.assert_allclose(feats.future[0], expected, atol=1e-5)
    np.testing.assert_array_equal(feats.future_latent()[0], feats.future[0, -1])
    # episode 1 has 50 frames: anchor 40 + K = frame 50 lies past its end, and only that step is NaN
    assert np.isnan(feats.future[1, -1]).all() and np.isfinite(feats.future[1, :-1]).all()
    loaded = AttemptFeatures.load(feats.save(Path(dataset.root).parent / "with_future"))
    np.testing.assert_array_equal(loaded.future, feats.future)
    assert loaded.select(np.array([1])).future.shape == (1, K, 16)
    with pytest.raises(ValueError, match="without future latents"):
        AttemptFeatures.from_dataset(wm, dataset, attempts, horizon=K).future_latent()

    # future="last" encodes frame t+K alone: the same z_{t+K} (NaN past the episode's end), a K-th of the frames
    last = AttemptFeatures.from_dataset(wm, dataset, [attempts[1], late], horizon=K, future="last")
    assert last.future.shape == (2, 1, 16)
    np.testing.assert_allclose(last.future_latent()[0], feats.future_latent()[0], atol=1e-6)
    assert np.isnan(last.future_latent()[1]).all()
    with pytest.raises(ValueError, match="future must be False, True or 'last', got 'all'"):
        AttemptFeatures.from_dataset(wm, dataset, attempts, horizon=K, future="all")


def test_encode_labelled_attempts_is_find_then_encode_with_the_guards_input_ranges(setup, tmp_path):
    dataset, attempts, wm = setup
    trigger = GripperTrigger.from_preset("piper", dataset.meta.names["action"])
    source = DatasetSource(root=Path(dataset.root))
    feats = encode_labelled_attempts(wm, source, trigger, LabelConfig(source="weak"), 5, K, batch_size=2)
    direct = AttemptFeatures.from_dataset(wm, dataset, attempts, horizon=K)
    np.testing.assert_allclose(feats.context, direct.context, atol=1e-6)
    np.testing.assert_array_equal(feats.labels, direct.labels)
    stats = dataset.meta.stats["action"]
    assert feats.metadata["action_range"] == {"min": stats["min"].tolist(), "max": stats["max"].tolist()}
    assert feats.metadata["frame_shapes"] == {key: [24, 32] for key in wm.camera_keys}

    labels = tmp_path / "labels.csv"
    labels.write_text("episode_index,attempt_index,label\n1,0,1\n")  # one of the three attempts
    only = encode_labelled_attempts(wm, source, trigger, LabelConfig("file", path=labels), 5, K)
    assert (only.episode_index.tolist(), only.labels.tolist()) == ([1], [1])
