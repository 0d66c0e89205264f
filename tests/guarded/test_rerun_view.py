"""The guard's decisions in lerobot's Rerun viewer: lerobot's own ``init_visualization("rerun")`` with the viewer
process replaced by an in-memory sink, read back as a recording; nothing when visualization is off; a viewer
that fails never stops the robot. Also the episode records and the 0-decision warning of the decision log."""

import json
import logging
import sys
import types

import pytest
import torch
from guarded.builders import GUARD_TIMING, PIPER_NAMES, TOP, frames_of, piper_trigger, tiny_act
from helpers.tiny_guard import tiny_guard, tiny_world_model

from lerobot_contactguard.guarded import GuardedPolicy
from lerobot_contactguard.guarded.rerun_view import ENTITIES
from lerobot_contactguard.robots.trigger import GripperTrigger

GRIPPER = PIPER_NAMES.index("gripper.pos")


@pytest.fixture(scope="module")
def frames(piper_dataset):
    return frames_of(piper_dataset, [TOP, "observation.state"])


@pytest.fixture(scope="module")
def act(piper_dataset):
    return tiny_act(piper_dataset)


def guarded(act, dataset, p_fail, log_path, trigger=None, **config):
    base, pre, post = act
    world_model = tiny_world_model(cameras=[TOP], action_names=PIPER_NAMES, stats=dataset.meta.stats)
    guard = tiny_guard(world_model, p_fail, trigger or piper_trigger(), **GUARD_TIMING)
    policy = GuardedPolicy(
        base, guard, preprocessor=pre, postprocessor=post, robot_preset="piper",
        action_feature_names=PIPER_NAMES, decision_log=str(log_path), **config,
    )  # fmt: skip
    return policy, pre, post


def run(policy, pre, post, frames, ticks, on_tick=None):
    policy.reset()
    actions = []
    for t in range(ticks):
        observation = pre(dict(frames[t % len(frames)]))
        action = post(policy.select_action(observation))[0]
        actions.append(action)
        if on_tick is not None:
            on_tick(frames[t % len(frames)], action)
    return torch.stack(actions)


def log_records(policy) -> list[dict]:
    policy.log.close()
    return [json.loads(line) for line in policy.log.path.read_text().splitlines()]


@pytest.fixture
def rerun_in_memory(monkeypatch):
    """lerobot's init_visualization("rerun") as lerobot-rollout calls it, the viewer replaced by a memory
    sink; yields the sink; afterwards no recording is active."""
    rr = pytest.importorskip("rerun")
    from lerobot.utils.visualization_utils import init_visualization

    sinks = []
    monkeypatch.setattr(rr, "spawn", lambda **_: sinks.append(rr.memory_recording()))
    init_visualization("rerun", session_name="rollout")
    assert len(sinks) == 1, "lerobot's init_rerun no longer spawns a viewer: adapt the test"
    yield sinks[0]
    import rerun_bindings

    rerun_bindings.set_global_data_recording(None)  # rerun has no public way to end the global recording


def recorded(sink, tmp_path) -> dict[str, list[str]]:
    """Entity path -> its text (TextLog) or '' per row, from the memory sink's bytes read back as a recording."""
    path = tmp_path / "recording.rrd"
    path.write_bytes(sink.drain_as_bytes())
    from rerun.experimental import RrdReader

    rows: dict[str, list[str]] = {}
    for chunk in RrdReader(str(path)).store().stream():
        table = chunk.to_record_batch()
        texts = [c for c in table.schema.names if c.endswith("TextLog:text")]
        values = table.column(texts[0]).to_pylist() if texts else [[""]] * chunk.num_rows
        rows.setdefault(chunk.entity_path, []).extend(v[0] if v else "" for v in values)
    return rows


def test_decisions_show_in_lerobots_rerun_recording(act, piper_dataset, frames, tmp_path, rerun_in_memory):
    from lerobot.utils.rerun_visualization import log_rerun_data

    policy, pre, post = guarded(act, piper_dataset, "fail", tmp_path / "log.jsonl", abort="hold")

    def rollout_telemetry(frame, action):  # what lerobot-rollout logs each tick (its _log_telemetry)
        state = frame["observation.state"].numpy()
        log_rerun_data(
            observation={"gripper.pos": float(state[GRIPPER])}, action={"gripper.pos": float(action[GRIPPER])}
        )

    run(policy, pre, post, frames, 30, rollout_telemetry)
    decisions = [r for r in log_records(policy) if r["record"] == "decision"]
    assert decisions and {r["verdict"] for r in decisions} == {"abort"}
    assert policy.viewer.logged == len(decisions) and policy.viewer.enabled
    rows = recorded(rerun_in_memory, tmp_path)
    for name in ("p_fail", "tau", "abort", "verdict", "closure_offset", "latency_ms"):
        assert ENTITIES[name] in rows or f"/{ENTITIES[name]}" in rows, (name, sorted(rows))
    assert any("observation.gripper.pos" in path for path in rows)  # lerobot's own, in the same recording
    verdicts = next(texts for path, texts in rows.items() if path.endswith(ENTITIES["verdict"]))
    verdicts = [t for t in verdicts if t]
    assert len(verdicts) == len(decisions) and all(
        t.split(" (")[0].endswith("abort -> hold") for t in verdicts
    )
    scored = [t for t, r in zip(verdicts, decisions, strict=True) if r["p_fail"] is not None]
    assert scored and all("P(fail)=" in t and "> tau=0.5000" in t for t in scored)
    assert policy.viewer._extended is log_rerun_data.blueprint  # the guard's views beside lerobot's


