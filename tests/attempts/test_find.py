import json

import draccus
import pytest
from attempts.grasp_data import SO101_CLOSE_START, SO101_HELD
from helpers.datasets import make_dataset

from lerobot_contactguard.attempts import DatasetSource, LabelConfig, find_attempts
from lerobot_contactguard.robots.trigger import GripperTrigger, TriggerConfig
from lerobot_contactguard.scripts.contactguard_attempts import main as attempts_main

PIPER = TriggerConfig(preset="piper")


def test_what_contactguard_attempts_writes_is_what_find_attempts_returns(grasp_dataset, tmp_path):
    source = DatasetSource(root=grasp_dataset.root)
    found = find_attempts(source, PIPER, LabelConfig(source="weak"))
    out = tmp_path / "attempts.json"
    attempts_main([f"--dataset.root={grasp_dataset.root}", "--trigger.preset=piper", f"--output={out}"])
    report = json.loads(out.read_text())
    assert report["attempts"] == [a.to_dict() for a in found.attempts]
    assert report["skipped"] == [s._asdict() for s in found.skipped]
    assert report["trigger"] == found.trigger.to_dict()
    assert [(a.episode_index, a.closure_frame, a.label) for a in found.attempts] == [
        (0, 30, 1),  # scripted: episode 0 fails its first grasp, holds the second
        (0, 60, 0),
        (1, 20, 0),
        (2, 50, 1),
    ]
    assert all(a.weak and a.label_source == "weak" for a in found.attempts)
    assert len(found.skipped) == 3


def test_labelled_leaves_out_the_attempts_the_source_cannot_label(grasp_dataset, tmp_path):
    labels = tmp_path / "labels.csv"
    labels.write_text("episode_index,attempt_index,label\n0,1,0\n2,1,1\n")
    found = find_attempts(DatasetSource(root=grasp_dataset.root), PIPER, LabelConfig("file", path=labels))
    assert [a.label for a in found.attempts] == [None, 0, None, 1]
    assert [(a.episode_index, a.attempt_index, a.label) for a in found.labelled()] == [(0, 1, 0), (2, 1, 1)]
    unlabelled = find_attempts(DatasetSource(root=grasp_dataset.root), PIPER, LabelConfig(source="none"))
    with pytest.raises(ValueError, match=r"None of the 4 grasp attempts .* has a label from source 'none'"):
        unlabelled.labelled()


def test_a_dataset_with_other_actions_or_no_closures_is_refused(grasp_dataset, tmp_path):
    names = grasp_dataset.meta.names["action"]
    with pytest.raises(
        ValueError, match=r"The dataset .* has 7 action values .*, the world model 1: \['a0'\]"
    ):
        find_attempts(DatasetSource(root=grasp_dataset.root), PIPER, LabelConfig(), action_names=["a0"])
    assert find_attempts(DatasetSource(root=grasp_dataset.root), PIPER, LabelConfig(), action_names=names)
    blobs = make_dataset(tmp_path / "blobs", n_episodes=1, action_dim=7, cameras=("top",))
    never_closes = GripperTrigger.from_preset("custom", grippers=(6,), close_threshold=-5.0)
    with pytest.raises(ValueError, match=r"No grasp attempts found in .*blobs with trigger"):
        find_attempts(DatasetSource(root=blobs.root), never_closes, LabelConfig(source="none"))


def test_so101_closures_through_the_clis_trigger_factory(so101_dataset):
    """``--trigger.preset=so101`` as the commands parse it finds each grasp of an SO-101 recording."""
    trigger = draccus.parse(TriggerConfig, args=["--preset=so101"])
    found = find_attempts(DatasetSource(root=so101_dataset.root), trigger, LabelConfig(source="none"))
    assert found.trigger.gripper_names == ("gripper.pos",) and found.trigger.gripper_indices == (5,)
    assert found.skipped == []
    assert [(a.episode_index, a.closure_frame, a.anchor_frame) for a in found.attempts] == [
        (episode, SO101_CLOSE_START + 3, SO101_CLOSE_START + 3 - 15) for episode in range(len(SO101_HELD))
    ]  # 35 -> 1 in six frames: 29.3, 23.7, 18.0, 12.3 (the first below 15)
