"""The real lerobot-robot-wego-piper plugin (robot type ``piper_follower``) driven by ``lerobot-rollout`` with a
composed guarded ACT. There is no CAN device: ``piper_sdk`` is replaced, for the subprocess only, by a stand-in
of its ``C_PiperInterface_V2`` that keeps the commanded pose as the measured one and logs every command. The
camera is lerobot's ZMQ camera, fed by a publisher in this test (lerobot's JSON + base64-JPEG protocol)."""

import base64
import json
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest
from guarded.builders import (
    GUARD_TIMING,
    PIPER_NAMES,
    TOP,
    piper_trigger,
    save_base_policy,
    tiny_act,
)
from helpers.tiny_guard import tiny_guard, tiny_world_model

from lerobot_contactguard.guarded.modeling_contactguard_guarded import compose_guarded

zmq = pytest.importorskip("zmq")

FAKE_PIPER_SDK = '''
"""Stand-in for piper_sdk's C_PiperInterface_V2 (no CAN bus): measured pose = last command; calls logged."""
import json
import os
from types import SimpleNamespace as NS

_LOG = os.environ["FAKE_PIPER_LOG"]


def _log(call, *args):
    with open(_LOG, "a") as f:
        f.write(json.dumps({"call": call, "args": list(args)}) + "\\n")


class C_PiperInterface_V2:
    def __init__(self, can_name="can0", *args, **kwargs):
        self._can, self._connected = can_name, False
        self._joints, self._gripper = [0] * 6, 0
        _log("__init__", can_name)

    def GetCanName(self):
        return self._can

    def ConnectPort(self, *args, **kwargs):
        self._connected = True

    def get_connect_status(self):
        return self._connected

    def DisconnectPort(self):
        self._connected = False

    def EnablePiper(self):
        return True

    def DisablePiper(self):
        _log("DisablePiper")

    def GetArmEnableStatus(self):
        return [True] * 6

    def MasterSlaveConfig(self, *args):
        _log("MasterSlaveConfig", *args)

    def ModeCtrl(self, *args):
        pass

    def JointCtrl(self, *joints):
        self._joints = [int(j) for j in joints]
        _log("JointCtrl", *self._joints)

    def GripperCtrl(self, angle, effort, code, set_zero):
        self._gripper = int(angle)
        _log("GripperCtrl", int(angle), effort, code, set_zero)

    def GetArmStatus(self):
        return NS(arm_status=NS(motion_status=0, ctrl_mode=1))

    def _joint_ns(self):
        return NS(**{f"joint_{i + 1}": v for i, v in enumerate(self._joints)})

    def GetArmJointMsgs(self):
        return NS(joint_state=self._joint_ns())

    def GetArmJointCtrl(self):
        return NS(joint_ctrl=self._joint_ns())

    def GetArmGripperMsgs(self):
        return NS(gripper_state=NS(grippers_angle=self._gripper))

    def GetArmGripperCtrl(self):
        return NS(gripper_ctrl=NS(grippers_angle=self._gripper))
'''


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FramePublisher(threading.Thread):
    """Publishes random 40x32 JPEG frames at ~30 Hz, as lerobot's ZMQ image server does."""

    def __init__(self, port: int):
        super().__init__(daemon=True)
        self.port, self.stop = port, threading.Event()

    def run(self) -> None:
        sock = zmq.Context.instance().socket(zmq.PUB)
        sock.bind(f"tcp://127.0.0.1:{self.port}")
        rng = np.random.default_rng(0)
        while not self.stop.is_set():
            _, jpeg = cv2.imencode(".jpg", rng.integers(0, 256, (32, 40, 3), dtype=np.uint8))
            images = {"top": base64.b64encode(jpeg.tobytes()).decode()}
            sock.send_string(json.dumps({"timestamps": {"top": 0.0}, "images": images}))
            self.stop.wait(1 / 30)
        sock.close()