def test_nothing_is_imported_or_logged_when_visualization_is_off(
    act, piper_dataset, frames, tmp_path, monkeypatch
):
    monkeypatch.delitem(sys.modules, "rerun", raising=False)
    policy, pre, post = guarded(act, piper_dataset, "fail", tmp_path / "log.jsonl")
    run(policy, pre, post, frames, 30)
    assert [r for r in log_records(policy) if r["record"] == "decision"]
    assert "rerun" not in sys.modules and policy.viewer.logged == 0
    # rerun imported by someone, but no recording initialised: still nothing
    calls = []
    fake = types.SimpleNamespace(get_data_recording=lambda: None, log=lambda *a, **k: calls.append(a))
    monkeypatch.setitem(sys.modules, "rerun", fake)
    run(policy, pre, post, frames, 30)
    assert calls == [] and policy.viewer.logged == 0
    second = [r for r in log_records(policy) if r["record"] == "decision" and r["episode"] == 1]
    assert second  # the guard decided in the second run too, only nothing was shown


def test_a_failing_viewer_never_reaches_the_control_loop(
    act, piper_dataset, frames, tmp_path, monkeypatch, caplog
):
    def broken_log(*args, **kwargs):
        raise RuntimeError("viewer gone")

    fake = types.SimpleNamespace(
        get_data_recording=lambda: object(), get_recording_id=lambda **_: "x", log=broken_log
    )
    monkeypatch.setitem(sys.modules, "rerun", fake)
    policy, pre, post = guarded(act, piper_dataset, "fail", tmp_path / "log.jsonl")
    with caplog.at_level(logging.WARNING):
        run(policy, pre, post, frames, 40)
    assert not policy.viewer.enabled
    assert sum("Rerun viewer failed" in r.message for r in caplog.records) == 1
    assert len([r for r in log_records(policy) if r["record"] == "decision"]) >= 2  # the guard went on


def test_each_episode_is_recorded_with_its_gripper_commands(act, piper_dataset, frames, tmp_path):
    policy, pre, post = guarded(act, piper_dataset, "pass", tmp_path / "log.jsonl")
    first = run(policy, pre, post, frames, 25)
    second = run(policy, pre, post, frames, 15)  # run() resets: a new episode
    records = log_records(policy)
    episodes = [r for r in records if r["record"] == "episode"]
    assert [(e["episode"], e["ticks"]) for e in episodes] == [(0, 25), (1, 15)]
    assert records[-1]["record"] == "summary" and records[-1]["ticks"] == 40
    for episode, actions in zip(episodes, (first, second), strict=True):
        assert episode["gripper"][0] == pytest.approx(actions[:, GRIPPER].tolist(), abs=1e-3)
        closed = actions[:, GRIPPER] < piper_trigger().close_threshold
        expected = [t for t in range(1, len(actions)) if closed[t] and not closed[t - 1]]
        assert episode["closures"] == expected and episode["abort_mode"] == "hold"
        assert episode["gripper_names"] == ["gripper.pos"] and episode["close_threshold"] == 50.0
    decided = [r for r in records if r["record"] == "decision"]
    assert decided and {r["episode"] for r in decided} <= {0, 1}


def test_a_run_without_decisions_says_so_and_names_the_trigger(act, piper_dataset, frames, tmp_path, caplog):
    never = GripperTrigger.from_preset("piper", PIPER_NAMES, close_threshold=-1000.0)  # nothing closes below
    policy, pre, post = guarded(act, piper_dataset, "pass", tmp_path / "log.jsonl", trigger=never)
    run(policy, pre, post, frames, 20)
    with caplog.at_level(logging.WARNING):
        records = log_records(policy)
    messages = [r.message for r in caplog.records if "0 decisions" in r.message]
    assert len(messages) == 1, [r.message for r in caplog.records]
    assert (
        "0 decisions in 20 ticks: no planned closure reached the trigger (preset piper, threshold -1000"
        in (messages[0])
    )
    assert "k_pre 5" in messages[0]
    assert records[-1] == {**records[-1], "record": "summary", "decisions": 0, "ticks": 20}
    policy.log.close()  # idempotent: said once
    assert len([r for r in caplog.records if "0 decisions" in r.message]) == 1
