"""SO-100, SO-101 and Koch trigger presets against lerobot's own robot classes and realistic gripper traces."""

import draccus
import numpy as np
import pytest
from lerobot.motors import MotorNormMode
from lerobot.robots import RobotConfig
from lerobot.robots.koch_follower import KochFollower, KochFollowerConfig
from lerobot.robots.so_follower import SO100Follower, SO100FollowerConfig, SO101Follower, SO101FollowerConfig

from lerobot_contactguard.robots import ROBOT_PRESETS, TRIGGER_PRESETS
from lerobot_contactguard.robots.lerobot_arms import ACTION_NAMES, KOCH_TRIGGER, SO100_TRIGGER, SO101_TRIGGER
from lerobot_contactguard.robots.trigger import GripperTrigger, TriggerConfig

ARMS = {
    "so100": (SO100Follower, SO100FollowerConfig, "so_follower.FeetechMotorsBus"),
    "so101": (SO101Follower, SO101FollowerConfig, "so_follower.FeetechMotorsBus"),
    "koch": (KochFollower, KochFollowerConfig, "koch_follower.DynamixelMotorsBus"),
}
OPEN = {"so100": 35.0, "so101": 35.0, "koch": 50.0}  # open command: SO-101 recording ~30-40, Koch leader 50


class StandInBus:
    """The servo bus without its SDK (feetech / dynamixel): the follower only keeps its motor table here."""

    def __init__(self, port: str, motors: dict, calibration=None):
        self.port, self.motors = port, motors


@pytest.fixture(params=sorted(ARMS))
def arm(request, monkeypatch, tmp_path):
    """(preset name, lerobot follower built with a stand-in bus, calibration folder in tmp_path)."""
    robot_class, config_class, bus = ARMS[request.param]
    monkeypatch.setattr(f"{robot_class.__module__.rsplit('.', 1)[0]}.{bus}", StandInBus)
    return request.param, robot_class(config_class(port="/dev/null", calibration_dir=tmp_path))


def grasp_trace(open_value: float, seed: int = 0) -> np.ndarray:
    """(T, 6) commands at 30 fps: open with jitter, a 6-frame close to ~1 on an object, a hold, a release."""
    rng = np.random.default_rng(seed)
    gripper = np.concatenate(
        [
            open_value + rng.uniform(-3, 3, 30),  # open, jittering a few units
            np.linspace(open_value, 1.0, 7)[1:],  # closing over 0.2 s
            1.0 + rng.uniform(-0.3, 0.3, 30),  # fingers resting on the object (measured ~10)
            np.linspace(1.0, open_value, 7)[1:],  # release
            open_value + rng.uniform(-3, 3, 20),
        ]
    )
    actions = np.tile(np.linspace(-20, 20, 6), (len(gripper), 1))
    actions[:, ACTION_NAMES.index("gripper.pos")] = gripper
    return actions


def test_presets_read_the_gripper_of_lerobots_followers(arm):
    name, follower = arm
    assert tuple(follower.action_features) == ACTION_NAMES
    assert follower.bus.motors["gripper"].norm_mode is MotorNormMode.RANGE_0_100  # 0..100 of the range
    trigger = GripperTrigger.from_preset(name, list(follower.action_features))
    assert trigger.gripper_names == ("gripper.pos",) and trigger.gripper_indices == (5,)
    assert (trigger.close_threshold, trigger.hysteresis, trigger.closed_below) == (15.0, 10.0, True)
    assert GripperTrigger.from_preset(name).gripper_indices == (5,)  # no names: lerobot's motor order


def test_robot_presets_name_the_followers_actions_and_type(arm):
    name, follower = arm
    preset = ROBOT_PRESETS[name]
    assert preset.robot_type == f"{name}_follower"  # --robot.type, lerobot's registered name
    assert RobotConfig.get_choice_class(preset.robot_type) is ARMS[name][1]
    assert preset.action_names == tuple(follower.action_features) and preset.trigger_preset == name
    current = {n: float(i) for i, n in enumerate(follower.action_features)} | {"gripper.pos": 1.0}
    hold = preset.hold_action(current)
    assert hold["gripper.pos"] == 100.0  # the open end of the calibrated range
    assert [hold[n] for n in ACTION_NAMES[:5]] == [0.0, 1.0, 2.0, 3.0, 4.0]
    trigger = GripperTrigger.from_preset(name, ACTION_NAMES)
    assert hold["gripper.pos"] > trigger.open_level  # a hold re-arms the trigger


@pytest.mark.parametrize("name", sorted(OPEN))
def test_cli_factory_finds_each_preset(name):
    assert {SO100_TRIGGER, SO101_TRIGGER, KOCH_TRIGGER} <= set(TRIGGER_PRESETS.values())
    config = draccus.parse(TriggerConfig, args=[f"--preset={name}"])
    names = ["elbow_flex.pos", "gripper.pos", "shoulder_lift.pos"]  # another order: resolved by name
    trigger = config.build(names)
    assert trigger.preset == name and trigger.gripper_indices == (1,)
    tighter = draccus.parse(TriggerConfig, args=[f"--preset={name}", "--close_threshold=5"]).build(names)
    assert tighter.close_threshold == 5.0 and tighter.hysteresis == 10.0


@pytest.mark.parametrize("name", sorted(OPEN))
def test_a_grasp_on_an_object_closes_once(name):
    trigger = GripperTrigger.from_preset(name, ACTION_NAMES)
    actions = grasp_trace(OPEN[name])
    gripper = actions[:, 5]
    first_closed = int(np.flatnonzero(gripper < 15.0)[0])
    assert 30 < first_closed < 36  # during the 6-frame close
    assert trigger.closures(actions) == [first_closed]
    assert [e.armed for e in trigger.scan(actions)] == [True]


@pytest.mark.parametrize("name", sorted(OPEN))
def test_an_open_grippers_jitter_is_no_closure(name):
    trigger = GripperTrigger.from_preset(name, ACTION_NAMES)
    jitter = grasp_trace(OPEN[name], seed=1)[:30]
    assert trigger.scan(jitter) == []
    squeeze = grasp_trace(OPEN[name])
    squeeze[45:50, 5] = 20.0  # a loosened grip on the object (below the re-arm level 25) is the same grasp
    assert len(trigger.closures(squeeze)) == 1


def test_regrasp_after_a_release_counts_again():
    trigger = GripperTrigger.from_preset("so101", ACTION_NAMES)
    twice = np.concatenate([grasp_trace(35.0), grasp_trace(35.0, seed=2)])
    assert len(trigger.closures(twice)) == 2


def test_the_piper_threshold_misses_so101_grasps():
    """Piper's 50 lies above the SO-101's open command: the gripper looks closed from the first frame."""
    piper = GripperTrigger.from_preset(
        "custom", ACTION_NAMES, grippers=("gripper.pos",), close_threshold=50.0
    )
    assert piper.closures(grasp_trace(35.0)) == []


def test_a_bad_preset_name_lists_the_known_ones():
    with pytest.raises(ValueError, match="Unknown trigger preset 'so-101'") as err:
        TriggerConfig(preset="so-101")
    for known in ("koch", "so100", "so101", "piper", "aloha_sim"):
        assert repr(known) in str(err.value)
    with pytest.raises(ValueError, match=r"choose one of \[.*'so101'"):
        GripperTrigger.from_preset("SO101", ACTION_NAMES)
