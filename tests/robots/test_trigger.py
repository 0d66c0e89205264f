"""GripperTrigger: armed closures with hysteresis, step crossings, presets resolved against action names."""

import numpy as np
import pytest
import torch

from lerobot_contactguard.robots import TRIGGER_PRESETS
from lerobot_contactguard.robots.aloha_sim import JOINT_NAMES
from lerobot_contactguard.robots.piper import PIPER
from lerobot_contactguard.robots.trigger import GripperTrigger, TriggerConfig

PIPER_NAMES = list(PIPER.action_names)


def chunk(*gripper_columns, other=0.0):
    """(T, A) actions with the given gripper columns at dims 0 (+1) and a constant extra dim."""
    cols = [np.asarray(c, dtype=float) for c in gripper_columns]
    return np.stack([*cols, np.full(len(cols[0]), other)], axis=1)


ONE = GripperTrigger((0,), close_threshold=50.0, closed_below=True, hysteresis=10.0)


def test_one_arm_first_crossing():
    actions = chunk([100, 100, 80, 49, 10, 0, 0])
    assert ONE.first_closure(actions) == 3
    assert ONE.closures(actions) == [3]


def test_no_closure():
    actions = chunk([100, 90, 55, 51, 70, 100])
    assert ONE.first_closure(actions) is None
    assert ONE.closures(actions) == []
    assert ONE.scan(actions) == []


def test_closed_at_first_frame_is_not_an_attempt_but_reported():
    actions = chunk([0, 0, 30, 80, 100, 45, 0])
    events = ONE.scan(actions)
    assert [(e.frame, e.armed) for e in events] == [(0, False), (5, True)]
    assert ONE.closures(actions) == [5]


def test_closing_from_hysteresis_band_without_open_is_unarmed():
    actions = chunk([55, 52, 40, 20])
    assert ONE.first_closure(actions) is None
    assert [(e.frame, e.armed) for e in ONE.scan(actions)] == [(2, False)]


def test_noisy_command_crossing_twice_fires_once():
    actions = chunk([100, 70, 49, 51, 49, 58, 48, 0, 65, 40])
    # 51 and 58 stay inside the hysteresis band (< 60): no re-arm; 65 re-arms, 40 closes again
    assert ONE.closures(actions) == [2, 9]
    no_hysteresis = GripperTrigger((0,), 50.0, True, 0.0)
    assert no_hysteresis.closures(actions) == [2, 4, 6, 9]


def test_two_arms_each_with_own_state():
    left = [100, 100, 0, 0, 0, 0, 0, 0]
    right = [0, 100, 100, 100, 100, 30, 0, 100]
    trigger = GripperTrigger((0, 1), 50.0, True, 10.0)
    actions = chunk(left, right)
    events = trigger.scan(actions)
    assert [(e.frame, e.gripper, e.armed) for e in events] == [(0, 1, False), (2, 0, True), (5, 1, True)]
    assert trigger.closures(actions) == [2, 5]
    assert trigger.first_closure(actions[3:]) == 2  # online: a later chunk, left already closed


def test_simultaneous_closures_count_once():
    trigger = GripperTrigger((0, 1), 50.0, True, 10.0)
    assert trigger.closures(chunk([100, 0], [100, 0])) == [1]


def test_closed_above_direction():
    trigger = GripperTrigger((0,), close_threshold=0.8, closed_below=False, hysteresis=0.1)
    actions = chunk([0.0, 0.5, 0.75, 0.9, 1.0, 0.72, 0.85, 0.6, 0.95])
    assert trigger.closures(actions) == [3, 8]


def test_torch_chunk_matches_numpy():
    actions = chunk([100, 100, 80, 49, 10])
    assert ONE.first_closure(torch.tensor(actions, dtype=torch.float32)) == ONE.first_closure(actions) == 3


def test_bad_chunk_shapes():
    with pytest.raises(ValueError, match=r"\(T, A\)"):
        ONE.first_closure(np.zeros(5))
    with pytest.raises(ValueError, match="gripper dimensions"):
        GripperTrigger((6,), 50.0).first_closure(np.zeros((5, 3)))


def test_piper_preset_resolves_by_name():
    trigger = GripperTrigger.from_preset("piper", PIPER_NAMES)
    assert trigger.gripper_indices == (6,)
    assert trigger.gripper_names == ("gripper.pos",)
    assert trigger.closed_below and trigger.close_threshold == 50.0
    reordered = ["gripper.pos", *PIPER_NAMES[:6]]
    assert GripperTrigger.from_preset("piper", reordered).gripper_indices == (0,)


