"""AgileX Piper and dual Piper, in the action names lerobot-robot-wego-piper gives (robot type ``piper_follower``).

``piper_follower`` (lerobot_robot_piper/piper_follower.py): actions and joint observations
``joint1.pos ... joint6.pos`` scaled to -100..100 of each joint's range and ``gripper.pos`` 0..100 of the
0..68 mm stroke, 0 = closed. The dual-arm layout (two followers, ALOHA / Cobot Magic style, 14 values)
prefixes each arm's names with ``left_`` / ``right_``, as lerobot's bimanual robots do.
"""

import functools
import logging

from lerobot_contactguard.robots.presets import RobotPreset, TriggerPreset

logger = logging.getLogger(__name__)

PIPER_JOINTS = tuple(f"joint{i}.pos" for i in range(1, 7))
PIPER_GRIPPER = "gripper.pos"
PIPER_GRIPPER_OPEN = 100.0
"""``gripper.pos`` of a fully open Piper gripper (68 mm)."""

PIPER_CLOSE_THRESHOLD = 50.0
"""``gripper.pos`` below which a Piper gripper counts as closed (34 mm, half the stroke)."""

PIPER_HYSTERESIS = 10.0
"""Opening margin: a closure counts once ``gripper.pos`` was above 60 (41 mm)."""

PIPER = RobotPreset(
    "piper",
    "piper_follower",
    (*PIPER_JOINTS, PIPER_GRIPPER),
    (PIPER_GRIPPER,),
    PIPER_GRIPPER_OPEN,
    "piper",
    30.0,
)
PIPER_DUAL = RobotPreset(
    "piper_dual",
    "",
    tuple(f"{arm}_{name}" for arm in ("left", "right") for name in (*PIPER_JOINTS, PIPER_GRIPPER)),
    (f"left_{PIPER_GRIPPER}", f"right_{PIPER_GRIPPER}"),
    PIPER_GRIPPER_OPEN,
    "piper_dual",
    30.0,
)

PIPER_TRIGGER = TriggerPreset(
    "piper",
    (PIPER_GRIPPER,),
    PIPER_CLOSE_THRESHOLD,
    True,
    PIPER_HYSTERESIS,
    None,
    "AgileX Piper single arm, gripper.pos 0..100, 0=closed",
    PIPER.gripper_indices,
)
PIPER_DUAL_TRIGGER = TriggerPreset(
    "piper_dual",
    PIPER_DUAL.gripper_indices,  # by index: dual-arm recordings name their 14 values in many ways
    PIPER_CLOSE_THRESHOLD,
    True,
    PIPER_HYSTERESIS,
    len(PIPER_DUAL.action_names),
    "dual Piper / Cobot Magic, 14-d, grippers at dims 6 and 13",
)

PRESETS = (PIPER, PIPER_DUAL, PIPER_TRIGGER, PIPER_DUAL_TRIGGER)


def disconnect_piper_cameras_too() -> bool:
    """Make ``PiperFollower.disconnect`` also disconnect the robot's cameras; True once it does.

    lerobot-robot-wego-piper 0.3.1's ``disconnect`` shuts its camera thread pool down and disconnects the arm,
    but never the cameras. Their read threads (lerobot's cameras run one daemon thread each, which decodes
    frames in OpenCV with the GIL released) are then still running when ``lerobot-rollout`` exits; a thread
    caught inside ``cv2.imdecode`` by the interpreter's shutdown is killed in a C++ destructor and aborts the
    process ("terminate called without an active exception", SIGABRT) after the rollout has finished. The
    cameras are disconnected after the arm, each one on its own, so one failing camera does not keep the
    others running. Does nothing where the plugin is not installed; applying it twice is harmless.
    """
    try:
        from lerobot_robot_piper.piper_follower import PiperFollower
    except ImportError:
        return False
    original = PiperFollower.disconnect
    if getattr(original, "disconnects_cameras", False):
        return True

    @functools.wraps(original)
    def disconnect(self, *args, **kwargs):
        try:
            return original(self, *args, **kwargs)
        finally:
            for name, camera in getattr(self, "cameras", {}).items():
                if camera.is_connected or getattr(camera, "thread", None) is not None:
                    try:
                        camera.disconnect()
                    except Exception as err:  # the next camera still gets disconnected
                        logger.warning(
                            "Piper camera %r did not disconnect: %s: %s", name, type(err).__name__, err
                        )

    disconnect.disconnects_cameras = True
    PiperFollower.disconnect = disconnect
    return True
