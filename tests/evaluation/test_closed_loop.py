"""Closed loop in MuJoCo: the perturbed scripted policy unguarded and guarded, abort modes, metrics, long run."""

import gc
import json
import sys
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: shared test helpers
from helpers.closed_loop_guard import SCENE, save_guard

from lerobot_contactguard.evaluation.closed_loop import (
    ClosedLoopConfig,
    ClosedLoopRunner,
    EpisodeResult,
    mode_metrics,
    run_closed_loop,
)
from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.guarded.modeling_contactguard_guarded import DecisionLog
from lerobot_contactguard.sim.episode import EpisodeRunner

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """Two busy cores: one torch thread is many times faster than the default."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="module")
def guard_dirs(tmp_path_factory):
    root = tmp_path_factory.mktemp("guards")
    return {
        "fail": save_guard(root / "always_fail", tau=0.0),
        "pass": save_guard(root / "always_pass", tau=1.0),
    }


def config(**changes) -> ClosedLoopConfig:
    return ClosedLoopConfig(**{"scene": SCENE, "pause_s": 0.2, "max_episode_s": 6.0, **changes})


def runner(guard_dir: Path, log: DecisionLog | None = None, **changes) -> ClosedLoopRunner:
    return ClosedLoopRunner(config(**changes), ContactGuard.from_pretrained(guard_dir), log)


# ----- the unguarded loop is the benchmark's -------------------------------------------------------------------
def test_unguarded_outcome_is_the_benchmark_label_of_the_same_seed(guard_dirs):
    loop = runner(guard_dirs["pass"])
    cfg = loop.config
    bench = EpisodeRunner(cfg.scene, cfg.policy, cfg.outcome, cfg.n_action_steps)
    for index in range(3):
        ours = loop.run(index, None)
        label = bench.run(cfg.episode_seed(index), distribution=cfg.perturbations)
        assert (ours.success, ours.failure_kind) == (label.outcome.success, label.outcome.failure_kind)
        assert ours.ticks == len(label.action) and ours.decisions == 0 and ours.encode_ms_mean is None
    assert loop.run(0, None) == loop.run(0, None)  # seeded: the same episode twice


# ----- abort modes --------------------------------------------------------------------------------------------
def test_a_passing_guard_changes_nothing(guard_dirs):
    loop = runner(guard_dirs["pass"])
    for index in range(2):
        unguarded = loop.run(index, None)
        for mode in ("pause_resume", "hold", "replan"):
            guarded = loop.run(index, mode)
            assert (guarded.success, guarded.failure_kind, guarded.ticks) == (
                unguarded.success,
                unguarded.failure_kind,
                unguarded.ticks,
            )
            assert (guarded.first_verdict, guarded.decisions, guarded.aborts) == ("pass", 1, 0)
            assert guarded.unchecked_closures == 0 and len(guarded.latencies_ms) == 1


def test_pause_resume_holds_open_then_runs_the_vetoed_chunk(guard_dirs, tmp_path):
    log = DecisionLog(tmp_path / "decisions.jsonl")
    loop = runner(guard_dirs["fail"], log, pause_s=0.4)
    unguarded, guarded = loop.run(0, None), loop.run(0, "pause_resume")
    log.close()
    assert guarded.closed and (guarded.first_verdict, guarded.decisions, guarded.aborts) == ("abort", 1, 1)
    assert guarded.ticks == unguarded.ticks + loop.pause_ticks == unguarded.ticks + 10
    assert guarded.unchecked_closures == 0
    records = [json.loads(line) for line in (tmp_path / "decisions.jsonl").read_text().splitlines()]
    decision = records[0]
    assert decision["verdict"] == "abort" and decision["closure_offset"] == 15
    assert decision["outcome"].startswith("pause 10 ticks") and decision["p_fail"] > decision["tau"] == 0.0
    assert records[-1]["record"] == "summary" and records[-1]["decisions"] == 1


def test_hold_never_closes_under_a_guard_that_always_vetoes(guard_dirs):
    loop = runner(guard_dirs["fail"], hold_steps=3)
    result = loop.run(1, "hold")
    assert not result.closed and not result.success and result.failure_kind == "no_closure"
    assert result.ticks == loop.max_ticks
    # a veto, hold_steps ticks held, then the re-planned chunk is checked (and vetoed) again
    assert result.aborts == result.decisions >= (loop.max_ticks - 60) // 4


def test_replan_draws_fresh_grasps_up_to_its_budget(guard_dirs):
    loop = runner(guard_dirs["fail"], replan_attempts=2, max_episode_s=10.0)
    result = loop.run(2, "replan")
    assert result.replans == 2 and not result.closed and result.failure_kind == "no_closure"
    assert result.aborts == result.decisions > 2  # after the budget: hold and re-check


def test_a_guard_for_another_scene_is_refused(guard_dirs):
    guard = ContactGuard.from_pretrained(guard_dirs["pass"])
    with pytest.raises(ValueError, match="fps=25"):
        ClosedLoopRunner(config(scene=replace(SCENE, action_repeat=1)), guard)
    with pytest.raises(ValueError, match=r"observation\.images\.top"):
        ClosedLoopRunner(config(scene=replace(SCENE, cameras=("left_wrist",))), guard)


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"abort_modes": ["hold", "stop"]}, "abort_modes"),
        ({"abort_modes": []}, "abort_modes"),
        ({"n_episodes": 0}, "n_episodes=0"),
        ({"pause_s": -1.0}, "pause_s=-1.0"),
        ({"n_action_steps": 51}, "n_action_steps=51"),
        ({"max_episode_s": 0.0}, "max_episode_s=0.0"),
        ({"num_threads": 0}, "num_threads=0"),
    ],
)
def test_config_names_the_bad_value(changes, match):
    with pytest.raises(ValueError, match=match):
        ClosedLoopConfig(**changes)


# ----- metrics -------------------------------------------------------------------------------------------------
def _episode(index, success, first_verdict, abort_mode="hold", kind=None):
    return EpisodeResult(
        index, index, "nominal", {}, abort_mode, success, None if success else kind or "miss", True, 80,
        first_verdict=first_verdict, decisions=int(first_verdict is not None), latencies_ms=[float(index + 1)],
    )  # fmt: skip


def test_metrics_pair_each_veto_with_the_unguarded_outcome():
    unguarded = [_episode(i, ok, None, None) for i, ok in enumerate([False, True, False, True, False])]
    verdicts = ["abort", "abort", "pass", "pass", None]
    outcomes = [False, False, False, True, False]  # hold: vetoed episodes do not grasp
    guarded = [_episode(i, ok, v) for i, (ok, v) in enumerate(zip(outcomes, verdicts, strict=True))]
    m = mode_metrics(unguarded, guarded)
    assert (m["failures_prevented"], m["false_aborts"], m["missed_failures"], m["correct_passes"]) == (
        1,
        1,
        1,
        1,
    )
    assert (m["aborted_episodes"], m["undecided_episodes"]) == (2, 1)
    assert m["success_rate_unguarded"] == 0.4 and m["success_rate_guarded"] == 0.2
    assert m["prevention_rate"] == pytest.approx(1 / 3) and m["false_abort_rate"] == 0.5
    assert m["decision_latency_ms"] == {"n": 5, "mean": 3.0, "p95": pytest.approx(4.8), "max": 5.0}
    with pytest.raises(ValueError, match="pair up"):
        mode_metrics(unguarded, guarded[::-1])


def test_pause_resume_metrics_score_the_resumed_outcome():
    unguarded = [_episode(i, ok, None, None) for i, ok in enumerate([False, True, True])]
    guarded = [_episode(i, ok, "abort", "pause_resume") for i, ok in enumerate([False, True, False])]
    m = mode_metrics(unguarded, guarded)
    assert (m["failures_prevented_resumed"], m["false_aborts_resumed"]) == (2, 1)
    assert m["resumed_agrees_with_unguarded"] == pytest.approx(2 / 3)


def test_run_closed_loop_writes_a_consistent_report(guard_dirs, tmp_path):
    cfg = config(
        guard_dir=str(guard_dirs["fail"]), output_dir=tmp_path, n_episodes=2, abort_modes=["pause_resume"]
    )
    report = run_closed_loop(cfg)
    saved = json.loads((tmp_path / "closed_loop.json").read_text())
    m = saved["metrics"]["pause_resume"]
    assert m == json.loads(json.dumps(report.metrics["pause_resume"]))
    failures = sum(not e["success"] for e in saved["episodes"] if e["abort_mode"] is None)
    assert (m["aborted_episodes"], m["failures_prevented"], m["false_aborts"]) == (2, failures, 2 - failures)
    records = [json.loads(line) for line in (tmp_path / "decisions.jsonl").read_text().splitlines()]
    kinds = [r["record"] for r in records]
    assert kinds == ["decision", "episode", "decision", "episode", "summary"]  # one veto per episode
    assert m["decisions"] == 2 and records[-1]["log"] == str(tmp_path / "decisions.jsonl")
    episode = records[1]
    assert episode["abort_mode"] == "pause_resume" and episode["ticks"] == len(episode["gripper"][0])
    assert (
        episode["closures"]
        and episode["close_threshold"]
        == ContactGuard.from_pretrained(guard_dirs["fail"]).trigger.close_threshold
    )
    markdown = (tmp_path / "closed_loop.md").read_text()
    assert "| `pause_resume` |" in markdown
    assert (tmp_path / "closed_loop.png").read_bytes()[:4] == b"\x89PNG"
    # every episode was vetoed: a timeline of each, prevented or false abort, linked from the report
    assert sorted(t["label"] for t in report.timelines) == sorted(
        "false abort" if e["success"] else "prevented" for e in saved["episodes"] if e["abort_mode"] is None
    )
    for t in report.timelines:
        assert (tmp_path / t["file"]).read_bytes()[:4] == b"\x89PNG"
        assert f"![episode {t['episode']}: {t['label']}]({t['file']})" in markdown
    assert not list(tmp_path.glob(".closed_loop.partial-*"))


# ----- a long run ------------------------------------------------------------------------------------------------
def test_a_long_run_keeps_memory_and_latency_flat_and_logs_every_decision(tmp_path):
    """Thousands of ticks, a decision every tick: ``hold`` (1 tick) under a guard that always vetoes."""
    guard_dir = save_guard(tmp_path / "guard", tau=0.0, k_pre=5, horizon=10)
    guard = ContactGuard.from_pretrained(guard_dir, max_records=100)
    log = DecisionLog(tmp_path / "decisions.jsonl")
    loop = ClosedLoopRunner(config(max_episode_s=12.0, hold_steps=1), guard, log)
    seen = []
    guard.on_decision = lambda d: seen.append(d.verdict) if d.verdict in ("pass", "abort") else None
    tracemalloc.start()
    memory, medians, ticks, n_scored = [], [], 0, 0
    for index in range(7):  # episode 0 warms up allocator pools, lazy imports, the records buffer
        result = loop.run(index, "hold")
        ticks, n_scored = ticks + result.ticks, n_scored + len(result.latencies_ms)
        medians.append(float(np.median(result.latencies_ms)))
        gc.collect()  # count what is still reachable, not garbage awaiting the cyclic collector
        memory.append(tracemalloc.get_traced_memory()[0])
    tracemalloc.stop()
    log.close()
    assert ticks == 7 * loop.max_ticks == 2100 and n_scored >= 1800
    assert memory[-1] - memory[1] < 64 * 1024, memory  # bytes held after episodes 1 and 6
    assert medians[-1] < 2.0 * medians[1] + 2.0, medians  # ms per decision, episode 1 vs 6
    records = [json.loads(line) for line in (tmp_path / "decisions.jsonl").read_text().splitlines()]
    decisions = [r for r in records if r["record"] == "decision"]
    assert len(decisions) == len(seen) == log.decisions and records[-1]["decisions"] == len(seen)
    assert len(decisions) == n_scored
    last = [r["tick"] for r in decisions if r["episode"] == 6]
    assert last == sorted(set(last)) and len(last) == len(result.latencies_ms)


# ----- the output folder ------------------------------------------------------------------------------------------
def test_refuses_an_output_dir_with_files_it_did_not_write(guard_dirs, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "decisions.jsonl").write_text('{"record": "summary"}\n')
    cfg = config(guard_dir=str(guard_dirs["fail"]), output_dir=out, n_episodes=1, abort_modes=["hold"])
    with pytest.raises(FileExistsError, match=r"did not write \(notes\.txt\)"):
        run_closed_loop(cfg)
    assert sorted(p.name for p in out.iterdir()) == ["decisions.jsonl", "notes.txt"]
    assert (out / "decisions.jsonl").read_text() == '{"record": "summary"}\n'


def test_an_interrupted_rerun_leaves_the_previous_results_whole(guard_dirs, tmp_path, monkeypatch):
    out = tmp_path / "out"
    cfg = config(
        guard_dir=str(guard_dirs["fail"]), output_dir=out, n_episodes=1, abort_modes=["pause_resume"]
    )
    first = run_closed_loop(cfg)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert {t["file"] for t in first.timelines} <= set(before) and "decisions.jsonl" in before
    calls = []
    real_run = ClosedLoopRunner.run

    def interrupted(self, index, abort_mode):
        calls.append(index)
        if len(calls) == 3:  # Ctrl-C in the second episode
            raise KeyboardInterrupt
        return real_run(self, index, abort_mode)

    monkeypatch.setattr(ClosedLoopRunner, "run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_closed_loop(replace(cfg, n_episodes=3))
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the old report and its log, intact
    monkeypatch.setattr(ClosedLoopRunner, "run", real_run)
    second = run_closed_loop(replace(cfg, n_episodes=2, timelines_per_kind=0))
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "closed_loop.json",
        "closed_loop.md",
        "closed_loop.png",
        "decisions.jsonl",
    ]  # old timelines gone
    assert second.metrics["pause_resume"]["episodes"] == 2
    records = [json.loads(line) for line in (out / "decisions.jsonl").read_text().splitlines()]
    assert sorted({r["episode"] for r in records if r["record"] == "episode"}) == [0, 1]
