import json

import numpy as np
import pytest
from attempts.grasp_data import SO101_HELD

from lerobot_contactguard.attempts.extract import extract_attempts
from lerobot_contactguard.attempts.labels import LabelConfig, WeakLabelConfig, label_attempts, weak_label
from lerobot_contactguard.robots.trigger import GripperTrigger

# (episode, closure) -> failure, as scripted in conftest.GRASP_EPISODES
TRUTH = {(0, 30): 1, (0, 60): 0, (1, 20): 0, (2, 50): 1}


@pytest.fixture(scope="module")
def setup(grasp_dataset):
    trigger = GripperTrigger.from_preset("piper", grasp_dataset.meta.names["action"])
    attempts, _ = extract_attempts(grasp_dataset, trigger)
    return grasp_dataset, trigger, attempts


def labels_of(attempts):
    return {(a.episode_index, a.closure_frame): a.label for a in attempts}


def test_weak_labels_read_the_gripper_gap(setup):
    dataset, trigger, attempts = setup
    labelled = label_attempts(attempts, dataset, LabelConfig(source="weak"), trigger)
    assert labels_of(labelled) == TRUTH
    assert all(a.weak and a.label_source == "weak" for a in labelled)


def test_weak_label_needs_enough_closed_frames():
    trigger = GripperTrigger((0,), 50.0, True, 10.0)
    command = np.array([100, 100, 0, 0, 100, 100, 100.0])
    measured = np.array([100, 100, 60, 40, 40, 80, 100.0])
    assert weak_label(command, measured, 2, trigger, WeakLabelConfig(settle_frames=5), window=10) is None
    held = np.array([100, 100, 0, 0, 0, 0, 0, 0.0])
    gap = np.array([100, 100, 60, 40, 40, 40, 40, 40.0])
    assert weak_label(held, gap, 2, trigger, WeakLabelConfig(settle_frames=4), window=10) == 0
    assert weak_label(held, gap, 2, trigger, WeakLabelConfig(settle_frames=4, min_gap=0.5), window=10) == 1


def test_episode_field_labels(setup):
    dataset, trigger, attempts = setup
    labelled = label_attempts(
        attempts, dataset, LabelConfig(source="episode_field", field="episode_success"), trigger
    )
    assert labels_of(labelled) == TRUTH
    assert not any(a.weak for a in labelled)
    inverted = label_attempts(
        attempts, dataset, LabelConfig(source="episode_field", field_means="failure"), trigger
    )
    assert labels_of(inverted) == {k: 1 - v for k, v in TRUTH.items()}


def test_a_non_binary_label_field_is_named_not_read_as_an_outcome(setup):
    """A field of other values (a reward, a joint) was read as nonzero = success."""
    dataset, trigger, attempts = setup
    with pytest.raises(
        ValueError, match=r"label field 'observation.state' is .* in episode 0 \(frame \d+\); expected 0 or 1"
    ):
        label_attempts(
            attempts, dataset, LabelConfig(source="episode_field", field="observation.state"), trigger
        )


def test_episode_field_missing(setup):
    dataset, trigger, attempts = setup
    with pytest.raises(KeyError, match="'grasp_ok'"):
        label_attempts(attempts, dataset, LabelConfig(source="episode_field", field="grasp_ok"), trigger)


def test_csv_file_with_outcome_column(setup, tmp_path):
    dataset, trigger, attempts = setup
    path = tmp_path / "labels.csv"
    path.write_text("episode_index,attempt_index,outcome\n0,0,failure\n0,1,success\n2,1,failure\n")
    labelled = label_attempts(attempts, dataset, LabelConfig(source="file", path=path), trigger)
    assert labels_of(labelled) == {(0, 30): 1, (0, 60): 0, (1, 20): None, (2, 50): 1}
    assert {a.label_source for a in labelled if a.label is not None} == {"file"}


def test_json_file_with_labels(setup, tmp_path):
    dataset, trigger, attempts = setup
    path = tmp_path / "labels.json"
    path.write_text(
        json.dumps([{"episode_index": 1, "attempt_index": 0, "label": 1, "failure_kind": "slip"}])
    )
    labelled = label_attempts(attempts, dataset, LabelConfig(source="file", path=path), trigger)
    (only,) = [a for a in labelled if a.label is not None]
    assert (only.episode_index, only.label, only.failure_kind) == (1, 1, "slip")