def test_aloha_sim_preset_matches_the_sim_schema():
    trigger = GripperTrigger.from_preset("aloha_sim", JOINT_NAMES)
    assert trigger.gripper_indices == (6, 13)
    assert trigger.gripper_names == ("left_gripper.pos", "right_gripper.pos")
    actions = np.ones((6, 14))
    actions[3:, 13] = 0.0  # right gripper closes at frame 3 (normalised opening, 0 = closed)
    assert trigger.first_closure(actions) == 3


def test_piper_dual_preset_uses_indices_and_checks_width():
    trigger = GripperTrigger.from_preset("piper_dual", [f"a{i}" for i in range(14)])
    assert trigger.gripper_indices == (6, 13)
    with pytest.raises(ValueError, match="expects 14 action values"):
        GripperTrigger.from_preset("piper_dual", PIPER_NAMES)


def test_gripper_name_not_in_action_names():
    with pytest.raises(ValueError, match=r"'gripper.pos' is not among the action names \['a', 'b'\]"):
        GripperTrigger.from_preset("piper", ["a", "b"])


def test_unknown_preset():
    with pytest.raises(ValueError, match="Unknown trigger preset 'ur5'"):
        GripperTrigger.from_preset("ur5")
    with pytest.raises(ValueError, match="Unknown trigger preset 'ur5'"):
        TriggerConfig(preset="ur5")


def test_custom_needs_grippers_and_threshold():
    with pytest.raises(ValueError, match="needs `grippers`"):
        GripperTrigger.from_preset("custom", PIPER_NAMES)
    trigger = TriggerConfig(
        preset="custom", grippers=["joint6.pos", "2"], close_threshold=0.3, closed_below=False
    ).build(PIPER_NAMES)
    assert trigger.gripper_indices == (5, 2)
    assert not trigger.closed_below and trigger.hysteresis == TRIGGER_PRESETS["custom"].hysteresis


def test_invalid_fields_name_the_value():
    with pytest.raises(ValueError, match="hysteresis"):
        GripperTrigger((0,), 50.0, True, -1.0)
    with pytest.raises(ValueError, match="duplicates"):
        GripperTrigger((1, 1), 50.0)
    with pytest.raises(ValueError, match="out of range"):
        GripperTrigger.from_preset("custom", PIPER_NAMES, grippers=(9,), close_threshold=1.0)


def test_dict_round_trip():
    trigger = GripperTrigger.from_preset("piper", PIPER_NAMES, hysteresis=5.0)
    assert GripperTrigger.from_dict(trigger.to_dict()) == trigger


def test_presets_without_action_names_use_the_standard_layout():
    assert GripperTrigger.from_preset("piper").gripper_indices == (6,)
    aloha = GripperTrigger.from_preset("aloha_sim")
    assert aloha.gripper_indices == (6, 13) and aloha.gripper_names is None
    with pytest.raises(ValueError, match="no action names are known"):
        GripperTrigger.from_preset("custom", grippers=("gripper.pos",), close_threshold=1.0)


def test_enters_closed_is_one_step_without_hysteresis():
    before, now = np.array([100.0, 0.0, 7.0]), np.array([49.0, 0.0, 7.0])
    assert ONE.enters_closed(before, now).tolist() == [True]
    assert ONE.enters_closed(now, now).tolist() == [False]  # staying closed is no new closure
    assert ONE.enters_closed(np.array([55.0]), np.array([45.0])).tolist() == [True]  # from the band too
    assert ONE.enters_closed(np.array([50.0]), np.array([49.9])).tolist() == [True]  # 50 is not closed
    two = GripperTrigger((0, 1), 50.0, True, 10.0)
    crossing = two.enters_closed(torch.tensor([100.0, 100.0]), torch.tensor([100.0, 10.0]))
    assert crossing.tolist() == [False, True]


def test_open_level_is_past_the_threshold_in_the_opening_direction():
    assert ONE.open_level == 60.0
    upwards = GripperTrigger((0,), close_threshold=0.8, closed_below=False, hysteresis=0.1)
    assert upwards.open_level == pytest.approx(0.7)
    assert upwards.is_open(np.array([0.65, 0.75, 0.9])).tolist() == [True, False, False]