@pytest.mark.slow
def test_lerobot_rollout_on_the_piper_sends_the_hold_when_the_guard_vetoes(
    tmp_path, piper_dataset, one_torch_thread
):
    base = save_base_policy(tiny_act(piper_dataset), tmp_path / "base")
    world_model = tiny_world_model(cameras=[TOP], action_names=PIPER_NAMES, stats=piper_dataset.meta.stats)
    guard = tiny_guard(world_model, "fail", piper_trigger(), **GUARD_TIMING)
    composed = tmp_path / "guarded"
    compose_guarded(
        base, guard.save_pretrained(tmp_path / "guard"), composed, abort="hold", hold_steps=3,
        robot_preset="piper", action_feature_names=PIPER_NAMES,
    )  # fmt: skip
    sdk = tmp_path / "fake_sdk" / "piper_sdk"
    sdk.mkdir(parents=True)
    (sdk / "__init__.py").write_text(FAKE_PIPER_SDK)
    sdk_log, decisions = tmp_path / "piper_calls.jsonl", tmp_path / "decisions.jsonl"
    port = free_port()
    publisher = FramePublisher(port)
    publisher.start()
    zmq_camera = {"type": "zmq", "server_address": "127.0.0.1", "port": port, "camera_name": "top"}
    cameras = {"top": zmq_camera | {"width": 40, "height": 32, "fps": 30}}
    env = os.environ | {
        "PYTHONPATH": os.pathsep.join([str(sdk.parent), os.environ.get("PYTHONPATH", "")]),
        "FAKE_PIPER_LOG": str(sdk_log),
        "HF_HUB_OFFLINE": "1",
        "OMP_NUM_THREADS": "1",
    }
    try:
        done = subprocess.run(
            [str(Path(sys.executable).parent / "lerobot-rollout"), "--robot.type=piper_follower",
             "--robot.port=can0", f"--robot.cameras={json.dumps(cameras)}", f"--policy.path={composed}",
             f"--policy.decision_log={decisions}", "--policy.device=cpu", "--fps=30", "--duration=6",
             "--return_to_initial_position=false", "--play_sounds=false"],
            capture_output=True, text=True, env=env, timeout=300, check=False,
        )  # fmt: skip
    finally:
        publisher.stop.set()
    # A clean exit: the Piper plugin's disconnect left the ZMQ camera's read thread running, which aborted the
    # process at interpreter exit about one run in two (issue 13, case 16; see test_piper_teardown.py).
    assert done.returncode == 0, done.stderr[-4000:]
    assert "Rollout finished" in done.stderr
    calls = [json.loads(line) for line in sdk_log.read_text().splitlines()]
    assert calls[0] == {"call": "__init__", "args": ["can0"]}  # the real plugin built the SDK interface
    grippers = [c["args"][0] for c in calls if c["call"] == "GripperCtrl"]
    records = [json.loads(line) for line in decisions.read_text().splitlines()]
    vetoes = [r for r in records if r["record"] == "decision" and r["verdict"] == "abort"]
    assert vetoes and {r["outcome"] for r in vetoes} == {"hold"}
    # the hold reached send_action: the pose of the tick before, gripper.pos 100 = 68 mm (0.001 mm units)
    sent = [(tuple(j["args"]), g["args"][0]) for j, g in zip(calls[1::2], calls[2::2], strict=False)
            if j["call"] == "JointCtrl" and g["call"] == "GripperCtrl"]  # fmt: skip
    holds = [t for t in range(1, len(sent)) if sent[t][0] == sent[t - 1][0] and sent[t][1] == 68000]
    assert len(holds) >= len(vetoes)
    # never a closure: once opened past the trigger's open level, the gripper is never commanded closed
    opened = [i for i, g in enumerate(grippers) if g > 0.6 * 68000]
    assert opened and all(g >= 0.5 * 68000 for g in grippers[opened[0] :])
    assert "ContactGuard summary:" in done.stderr
