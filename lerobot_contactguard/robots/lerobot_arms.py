"""LeRobot's own low-cost arms: SO-100, SO-101 and Koch followers (one layout, so one file).

Read from lerobot 0.6.1 (``lerobot/robots/so_follower/so_follower.py``, whose ``SO100Follower`` and
``SO101Follower`` are both ``SOFollower``, and ``lerobot/robots/koch_follower/koch_follower.py``): six motors
``shoulder_pan, shoulder_lift, elbow_flex, wrist_flex, wrist_roll, gripper``, actions and observations
``<motor>.pos``. The body joints are in degrees or -100..100 (``use_degrees``); the gripper is always
``MotorNormMode.RANGE_0_100``: ``gripper.pos`` 0..100 of the gripper's calibrated range (``drive_mode=0``,
0 = ``range_min``). lerobot's convention for these grippers is 0 = closed, 100 = open (a gripper mounted
mirrored reads the other way round: ``--trigger.closed_below=false``).
"""

from lerobot_contactguard.robots.presets import RobotPreset, TriggerPreset

MOTORS = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper")
ACTION_NAMES = tuple(f"{motor}.pos" for motor in MOTORS)
"""The six action names of ``so100_follower``, ``so101_follower`` and ``koch_follower``, in lerobot's order."""

GRIPPER = "gripper.pos"

GRIPPER_CLOSE_THRESHOLD = 15.0
"""``gripper.pos`` below which the gripper counts as closed. On a real SO-101 recording (30 fps) the open
command is ~30-40, a closed command ~1 while the fingers rest on an object (measured ~10) and ~2 when closing
empty: 15 lies below every open command and above every closed one, also a closed command that followed the
object's measured width (~10). The Piper's threshold (50) would take this open gripper for closed."""

GRIPPER_OPEN = 100.0
"""``gripper.pos`` of the hold action: 100, the open end of the calibrated range (``range_max``), as lerobot's
0 = closed convention has it; wider than a teleoperated open command (~30-50), so a held gripper is clear of the
object it did not close on."""

FPS = 30.0
"""The control rate of lerobot-record on these arms (its default ``--dataset.fps``)."""

GRIPPER_HYSTERESIS = 10.0
"""Opening margin: a closure counts once ``gripper.pos`` was above 25, five below the lowest open command
seen (~30), so an open gripper's jitter of a few units neither closes nor re-arms, a release re-arms, and
a squeeze on the held object (command moving between ~1 and ~20) fires once."""


def _arm_trigger(name: str, description: str) -> TriggerPreset:
    """The trigger preset of one of these arms (same motors, same gripper normalisation)."""
    return TriggerPreset(
        name,
        (GRIPPER,),
        GRIPPER_CLOSE_THRESHOLD,
        True,
        GRIPPER_HYSTERESIS,
        None,
        description,
        (ACTION_NAMES.index(GRIPPER),),
    )


SO100_TRIGGER = _arm_trigger("so100", "SO-100 follower (so100_follower), gripper.pos 0..100, 0=closed")
"""SO-100 (``so100_follower``): the SO-101's motors (Feetech STS3215) and the same ``SOFollower`` class in
lerobot 0.6.1, so the SO-101's measured numbers: closed below 15, armed above 25."""

SO101_TRIGGER = _arm_trigger("so101", "SO-101 follower (so101_follower), gripper.pos 0..100, 0=closed")
"""SO-101 (``so101_follower``): closed below 15, armed above 25; the numbers of a real SO-101 recording (see
``GRIPPER_CLOSE_THRESHOLD``)."""

KOCH_TRIGGER = _arm_trigger("koch", "Koch v1.x follower (koch_follower), gripper.pos 0..100, 0=closed")
"""Koch (``koch_follower``, Dynamixel XL330 gripper in current-limited position mode): the same
``gripper.pos`` normalisation; the Koch leader's trigger rests at ``gripper_open_pos=50``
(``lerobot/teleoperators/koch_leader/config_koch_leader.py``), so the open command is ~50 and a grasp
squeezes it towards 0 (lerobot's 0 = closed). Closed below 15, armed above 25, as the SO arms; not yet
checked on a Koch recording here."""


def _arm(name: str, robot_type: str) -> RobotPreset:
    """The robot preset (hold action, action names) of one of these arms; its trigger preset has its name."""
    return RobotPreset(name, robot_type, ACTION_NAMES, (GRIPPER,), GRIPPER_OPEN, name, FPS)


SO100 = _arm("so100", "so100_follower")
SO101 = _arm("so101", "so101_follower")
KOCH = _arm("koch", "koch_follower")

PRESETS = (SO100_TRIGGER, SO101_TRIGGER, KOCH_TRIGGER, SO100, SO101, KOCH)
