"""The closed loop as lerobot-eval runs: the scripted policy unguarded and composed with a guard, per abort mode,
on the same seeds (real MuJoCo episodes, real guard directories, lerobot's own eval CLI)."""

import json
from dataclasses import replace

import pytest
from helpers.closed_loop_guard import CAMERA, SCENE, save_guard
from tqdm import tqdm

from lerobot_contactguard.closed_loop import EVAL_LOG, ClosedLoopConfig, _run_lerobot_evals, run_closed_loop
from lerobot_contactguard.evaluation.closed_loop import NO_CLOSURE, read_run
from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.sim.episode import EpisodeRunner
from lerobot_contactguard.sim.outcome import OutcomeConfig
from lerobot_contactguard.sim.perturbations import PerturbationDistribution
from lerobot_contactguard.sim.scripted_policy import ScriptedPickConfig

pytestmark = pytest.mark.slow


def config(**changes) -> ClosedLoopConfig:
    return ClosedLoopConfig(
        **{"scene": SCENE, "pause_s": 0.2, "max_episode_s": 6.0, "n_episodes": 2, **changes}
    )


@pytest.fixture(scope="module")
def guard_dirs(tmp_path_factory):
    root = tmp_path_factory.mktemp("guards")
    return {
        "fail": save_guard(root / "always_fail", tau=0.0),
        "pass": save_guard(root / "always_pass", tau=1.0),
    }


@pytest.fixture(scope="module")
def passing(guard_dirs, tmp_path_factory):
    """tau = 1: every closure passes."""
    out = tmp_path_factory.mktemp("passing")
    return out, run_closed_loop(
        config(guard_dir=str(guard_dirs["pass"]), output_dir=out, abort_modes=["hold"])
    )


@pytest.fixture(scope="module")
def vetoing(guard_dirs, tmp_path_factory):
    """tau = 0: every closure is vetoed, under each abort mode."""
    out = tmp_path_factory.mktemp("vetoing")
    modes = ["pause_resume", "hold", "replan"]
    cfg = config(guard_dir=str(guard_dirs["fail"]), output_dir=out, abort_modes=modes, replan_attempts=1)
    return out, run_closed_loop(cfg)


def _rows(report, abort_mode):
    return [e for e in report.episodes if e["abort_mode"] == abort_mode]


def test_a_passing_guard_changes_nothing_episode_for_episode(passing):
    _, report = passing
    keys = ("episode_seed", "success", "failure_kind", "ticks", "closed")
    unguarded, guarded = _rows(report, None), _rows(report, "hold")
    assert [{k: e[k] for k in keys} for e in guarded] == [{k: e[k] for k in keys} for e in unguarded]
    assert all(e["verdict"] == "pass" and e["aborts"] == 0 and e["unchecked_closures"] == 0 for e in guarded)
    # one decision per closure: the pass also covers the chunks re-planned (every 20 ticks) before it runs
    assert all(e["decisions"] == 1 for e in guarded)
    assert report.metrics["hold"]["correct_passes"] + report.metrics["hold"]["missed_failures"] == 2


def test_the_guard_judges_a_closed_loop_grasp_as_it_judges_the_recorded_episode(guard_dirs, passing):
    """Online and offline features agree: the guard's first P(fail) on each lerobot-eval episode equals its
    P(fail) on the same episode as contactguard-sim records it (frames and actions up to the anchor), so the
    recorded chunks carry nothing a chunk planned before contact lacks."""
    out, report = passing
    guard = ContactGuard.from_pretrained(guard_dirs["pass"])
    runner = EpisodeRunner(SCENE, ScriptedPickConfig(), OutcomeConfig(), n_action_steps=25)
    decisions = [json.loads(line) for line in (out / "runs/hold/decisions.jsonl").read_text().splitlines()]
    for index, episode in enumerate(_rows(report, None)):
        online = next(r for r in decisions if r["record"] == "decision" and r["episode"] == index)
        record = runner.run(episode["episode_seed"], distribution=PerturbationDistribution())
        anchor = record.closure_frame - guard.config.k_pre
        guard.reset()
        for frame in range(anchor + 1):
            guard.observe({CAMERA: record.images["top"][frame]})
        offline = guard.check(record.action[anchor:], previous=record.action[anchor - 1])
        assert online["closure_offset"] == offline.closure_offset == guard.config.k_pre
        assert online["p_fail"] == pytest.approx(offline.p_fail, abs=1e-6)


def test_a_vetoing_guard_never_lets_hold_or_replan_close(vetoing):
    out, report = vetoing
    for mode in ("hold", "replan"):
        rows = _rows(report, mode)
        assert all(
            not e["closed"] and e["failure_kind"] == NO_CLOSURE and e["verdict"] == "abort" for e in rows
        )
        assert all(e["ticks"] == 150 for e in rows)  # held until max_episode_s
        assert (
            report.metrics[mode]["aborted_episodes"] == 2
            and report.metrics[mode]["success_rate_guarded"] == 0
        )
    # re-sampled grasps ran (each starts a new approach: no closure to judge yet) and were vetoed in turn
    assert report.metrics["replan"]["replans"] > 0
    episodes = [json.loads(line) for line in (out / "runs/hold/decisions.jsonl").read_text().splitlines()]
    closures = [r["closures"] for r in episodes if r["record"] == "episode"]
    assert closures == [[], []]  # the guarded policy's own record: no executed closure


