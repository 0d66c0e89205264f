import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_contactguard.attempts.extract import GraspAttempt, episode_columns, extract_attempts
from lerobot_contactguard.robots.trigger import GripperTrigger


def piper_trigger(dataset):
    return GripperTrigger.from_preset("piper", dataset.meta.names["action"])


def test_attempts_and_skips_on_scripted_grasps(grasp_dataset):
    attempts, skipped = extract_attempts(
        grasp_dataset, piper_trigger(grasp_dataset), k_pre=15, n_context=3, horizon=30
    )
    found = [(a.episode_index, a.attempt_index, a.closure_frame, a.anchor_frame, a.gripper) for a in attempts]
    assert found == [(0, 0, 30, 15, 6), (0, 1, 60, 45, 6), (1, 0, 20, 5, 6), (2, 1, 50, 35, 6)]
    assert all(a.label is None for a in attempts)
    by_key = {(s.episode_index, s.closure_frame): s.reason for s in skipped}
    assert set(by_key) == {(1, 0), (2, 10), (3, 55)}
    assert "first frame" in by_key[(1, 0)]
    assert "history" in by_key[(2, 10)]
    assert "past the episode end" in by_key[(3, 55)]


def test_window_sizes_change_what_fits(grasp_dataset):
    trigger = piper_trigger(grasp_dataset)
    attempts, _ = extract_attempts(grasp_dataset, trigger, k_pre=5, n_context=3, horizon=6)
    assert (2, 10, 5) in [(a.episode_index, a.closure_frame, a.anchor_frame) for a in attempts]
    assert (3, 55) in [(a.episode_index, a.closure_frame) for a in attempts]
    fits, _ = extract_attempts(grasp_dataset, trigger, k_pre=15, n_context=16, horizon=30)
    assert (0, 30) in [(a.episode_index, a.closure_frame) for a in fits]  # history frames 0..15
    _, skipped = extract_attempts(grasp_dataset, trigger, k_pre=15, n_context=17, horizon=30)
    assert (0, 30) in [(s.episode_index, s.closure_frame) for s in skipped]  # would need frame -1


def test_rows_point_at_the_right_frames_in_a_filtered_dataset(grasp_dataset):
    subset = LeRobotDataset("local/grasps", root=grasp_dataset.root, episodes=[2, 3])
    columns = episode_columns(subset, ["action"])
    assert sorted(columns) == [2, 3]
    row = int(columns[3]["row"][7])
    item = subset[row]
    assert int(item["episode_index"]) == 3 and int(item["frame_index"]) == 7
    attempts, _ = extract_attempts(subset, piper_trigger(subset))
    assert [(a.episode_index, a.closure_frame) for a in attempts] == [(2, 50)]


def test_bad_window_arguments(grasp_dataset):
    with pytest.raises(ValueError, match="k_pre"):
        extract_attempts(grasp_dataset, piper_trigger(grasp_dataset), k_pre=-1)
    with pytest.raises(ValueError, match="horizon"):
        extract_attempts(grasp_dataset, piper_trigger(grasp_dataset), horizon=0)


def test_missing_feature_is_named(grasp_dataset):
    with pytest.raises(KeyError, match="no feature"):
        episode_columns(grasp_dataset, ["observation.velocity"])


def test_piper_recording_has_two_closures(piper_dataset):
    attempts, skipped = extract_attempts(
        piper_dataset, piper_trigger(piper_dataset), k_pre=15, n_context=3, horizon=30
    )
    assert len(attempts) == 2
    first, second = attempts
    assert 150 <= first.closure_frame <= 180 and 215 <= second.closure_frame <= 240
    assert (first.anchor_frame, second.anchor_frame) == (first.closure_frame - 15, second.closure_frame - 15)
    assert [a.attempt_index for a in attempts] == [0, 1]
    assert [(s.closure_frame, "first frame" in s.reason) for s in skipped] == [
        (0, True)
    ]  # recording starts closed


def test_attempt_row_is_json_ready():
    row = GraspAttempt(1, 0, 40, 25, label=1, label_source="file").to_dict()
    assert row["closure_frame"] == 40 and row["label"] == 1 and row["weak"] is False


def test_a_horizon_that_does_not_pass_the_closure_is_refused(grasp_dataset):
    """Issue 13, case 11: one check of (k_pre, C, K), the same for every command."""
    with pytest.raises(ValueError, match=r"`horizon` \(K=10\) must exceed `k_pre` \(40\)"):
        extract_attempts(grasp_dataset, piper_trigger(grasp_dataset), k_pre=40, horizon=10)
    with pytest.raises(ValueError, match=r"must exceed `k_pre` \(15\)"):
        extract_attempts(grasp_dataset, piper_trigger(grasp_dataset), k_pre=15, horizon=15)
