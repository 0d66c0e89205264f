"""The closed-loop report: reading lerobot-eval run folders, scoring vetoes against the unguarded run, the
output folder. (The runs themselves: tests/test_closed_loop.py.)"""

import json

import pytest

from lerobot_contactguard.evaluation.closed_loop import (
    NO_CLOSURE,
    ClosedLoopReport,
    EpisodeResult,
    OperatingTargets,
    check_output_dir,
    first_decision_tradeoff,
    mode_metrics,
    read_run,
    tradeoff_sentence,
)


def _episode(index, success, verdict, abort_mode="hold", kind=None):
    return EpisodeResult(
        index, index, 100 + index, "nominal", abort_mode, success, None if success else kind or "miss", True,
        80, verdict=verdict, decisions=int(verdict is not None), latencies_ms=[float(index + 1)],
    )  # fmt: skip


def test_metrics_pair_each_veto_with_the_unguarded_outcome():
    unguarded = [_episode(i, ok, None, None) for i, ok in enumerate([False, True, False, True, False])]
    verdicts = ["abort", "abort", "pass", "pass", None]
    outcomes = [False, False, False, True, False]  # hold: vetoed episodes do not grasp
    guarded = [_episode(i, ok, v) for i, (ok, v) in enumerate(zip(outcomes, verdicts, strict=True))]
    m = mode_metrics(unguarded, guarded, tau=0.5)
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
        mode_metrics(unguarded, guarded[::-1], tau=0.5)


def test_replan_metrics_count_the_failures_it_recovered_and_the_successes_it_lost():
    """A veto answered by a re-sample: what the episode came to, not only whether it was vetoed."""
    unguarded = [_episode(i, ok, None, None) for i, ok in enumerate([False, False, True, True, False])]
    verdicts = ["abort", "abort", "abort", "pass", "pass"]
    outcomes = [True, False, False, True, False]  # re-sampled: one failure recovered, one success lost
    guarded = [_episode(i, ok, v, "replan") for i, (ok, v) in enumerate(zip(outcomes, verdicts, strict=True))]
    m = mode_metrics(unguarded, guarded, tau=0.5)
    assert (m["failures_prevented"], m["false_aborts"]) == (2, 1)  # the vetoes, as for hold
    assert (m["failures_recovered"], m["successes_lost"]) == (1, 1)
    assert m["success_rate_guarded"] == m["success_rate_unguarded"] == 0.4
    report = ClosedLoopReport(
        config={"n_episodes": 5, "seed": 0},
        guard={"dir": "g", "tau": 0.5, "k_pre": 15, "horizon": 30, "fps": 25},
        metrics={"replan": m},
        episodes=[],
        runs={},
        seconds=1.0,
    )
    assert "1 of its 3 failures succeeded guarded, 1 of its 2 successes did not" in report.to_markdown()


def test_the_vetoes_are_counted_by_the_perturbation_mode_of_each_episode():
    """Two weak-grip successes vetoed (false aborts) and a weak failure missed; a lateral failure prevented; a
    nominal success passed and one undecided: each lands in its mode's row with the first decisions' AUC within
    it, and the report prints the table."""
    modes = ["weak", "weak", "weak", "lateral", "nominal", "nominal"]
    unguarded = [_episode(i, ok, None, None) for i, ok in enumerate([True, True, False, False, True, True])]
    guarded = [_episode(i, False, v) for i, v in enumerate(["abort", "abort", "pass", "abort", "pass", None])]
    first_p_fail = [0.9, 0.6, 0.7, 0.8, 0.2, None]  # weak: the failure (0.7) above one success of two
    for a, g, mode, p in zip(unguarded, guarded, modes, first_p_fail, strict=True):
        a.mode = g.mode = mode
        g.first_p_fail = p
    rows = mode_metrics(unguarded, guarded, tau=0.5)["by_perturbation_mode"]
    assert list(rows) == ["lateral", "nominal", "weak"]
    assert [list(rows[m].values()) for m in rows] == [
        [1, 0, 0, 1, 1, 0, None],
        [2, 2, 0, 0, 0, 0, None],
        [3, 2, 2, 1, 0, 1, 0.5],
    ]
    report = ClosedLoopReport(
        config={"n_episodes": 6, "seed": 0}, guard={"dir": "g", "tau": 0.5, "k_pre": 15, "horizon": 30, "fps": 25},
        metrics={"hold": mode_metrics(unguarded, guarded, tau=0.5)}, episodes=[], runs={}, seconds=1.0,
    )  # fmt: skip
    assert "| weak | 3 | 2 | 2 | 1 | 0 | 1 | 0.500 |" in report.to_markdown()
    assert "| nominal | 2 | 2 | 0 | 0 | 0 | 0 | n/a |" in report.to_markdown()
    for episode in unguarded:
        episode.mode = None
    assert mode_metrics(unguarded, guarded, tau=0.5)["by_perturbation_mode"] == {}


