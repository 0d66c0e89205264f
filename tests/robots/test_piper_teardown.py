"""Issue 13, case 16: ``lerobot-rollout`` with the Piper plugin aborted after the rollout about one run in two
("terminate called without an active exception", SIGABRT). The thread behind it: the plugin's
``PiperFollower.disconnect`` never disconnects its cameras, so lerobot's camera read thread is still decoding
frames in OpenCV when the interpreter shuts down. Importing the plugin entry module makes it disconnect them."""

import importlib

import pytest

piper_follower = pytest.importorskip("lerobot_robot_piper.piper_follower")


class FakeBus:
    def __init__(self):
        self.disconnected = False

    def disconnect(self, disable_torque=False):
        self.disconnected = True


class FakeCamera:
    """A lerobot camera with a live read thread until ``disconnect``."""

    def __init__(self, fails=False):
        self.is_connected, self.thread, self.fails = True, object(), fails

    def disconnect(self):
        if self.fails:
            raise RuntimeError("USB gone")
        self.is_connected, self.thread = False, None


def test_disconnecting_the_piper_disconnects_every_camera(caplog):
    importlib.import_module("lerobot_policy_contactguard")  # what lerobot's plugin discovery imports
    robot = piper_follower.PiperFollower.__new__(piper_follower.PiperFollower)  # no CAN bus here
    robot.bus, robot._camera_executor = FakeBus(), None
    robot.cameras = {"top": FakeCamera(), "wrist": FakeCamera(fails=True), "side": FakeCamera()}
    robot.disconnect()
    assert robot.bus.disconnected
    assert not robot.cameras["top"].is_connected and robot.cameras["top"].thread is None
    assert not robot.cameras["side"].is_connected  # disconnected although the wrist camera failed
    assert "Piper camera 'wrist' did not disconnect: RuntimeError: USB gone" in caplog.text
    from lerobot_contactguard.robots.piper import disconnect_piper_cameras_too

    assert disconnect_piper_cameras_too()  # a second call keeps the one wrapper
    assert not hasattr(piper_follower.PiperFollower.disconnect.__wrapped__, "disconnects_cameras")
