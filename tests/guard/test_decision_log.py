"""DecisionLog: decision, episode and summary records in JSON lines, the running summary, a run without a
decision, and a disk that fails under it."""

import json
import logging

from lerobot_contactguard.guard import Decision, DecisionLog
from lerobot_contactguard.robots.trigger import GripperTrigger

TRIGGER = GripperTrigger.from_preset("aloha_sim")


def record(tick: int, verdict: str, latency_ms: float, fail_safe: bool = False) -> dict:
    """A Decision's record as a runner writes it, with its context."""
    decision = Decision(tick, 4, 0.9, 0.5, verdict, latency_ms, "why", fail_safe=fail_safe)
    return decision.to_dict() | {"outcome": "hold", "source": "plan"}


def lines(log: DecisionLog) -> list[dict]:
    return [json.loads(line) for line in log.path.read_text().splitlines()]


def test_records_per_decision_and_episode_then_one_summary(tmp_path):
    log = DecisionLog(
        tmp_path / "run" / "log.jsonl", TRIGGER, k_pre=15, episode_context={"abort_mode": "hold"}
    )
    log.write(record(3, "abort", 2.0))
    for tick in range(5):
        log.tick([1.0, 1.0 if tick < 3 else 0.0], closed=tick == 3)
    log.end_episode(success=False)
    log.write(record(1, "pass", 6.0, fail_safe=True))
    log.tick([1.0, 1.0], closed=False)
    log.close()
    log.close()  # idempotent
    decision, episode, second, second_episode, summary = lines(log)
    assert decision["record"] == "decision" and (decision["episode"], decision["tick"]) == (0, 3)
    assert decision["abort_mode"] == "hold" and decision["outcome"] == "hold"
    assert (episode["record"], episode["episode"], episode["ticks"], episode["closures"]) == (
        "episode",
        0,
        5,
        [3],
    )
    assert episode["gripper"] == [[1.0] * 5, [1.0, 1.0, 1.0, 0.0, 0.0]] and episode["success"] is False
    assert episode["close_threshold"] == TRIGGER.close_threshold and episode["closed_below"] is True
    assert second["episode"] == 1 and second_episode["ticks"] == 1
    assert summary == {
        "record": "summary",
        "decisions": 2,
        "aborts": 1,
        "fail_safe": 1,
        "ticks": 6,
        "mean_latency_ms": 4.0,
        "max_latency_ms": 6.0,
        "log": str(log.path),
    }


def test_a_run_without_decisions_names_the_trigger(tmp_path, caplog):
    log = DecisionLog(tmp_path / "log.jsonl", TRIGGER, k_pre=15)
    log.tick([1.0, 1.0], closed=False)
    with caplog.at_level(logging.WARNING):
        log.close()
    assert "0 decisions in 1 ticks" in caplog.text and "preset aloha_sim, threshold" in caplog.text
    assert [r["record"] for r in lines(log)] == ["episode", "summary"]


def test_an_unwritable_log_warns_and_keeps_counting(tmp_path, caplog):
    (tmp_path / "file").write_text("")
    log = DecisionLog(tmp_path / "file" / "log.jsonl")  # its folder is a file
    with caplog.at_level(logging.WARNING):
        log.write(record(0, "abort", 1.0))
    assert "could not write" in caplog.text and log.summary()["aborts"] == 1
