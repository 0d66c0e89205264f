"""Piper presets against the real lerobot-robot-wego-piper plugin and the trigger presets."""

import numpy as np
import pytest
from lerobot_robot_piper import PiperFollower, PiperFollowerConfig

from lerobot_contactguard.robots import ROBOT_PRESETS
from lerobot_contactguard.robots.piper import PIPER, PIPER_DUAL
from lerobot_contactguard.robots.trigger import GripperTrigger


class StandInInterface:
    """piper_sdk.C_PiperInterface_V2 without a CAN bus: PiperFollower only builds it here."""

    def __init__(self, can_name: str = "can0", *args, **kwargs):
        self.can_name = can_name


@pytest.fixture
def follower(monkeypatch):
    monkeypatch.setattr("lerobot_robot_piper.motors.piper_motors_bus.C_PiperInterface_V2", StandInInterface)
    return PiperFollower(PiperFollowerConfig(port="can0"))


def test_piper_preset_names_the_plugins_actions(follower):
    assert tuple(follower.action_features) == PIPER.action_names
    assert PIPER.robot_type == follower.name == "piper_follower"
    assert ROBOT_PRESETS["piper"] is PIPER


def test_hold_keeps_the_joints_and_opens_the_gripper(follower):
    current = {name: float(i) for i, name in enumerate(follower.action_features)} | {"gripper.pos": 3.0}
    hold = PIPER.hold_action(current)
    assert list(hold) == list(follower.action_features)
    assert hold["gripper.pos"] == 100.0 and all(hold[f"joint{i}.pos"] == i - 1 for i in range(1, 7))
    assert np.array_equal(PIPER.hold_vector(np.array([*range(6), 3.0])), [*range(6), 100.0])
    with pytest.raises(KeyError, match=r"joint3\.pos"):
        PIPER.hold_action({k: v for k, v in current.items() if k != "joint3.pos"})


def test_dual_layout_matches_the_dual_trigger_and_names_differences():
    trigger = GripperTrigger.from_preset("piper_dual", list(PIPER_DUAL.action_names))
    assert trigger.gripper_indices == PIPER_DUAL.gripper_indices == (6, 13)
    assert (
        GripperTrigger.from_preset("piper", list(PIPER.action_names)).gripper_indices == PIPER.gripper_indices
    )
    held = PIPER_DUAL.hold_vector(np.zeros(14))
    assert held[6] == held[13] == 100.0 and np.count_nonzero(held) == 2
    with pytest.raises(ValueError, match=r"The policy has 13 action values .*, the 'piper_dual' preset 14"):
        PIPER_DUAL.check_action_names(list(PIPER_DUAL.action_names[:-1]), "The policy")
    with pytest.raises(ValueError, match="other order"):
        PIPER.check_action_names(list(reversed(PIPER.action_names)), "The policy")