def test_file_naming_missing_episodes(setup, tmp_path):
    dataset, trigger, attempts = setup
    path = tmp_path / "labels.csv"
    path.write_text("episode_index,attempt_index,label\n0,0,1\n7,0,0\n9,1,1\n")
    with pytest.raises(ValueError, match=r"labels episodes \[7, 9\]"):
        label_attempts(attempts, dataset, LabelConfig(source="file", path=path), trigger)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("episode_index,attempt_index,label\n0,0,2\n", "label '2'"),
        ("episode_index,attempt_index,outcome\n0,0,maybe\n", "outcome 'maybe'"),
        ("episode_index,label\n0,1\n", "'attempt_index'"),
        # issue 13, cases 7 and 15: non-binary labels, duplicates and bad values name the file and the row
        (
            "episode_index,attempt_index,label\n0,0,1\n0,1,0.7\n",
            r"row 1 \(line 3\) has label '0\.7'; labels are exactly",
        ),
        ("episode_index,attempt_index,label\n0,0,yes\n", r"row 0 \(line 2\) has label 'yes'"),
        ("episode_index,attempt_index,label\n0,0,-1\n", r"row 0 \(line 2\) has label '-1'"),
        (
            "episode_index,attempt_index,label,note\n0,0,0,ok\n2,1,1,\n0,0,1,redo\n",
            r"row 0 \(line 2\) and row 2 \(line 4\) both label episode 0 attempt 0 \(conflicting labels 0 and 1\)",
        ),
        (
            "episode_index,attempt_index,label\n0,0,1\n0,0,1\n",
            r"both label episode 0 attempt 0 \(the same label",
        ),
        (
            "episode_index,attempt_index,label\nzero,0,1\n",
            r"row 0 \(line 2\) has episode_index 'zero'; expected an integer",
        ),
        ("episode_index,attempt_index,label\n0,1.5,1\n", r"row 0 \(line 2\) has attempt_index '1\.5'"),
    ],
)
def test_bad_label_files(setup, tmp_path, text, message):
    dataset, trigger, attempts = setup
    path = tmp_path / "labels.csv"
    path.write_text(text)
    with pytest.raises((KeyError, ValueError), match=message) as info:
        label_attempts(attempts, dataset, LabelConfig(source="file", path=path), trigger)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            '{"episode_index": 0, "attempt_index": 0, "label": 1}\n{"episode_index": 0,\n',
            r"line 2 is not valid JSON",
        ),
        ('{"episode_index": 0, "attempt_index": 0, "label": 0.7}\n', r"row 0 \(line 1\) has label 0\.7"),
        ('[{"episode_index": 0, "attempt_index": 0, "label": true}]', r"item 0 has label True"),
        ("[1, 2]", r"item 0 is int, expected an object"),
    ],
)
def test_bad_json_label_files(setup, tmp_path, text, message):
    dataset, trigger, attempts = setup
    path = tmp_path / ("labels.json" if text.startswith("[") else "labels.jsonl")
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as info:
        label_attempts(attempts, dataset, LabelConfig(source="file", path=path), trigger)
    assert str(path) in str(info.value)


def test_sim_attempts_matched_by_closure_frame(setup, tmp_path):
    dataset, trigger, attempts = setup
    rows = [  # the simulator's own numbering and a one-frame offset must not matter
        {
            "episode_index": 0,
            "attempt_index": 5,
            "closure_frame": 31,
            "label": 1,
            "failure_kind": "miss",
            "perturbation": "x",
            "perturbation_mode": "lateral",
        },
        {
            "episode_index": 2,
            "attempt_index": 0,
            "closure_frame": 50,
            "label": 0,
            "failure_kind": None,
            "perturbation": None,
            "perturbation_mode": "nominal",
        },
        {
            "episode_index": 2,
            "attempt_index": 1,
            "closure_frame": 58,
            "label": 1,
            "failure_kind": "slip",
            "perturbation": None,
        },
    ]
    path = tmp_path / "contactguard_attempts.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    labelled = label_attempts(attempts, dataset, LabelConfig(source="sim", path=path), trigger)
    assert labels_of(labelled) == {(0, 30): 1, (0, 60): None, (1, 20): None, (2, 50): 0}
    assert [a.failure_kind for a in labelled if a.label == 1] == ["miss"]
    # the perturbation mode is each attempt's cause, whatever its outcome; unlabelled attempts have none
    assert {(a.episode_index, a.closure_frame): a.cause for a in labelled} == {
        (0, 30): "lateral", (0, 60): None, (1, 20): None, (2, 50): "nominal"
    }  # fmt: skip


def test_sim_source_without_file(setup):
    dataset, trigger, attempts = setup
    with pytest.raises(FileNotFoundError, match=r"contactguard_attempts\.jsonl"):
        label_attempts(attempts, dataset, LabelConfig(source="sim"), trigger)


def test_config_validation():
    with pytest.raises(ValueError, match="Unknown label source 'oracle'"):
        LabelConfig(source="oracle")
    with pytest.raises(ValueError, match="needs `path`"):
        LabelConfig(source="file")
    with pytest.raises(ValueError, match="min_gap"):
        WeakLabelConfig(min_gap=5.0)


def test_piper_weak_labels_first_fails_second_succeeds(piper_dataset):
    trigger = GripperTrigger.from_preset("piper", piper_dataset.meta.names["action"])
    attempts, _ = extract_attempts(piper_dataset, trigger)
    labelled = label_attempts(attempts, piper_dataset, LabelConfig(source="weak"), trigger)
    assert [a.label for a in labelled] == [1, 0]
    assert all(a.weak for a in labelled)


def test_so101_weak_labels_tell_an_object_from_an_empty_close(so101_dataset):
    """Command ~1 with the fingers stopped at ~10 is a held object; ~2 with the fingers following is empty."""
    trigger = GripperTrigger.from_preset("so101", so101_dataset.meta.names["action"])
    attempts, _ = extract_attempts(so101_dataset, trigger)
    labelled = label_attempts(attempts, so101_dataset, LabelConfig(source="weak"), trigger)
    assert [a.label for a in labelled] == [0 if held else 1 for held in SO101_HELD]
    assert all(a.weak for a in labelled)