def test_pause_resume_holds_open_then_runs_the_vetoed_grasp(vetoing):
    """The paper's protocol: the vetoed chunk runs after the pause, through its closure, so its outcome (the
    unguarded one, up to the pause) is recorded."""
    _, report = vetoing
    unguarded, guarded = _rows(report, None), _rows(report, "pause_resume")
    for a, b in zip(unguarded, guarded, strict=True):
        assert b["closed"] and b["verdict"] == "abort" and b["unchecked_closures"] == 0
        assert b["ticks"] == a["ticks"] + 5  # pause_s = 0.2 s = 5 ticks at 25 Hz
    m = report.metrics["pause_resume"]
    assert m["resumed_agrees_with_unguarded"] == 1.0 and m["aborted_episodes"] == 2


def test_the_report_links_every_run_and_its_files(vetoing):
    out, report = vetoing
    saved = json.loads((out / "closed_loop.json").read_text())
    assert saved["metrics"] == json.loads(json.dumps(report.metrics))
    assert list(saved["runs"]) == ["unguarded", "pause_resume", "hold", "replan"]
    markdown = (out / "closed_loop.md").read_text()
    for name, run in saved["runs"].items():
        for key in ("eval_info", "outcomes") + (("decisions",) if name != "unguarded" else ()):
            assert (out / run[key]).is_file() and f"]({run[key]})" in markdown
        assert (out / run["policy"] / "config.json").is_file()
        assert len(read_run(out / run["dir"], None if name == "unguarded" else name)) == 2
    assert (out / "policies/hold/guard/guard.json").is_file()  # a contactguard_guarded directory
    assert "lerobot-eval --policy.path=policies/unguarded" in markdown
    # the scripted policy alone does not look at the cameras, so its run renders none
    renders = {
        name: run["command"].split("--env.render_cameras=")[1].split()[0]
        for name, run in saved["runs"].items()
    }
    assert renders == {"unguarded": "false", "pause_resume": "true", "hold": "true", "replan": "true"}
    for t in report.timelines:
        assert (out / t["file"]).read_bytes()[:4] == b"\x89PNG" and t["label"] in ("prevented", "false abort")
    assert not list(out.glob(".closed_loop.*"))


def test_a_guard_for_another_scene_is_refused(guard_dirs, tmp_path):
    with pytest.raises(ValueError, match="fps=25"):
        run_closed_loop(config(guard_dir=str(guard_dirs["pass"]), output_dir=tmp_path / "a",
                               scene=replace(SCENE, action_repeat=1)))  # fmt: skip
    with pytest.raises(ValueError, match=r"observation\.images\.top"):
        run_closed_loop(config(guard_dir=str(guard_dirs["pass"]), output_dir=tmp_path / "b",
                               scene=replace(SCENE, cameras=("left_wrist",))))  # fmt: skip
    assert not list((tmp_path / "b").glob(".closed_loop.*"))


@pytest.mark.parametrize(
    "changes, match",
    [
        ({"abort_modes": ["hold", "hold"]}, "abort_modes"),
        ({"abort_modes": ["wait"]}, "abort_modes"),
        ({"n_episodes": 0}, "n_episodes=0"),
        ({"pause_s": -1.0}, "pause_s=-1.0"),
        ({"n_action_steps": 51}, "n_action_steps=51"),
        ({"max_episode_s": 0.0}, "max_episode_s=0.0"),
        ({"num_threads": 0}, "num_threads=0"),
        ({"parallel_runs": 0}, "parallel_runs=0"),
    ],
)
def test_config_names_the_bad_value(changes, match):
    with pytest.raises(ValueError, match=match):
        ClosedLoopConfig(**changes)


def test_a_rerun_replaces_the_earlier_results_whole(guard_dirs, passing):
    out, first = passing
    cfg = config(guard_dir=str(guard_dirs["pass"]), output_dir=out, abort_modes=["stop"], n_episodes=1,
                 timelines_per_kind=0)  # fmt: skip
    second = run_closed_loop(cfg)
    assert sorted(p.name for p in out.iterdir()) == [
        "closed_loop.json",
        "closed_loop.md",
        "closed_loop.png",
        "policies",
        "runs",
    ]  # fmt: skip  (the first run's timelines and hold folders are gone)
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["stop", "unguarded"]
    assert second.metrics["stop"]["episodes"] == 1 and first.timelines


def test_a_failed_lerobot_eval_run_stops_the_closed_loop_before_the_next_starts(tmp_path):
    runs = {
        name: (
            ["lerobot-eval", "--policy.path=/nonexistent", f"--output_dir={tmp_path / name}"],
            tmp_path / name,
        )
        for name in ("unguarded", "hold")
    }
    with tqdm(total=2, disable=True) as bar, pytest.raises(RuntimeError) as error:
        _run_lerobot_evals(runs, num_threads=1, parallel=1, bar=bar)
    assert f"last lines of {tmp_path / 'unguarded' / EVAL_LOG}" in str(error.value)
    assert "/nonexistent" in str(error.value)
    assert not (tmp_path / "hold").exists()  # never started