def test_pause_resume_metrics_score_the_resumed_outcome():
    unguarded = [_episode(i, ok, None, None) for i, ok in enumerate([False, True, True])]
    guarded = [_episode(i, ok, "abort", "pause_resume") for i, ok in enumerate([False, True, False])]
    m = mode_metrics(unguarded, guarded, tau=0.5)
    assert (m["failures_prevented_resumed"], m["false_aborts_resumed"]) == (2, 1)
    assert m["resumed_agrees_with_unguarded"] == pytest.approx(2 / 3)


def _write_run(root, outcomes, decisions=None, successes=None):
    root.mkdir(parents=True)
    per_episode = [
        {"episode_ix": i, "success": s} for i, s in enumerate(successes or [o[3] for o in outcomes])
    ]
    (root / "eval_info.json").write_text(json.dumps({"per_episode": per_episode}))
    keys = ("seed", "episode_seed", "frames", "success", "closure_frame", "judged", "failure_kind")
    lines = [json.dumps(dict(zip(keys, row, strict=True))) for row in outcomes]
    (root / "outcomes.jsonl").write_text("\n".join(lines) + "\n")
    if decisions is not None:
        (root / "decisions.jsonl").write_text("\n".join(json.dumps(d) for d in decisions) + "\n")
    return root


def _decision(episode, tick, verdict, source="plan", outcome="run"):
    return {"record": "decision", "episode": episode, "tick": tick, "verdict": verdict, "source": source,
            "outcome": outcome, "p_fail": 0.9 if verdict == "abort" else 0.1, "latency_ms": 2.0}  # fmt: skip


def test_read_run_scores_the_veto_before_the_first_closure(tmp_path):
    """A pass, then a veto of a re-planned chunk before the closure: the grasp was vetoed. A re-sampled chunk's
    own verdict (source replan) is not the episode's; a veto answered by a re-sample counts as a replan."""
    outcomes = [
        (0, 11, 250, False, None, False, None),  # never closed
        (1, 12, 96, True, 41, True, None),
        (2, 13, 90, False, 40, True, "slip"),
        (3, 14, 250, False, 200, False, None),  # closed too late to be judged
    ]
    decisions = [
        _decision(0, 27, "pass"), _decision(0, 40, "abort", outcome="replan"), _decision(0, 41, "abort", "replan"),
        _decision(1, 26, "pass"),
        _decision(2, 25, "pass"), _decision(2, 45, "abort"),  # after the closure: the grasp had passed
        _decision(3, 199, "abort", "watchdog"),
        {"record": "episode", "episode": 0, "ticks": 250}, {"record": "summary"},
    ]  # fmt: skip
    run = read_run(_write_run(tmp_path / "hold", outcomes, decisions), "hold", lambda seed: f"mode{seed}")
    assert [r.verdict for r in run] == ["abort", "pass", "pass", "abort"]
    assert [r.failure_kind for r in run] == [NO_CLOSURE, None, "slip", "cut_short"]
    assert [r.decisions for r in run] == [2, 1, 2, 1] and [r.replans for r in run] == [1, 0, 0, 0]
    assert [r.unchecked_closures for r in run] == [0, 0, 0, 1] and run[0].mode == "mode11"
    assert run[0].latencies_ms == [2.0, 2.0, 2.0] and not run[0].closed and run[3].closed
    assert [r.first_p_fail for r in run] == [0.1, 0.1, 0.1, 0.9]  # episode 2's veto came after its closure


