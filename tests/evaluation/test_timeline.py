"""Timeline pictures from decision logs: the records GuardedPolicy and the closed loop write, an older log
without episode records, lerobot-eval's outcomes, and the contactguard-timeline command."""

import json
import os
import subprocess
import sys

import pytest
from helpers.cli import command_error

from lerobot_contactguard.evaluation.timeline import apply_eval_info, plot_timeline, read_timelines
from lerobot_contactguard.guard import DecisionLog
from lerobot_contactguard.robots.trigger import GripperTrigger

TRIGGER = GripperTrigger.from_preset("aloha_sim")


def decision(tick, p_fail, verdict, offset=5, **extra):
    reason = f"P(fail)={p_fail} vs tau=0.5"
    return {"tick": tick, "closure_offset": offset, "p_fail": p_fail, "tau": 0.5, "verdict": verdict,
            "latency_ms": 3.0, "reason": reason, "padded": False, "fail_safe": False, "outcome": "hold", **extra}  # fmt: skip


def write_log(path):
    """Two episodes as GuardedPolicy logs them: a veto then a pass and a closure; then no decision at all."""
    log = DecisionLog(path, TRIGGER, k_pre=15, episode_context={"abort_mode": "hold"})
    for tick in range(40):
        if tick == 10:
            log.write(decision(tick, 0.8, "abort"))
        if tick == 20:
            log.write(decision(tick, 0.2, "pass"))
        gripper = 1.0 if tick < 25 else 0.0
        log.tick([1.0, gripper], closed=tick == 25)
    log.end_episode()
    for _ in range(12):
        log.tick([1.0, 1.0], closed=False)
    log.close()


def test_episodes_are_read_back_with_their_gripper_trace(tmp_path):
    write_log(tmp_path / "log.jsonl")
    first, second = read_timelines(tmp_path / "log.jsonl")
    assert (first.episode, first.abort_mode, first.ticks, first.closures) == (0, "hold", 40, [25])
    assert [d["verdict"] for d in first.decisions] == ["abort", "pass"] and first.aborts == 1
    assert first.gripper[1][24:26] == [1.0, 0.0] and first.close_threshold == TRIGGER.close_threshold
    assert (second.episode, second.ticks, second.decisions) == (1, 12, [])
    apply_eval_info([first, second], {"per_task": [{"metrics": {"successes": [True, False]}}]})
    assert (first.success, second.success) == (True, False)
    assert plot_timeline(first, tmp_path / "a.png").read_bytes()[:4] == b"\x89PNG"
    assert plot_timeline(second, tmp_path / "b.png").read_bytes()[:4] == b"\x89PNG"


def test_an_older_log_without_episode_records_splits_where_the_tick_goes_back(tmp_path):
    lines = [decision(12, 0.7, "abort"), decision(30, 0.1, "pass"), decision(8, 0.9, "abort")]
    (tmp_path / "old.jsonl").write_text(
        "".join(json.dumps({"record": "decision", **r}) + "\n" for r in lines)
    )
    timelines = read_timelines(tmp_path / "old.jsonl")
    assert [(t.episode, len(t.decisions), t.gripper) for t in timelines] == [(0, 2, []), (1, 1, [])]
    assert plot_timeline(timelines[0], tmp_path / "old.png").read_bytes()[:4] == b"\x89PNG"
    (tmp_path / "bad.jsonl").write_text("{not json\n")
    with pytest.raises(ValueError, match=r"bad\.jsonl:1"):
        read_timelines(tmp_path / "bad.jsonl")


def test_the_command_draws_every_episode_of_a_log(tmp_path):
    write_log(tmp_path / "log.jsonl")
    info = tmp_path / "eval_info.json"
    info.write_text(json.dumps({"per_task": [{"metrics": {"successes": [False, True]}}]}))
    module = "lerobot_contactguard.scripts.contactguard_timeline"
    argv = [
        sys.executable,
        "-m",
        module,
        f"--log={tmp_path / 'log.jsonl'}",
        f"--output_dir={tmp_path / 'pics'}",
    ]
    proc = subprocess.run(
        [*argv, f"--eval_info={info}"], capture_output=True, text=True, timeout=120, env=os.environ
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    names = sorted(p.name for p in (tmp_path / "pics").iterdir())
    assert names == ["timeline_0.png", "timeline_1.png"]
    assert proc.stdout.split() == [str(tmp_path / "pics" / n) for n in names]
    proc = subprocess.run(
        [*argv, "--episodes=[7]"], capture_output=True, text=True, timeout=120, env=os.environ
    )
    assert "episodes [7] are not in" in command_error(proc, "contactguard-timeline")