def test_the_first_decision_of_each_grasp_is_scored_against_the_unguarded_outcome():
    """The guard's first P(fail) on a grasp, taken before its veto changed anything, ranks the unguarded
    outcomes: AUC over the episodes it scored; None with one outcome only."""
    unguarded = [_episode(i, ok, None, None) for i, ok in enumerate([False, True, False, True, True])]
    guarded = [_episode(i, False, "abort") for i in range(5)]
    for episode, p in zip(guarded, [0.9, 0.2, 0.4, 0.5, None], strict=True):
        episode.first_p_fail = p
    first = mode_metrics(unguarded, guarded, tau=0.5)["first_decision_auc"]
    # failures 0.9, 0.4 vs successes 0.2, 0.5; Brier ((0.1)^2 + (0.6)^2 + (0.2)^2 + (0.5)^2) / 4
    assert first == {"auc": 0.75, "brier": pytest.approx(0.165), "episodes": 4, "failures": 2}
    guarded[2].first_p_fail = 0.6
    assert mode_metrics(unguarded, guarded, tau=0.5)["first_decision_auc"]["auc"] == 1.0
    all_fail = [_episode(i, False, None, None) for i in range(5)]
    assert mode_metrics(all_fail, guarded, tau=0.5)["first_decision_auc"]["auc"] is None


def test_read_run_refuses_files_that_disagree(tmp_path):
    outcomes = [(0, 11, 96, True, 41, True, None)]
    with pytest.raises(ValueError, match="successes differ"):
        read_run(_write_run(tmp_path / "a", outcomes, successes=[False]), None)
    with pytest.raises(FileNotFoundError, match=r"eval_info\.json"):
        read_run(tmp_path / "missing", None)


def test_an_output_dir_with_other_files_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "runs").mkdir()
    with pytest.raises(FileExistsError, match=r"did not write \(notes\.txt\)"):
        check_output_dir(tmp_path)
    (tmp_path / "notes.txt").unlink()
    check_output_dir(tmp_path)  # only what a closed loop writes


def test_every_tau_is_read_off_the_first_decisions_against_the_targets():
    """Hand-made first decisions: failures at 0.9, 0.7, 0.3 and successes at 0.8, 0.2, 0.1, 0.05 (one
    grasp unscored). Vetoing above each threshold gives the exact counts; within 25 % false aborts (1 of 4)
    tau 0.2 prevents all 3; within 10 % (none) tau 0.8 prevents 1 of 3, short of the 60 % target."""
    failed = [True, True, True, False, False, False, False, False]
    first = [0.9, 0.7, 0.3, 0.8, 0.2, 0.1, 0.05, None]
    targets = OperatingTargets(prevention=0.6, false_abort_rate=0.25)
    t = first_decision_tradeoff(failed, first, tau=0.5, targets=targets)
    assert (t["episodes"], t["failures"]) == (7, 3)
    counts = [(q["tau"], q["prevented"], q["false_aborts"]) for q in t["points"]]
    assert counts == [
        (0.0, 3, 4), (0.05, 3, 3), (0.1, 3, 2), (0.2, 3, 1), (0.3, 2, 1), (0.7, 1, 1), (0.8, 1, 0), (0.9, 0, 0),
    ]  # fmt: skip
    assert (t["at_tau"]["prevented"], t["at_tau"]["false_aborts"]) == (2, 1)
    best, fewest = t["best_within_false_aborts"], t["fewest_false_aborts"]
    assert (best["tau"], best["prevention_rate"], best["false_abort_rate"]) == (0.2, 1.0, 0.25)
    assert (fewest["tau"], fewest["false_abort_rate"]) == (0.2, 0.25) and t["meets_targets"]
    strict = first_decision_tradeoff(
        failed, first, 0.5, OperatingTargets(prevention=0.6, false_abort_rate=0.1)
    )
    assert strict["best_within_false_aborts"]["prevented"] == 1 and strict["meets_targets"] is False
    assert strict["best_within_false_aborts"]["tau"] == 0.8
    assert "no tau meets both" in tradeoff_sentence(strict) and "at most 33 % prevented" in tradeoff_sentence(
        strict
    )
    one_outcome = first_decision_tradeoff([True, True], [0.4, 0.6], 0.5, targets)
    assert one_outcome["points"] == [] and one_outcome["meets_targets"] is None
    assert "n/a" in tradeoff_sentence(one_outcome)


@pytest.mark.parametrize("field", ["prevention", "false_abort_rate"])
def test_targets_name_the_bad_fraction(field):
    with pytest.raises(ValueError, match=f"targets.{field}=1.5"):
        OperatingTargets(**{field: 1.5})
