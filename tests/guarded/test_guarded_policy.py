"""GuardedPolicy around a real tiny ACT (queue and temporal ensembling) and a real tiny Diffusion policy, with a
real ContactGuard. Observations are the dataset's frames through the base policy's own preprocessor; actions
come back through its postprocessor, in robot units, as lerobot-eval and lerobot-rollout run them."""

import copy
import dataclasses
import json

import numpy as np
import pytest
import torch
from guarded.builders import (
    GUARD_TIMING,
    PIPER_NAMES,
    TOP,
    frames_of,
    make_robot_dataset,
    piper_trigger,
    tiny_act,
    tiny_diffusion,
)
from helpers.tiny_guard import tiny_guard, tiny_world_model

from lerobot_contactguard.guarded import GuardedPolicy

GRIPPER = PIPER_NAMES.index("gripper.pos")
OPEN, CLOSED = torch.full((1, 16, 7), 0.0), torch.full((1, 16, 7), 0.0)
OPEN[..., GRIPPER], CLOSED[..., GRIPPER] = 3.0, -3.0


def grasp_noise() -> torch.Tensor:
    """Diffusion start noise (1, horizon=16, 7) whose gripper is open for 5 steps, then closed: each planned
    chunk (15 steps from now) opens 4 steps and closes at offset 4 <= k_pre."""
    noise = torch.zeros(1, 16, 7)
    noise[0, :5, GRIPPER], noise[0, 5:, GRIPPER] = 3.0, -3.0
    return noise


def build(kind: str, dataset, **overrides):
    if kind == "diffusion":
        return tiny_diffusion(dataset, **overrides)
    if kind == "act_ensembling":
        return tiny_act(dataset, temporal_ensemble_coeff=0.01, n_action_steps=1, **overrides)
    return tiny_act(dataset, **overrides)


def guarded(kind, dataset, p_fail, tmp_path, policy=None, guard_kwargs=None, **config):
    base, pre, post = policy or build(kind, dataset)
    world_model = tiny_world_model(cameras=[TOP], action_names=PIPER_NAMES, stats=dataset.meta.stats)
    guard = tiny_guard(world_model, p_fail, piper_trigger(), **GUARD_TIMING | (guard_kwargs or {}))
    config.setdefault("robot_preset", "piper")
    config.setdefault("action_feature_names", PIPER_NAMES)
    config.setdefault("decision_log", str(tmp_path / f"{kind}_{p_fail}.jsonl"))
    policy = GuardedPolicy(copy.deepcopy(base), guard, preprocessor=pre, postprocessor=post, **config)
    return policy, pre, post


def run(policy, pre, post, frames, ticks, kind="act"):
    """Robot-unit actions (ticks, A) of ``ticks`` control ticks over the dataset's frames (cycled)."""
    policy.reset()
    torch.manual_seed(123)
    kwargs = {"noise": grasp_noise()} if kind == "diffusion" else {}
    out = []
    for t in range(ticks):
        action = policy.select_action(pre(dict(frames[t % len(frames)])), **kwargs)  # (1, A) normalised
        out.append(post(action)[0])
    return torch.stack(out)


def records(policy) -> list[dict]:
    policy.log.close()
    lines = [json.loads(line) for line in policy.log.path.read_text().splitlines()]
    return [r for r in lines if r["record"] == "decision"]


def executed_closures(actions: torch.Tensor) -> list[int]:
    """Ticks at which the executed gripper command crosses from not-closed into closed (< 50)."""
    closed = actions[:, GRIPPER] < piper_trigger().close_threshold
    return [t for t in range(1, len(actions)) if closed[t] and not closed[t - 1]]


@pytest.fixture(scope="module")
def frames(piper_dataset):
    return frames_of(piper_dataset, [TOP, "observation.state"])


@pytest.mark.parametrize("kind", ["act", "act_ensembling", "diffusion"])
def test_passing_guard_leaves_actions_bit_identical(kind, piper_dataset, frames, tmp_path):
    base = build(kind, piper_dataset)
    policy, pre, post = guarded(kind, piper_dataset, "pass", tmp_path, policy=base)
    guarded_actions = run(policy, pre, post, frames, 48, kind)
    plain_actions = run(copy.deepcopy(base[0]), pre, post, frames, 48, kind)
    assert torch.equal(guarded_actions, plain_actions)
    decided = records(policy)
    assert len(decided) >= 3, "the base policy's chunks must close the gripper for the test to mean anything"
    assert {r["verdict"] for r in decided} == {"pass"} and not any(r["fail_safe"] for r in decided)
    if kind != "act_ensembling":  # (the ensembled blend of swinging chunks need not cross the threshold)
        assert executed_closures(guarded_actions), "closures the guard passed are executed"


@pytest.mark.parametrize("kind", ["act", "diffusion"])
def test_guard_judges_the_chunk_that_is_executed(kind, piper_dataset, frames, tmp_path):
    policy, pre, post = guarded(kind, piper_dataset, "pass", tmp_path)
    seen = []
    check = policy.guard.check

    def spy(chunk, previous=None):
        decision = check(chunk, previous)
        seen.append((decision, chunk.clone()))
        return decision

    policy.guard.check = spy
    actions = run(policy, pre, post, frames, 40, kind)
    scored = [(d, c) for d, c in seen if d.verdict == "pass"]
    assert len(scored) >= 3
    for decision, chunk in seen:
        assert torch.allclose(actions[decision.tick], chunk[0], atol=1e-4)  # judged from the action run now
    for decision, chunk in scored:  # the closing action judged is the closing action executed
        offset = decision.closure_offset
        assert torch.allclose(actions[decision.tick + offset], chunk[offset], atol=1e-4)
    if kind == "diffusion":  # the full predicted horizon (16 - 2 + 1), not the 8 queued actions
        assert {len(c) for d, c in seen if d.tick % 8 == 0} == {15}


@pytest.mark.parametrize(
    ("kind", "abort"),
    [
        ("act", "hold"),
        ("act", "replan"),
        ("act", "stop"),
        ("diffusion", "hold"),
        ("diffusion", "replan"),
        ("act_ensembling", "hold"),
    ],
)
def test_failing_guard_turns_every_closure_into_the_abort(kind, abort, piper_dataset, frames, tmp_path):
    policy, pre, post = guarded(kind, piper_dataset, "fail", tmp_path, abort=abort, replan_attempts=2)
    actions = run(policy, pre, post, frames, 40, kind)
    decided = records(policy)
    assert decided and {r["verdict"] for r in decided} == {"abort"}
    assert executed_closures(actions) == []  # never a closure
    vetoes = [r for r in decided if r["source"] != "replan"]
    veto_ticks = sorted({r["tick"] for r in vetoes})
    for t in {r["tick"] for r in vetoes if r["outcome"].startswith("hold") and r["tick"] > 0}:
        assert actions[t, GRIPPER] == pytest.approx(
            100.0, abs=1e-3
        )  # the hold: gripper open (Piper: 100) ...
        assert torch.allclose(actions[t, :GRIPPER], actions[t - 1, :GRIPPER], atol=1e-3)  # ... pose kept
    outcomes = {r["outcome"] for r in vetoes}
    if abort == "hold":
        assert outcomes == {"hold"}
    if abort == "replan":  # re-sampled chunks: vetoed ones are logged; one without a closure this soon runs
        candidates = [r for r in decided if r["source"] == "replan"]
        assert all(r["outcome"].startswith("replan candidate") for r in candidates)
        assert all(o == "replan" or o.startswith("hold (replan: ") for o in outcomes)
        # ACT's re-sample (the same chunk, from a held pose) closes later than k_pre: it runs. Diffusion's samples
        # of this untrained model close at once, which the guard, told the executed (open) action, now judges.
        assert ("replan" in outcomes) == (kind == "act")
        for t in {r["tick"] for r in vetoes if r["outcome"].startswith("hold")}:
            assert sum(r["tick"] == t for r in candidates) <= 2  # replan_attempts
    if abort == "stop":
        first = veto_ticks[0]
        assert len(veto_ticks) == 1 and policy.stop_requested
        assert torch.equal(actions[first:], actions[first].expand_as(actions[first:]))
        policy.reset()
        assert not policy.stop_requested


def test_pause_resume_holds_then_executes_the_vetoed_chunk(piper_dataset, frames, tmp_path):
    policy, pre, post = guarded("act", piper_dataset, "fail", tmp_path, abort="pause_resume", pause_s=0.2)
    pause = policy.pause_ticks
    assert pause == 6  # 0.2 s at the guard's 30 fps
    seen = []
    check = policy.guard.check
    policy.guard.check = lambda chunk, previous=None: (seen.append(chunk.clone()), check(chunk, previous))[1]
    actions = run(policy, pre, post, frames, 60)
    vetoes = [r for r in records(policy) if r["verdict"] == "abort"]
    assert vetoes
    first = vetoes[0]
    t, offset = first["tick"], first["closure_offset"]
    assert torch.all(actions[t : t + pause, GRIPPER] == 100.0)  # hold open for the pause
    resumed = actions[t + pause : t + pause + offset + 1]
    judged = [c for c in seen if len(c) >= offset + 1]
    assert any(torch.allclose(resumed, c[: offset + 1], atol=1e-4) for c in judged)  # then the vetoed chunk
    assert t + pause + offset in executed_closures(actions)  # whose closure now executes (recorded outcome)
    assert "pause 6 ticks, then resume" in first["outcome"]


@pytest.mark.parametrize("p_fail", ["pass", "fail"])
def test_temporal_ensembling_still_gets_whole_chunks(p_fail, piper_dataset, frames, tmp_path):
    policy, pre, post = guarded("act_ensembling", piper_dataset, p_fail, tmp_path)
    ensembler = policy.base.temporal_ensembler
    shapes = []
    update = ensembler.update
    ensembler.update = lambda chunk: (shapes.append(tuple(chunk.shape)), update(chunk))[1]
    run(policy, pre, post, frames, 30)
    assert len(shapes) >= 20 and set(shapes) == {(1, 20, 7)}  # (B, chunk_size, A), every tick it ran
    assert records(policy)


def test_a_chunk_that_starts_closed_is_judged_as_a_closure_now(piper_dataset, frames, tmp_path):
    """A new Diffusion chunk that starts closed right after an open one: no chunk showed the closure ahead, but
    the guard is told the executed (open) action, so it judges a closure 0 steps ahead: a failing guard holds
    the gripper open, a passing one lets it close; the closure watchdog has nothing left to catch."""
    for kind, gripper_after in (("fail", 100.0), ("pass", None)):
        log = str(tmp_path / f"starts_closed_{kind}.jsonl")
        policy, pre, post = guarded("diffusion", piper_dataset, kind, tmp_path, decision_log=log)
        policy.reset()
        out = []
        for t in range(9):  # first chunk (8 steps) open, the second starts closed
            noise = OPEN if t < 8 else CLOSED
            out.append(post(policy.select_action(pre(dict(frames[t])), noise=noise))[0])
        decided = records(policy)
        assert [(r["tick"], r["closure_offset"], r["source"]) for r in decided][-1] == (8, 0, "plan")
        assert decided[-1]["p_fail"] is not None and not [r for r in decided if r["source"] == "watchdog"]
        if gripper_after is None:
            assert out[8][GRIPPER] < 50.0  # judged, passed, closed
        else:
            assert out[8][GRIPPER] == pytest.approx(gripper_after)


def test_a_fail_safe_veto_of_the_plan_is_the_plans_not_the_closure_watchdogs(piper_dataset, frames, tmp_path):
    """A guard that cannot judge any chunk (its grippers far outside the stored training range) vetoes each
    plan before any closure is found: the log says the plan's check vetoed it, so a closed-loop run does not
    count it as a closure that executed unchecked."""
    stats = piper_dataset.meta.stats["action"]
    action_range = {"min": [-1e6] * 7, "max": [1e6] * 7}
    action_range["min"][GRIPPER] = action_range["max"][GRIPPER] = 1e3  # no gripper value is ever accepted
    assert float(np.max(stats["max"])) < 1e3
    policy, pre, post = guarded(
        "diffusion", piper_dataset, "pass", tmp_path, guard_kwargs={"action_range": action_range}
    )
    actions = run(policy, pre, post, frames, 12, kind="diffusion")
    decided = records(policy)
    assert decided and all(r["fail_safe"] and r["closure_offset"] is None for r in decided)
    assert {r["source"] for r in decided} == {"plan"}
    assert not executed_closures(actions)


def test_guard_over_its_latency_budget_aborts_without_crashing(piper_dataset, frames, tmp_path):
    policy, pre, post = guarded(
        "act", piper_dataset, "pass", tmp_path, guard_kwargs={"latency_budget_ms": 1e-6}
    )
    actions = run(policy, pre, post, frames, 40)
    decided = records(policy)
    assert decided and all(r["fail_safe"] and r["verdict"] == "abort" for r in decided)
    assert "budget" in decided[0]["reason"]
    assert executed_closures(actions) == []


def test_refuses_a_guard_the_base_policy_cannot_feed(piper_dataset, tmp_path):
    base, pre, post = tiny_act(piper_dataset)
    wrist = "observation.images.wrist"
    stats = piper_dataset.meta.stats
    world_model = tiny_world_model(cameras=[TOP, wrist], action_names=PIPER_NAMES, stats=stats)
    guard = tiny_guard(world_model, "pass", piper_trigger(), **GUARD_TIMING)
    with pytest.raises(ValueError, match=r"lacks camera\(s\) \['observation.images.wrist'\]"):
        GuardedPolicy(base, guard, preprocessor=pre, postprocessor=post)
    world_model = tiny_world_model(cameras=[TOP], action_names=PIPER_NAMES, stats=stats)
    guard = tiny_guard(world_model, "pass", piper_trigger(), **GUARD_TIMING)
    renamed = [n.replace("joint6", "wrist_roll") for n in PIPER_NAMES]
    with pytest.raises(ValueError, match=r"lacks \['joint6.pos'\] and has \['wrist_roll.pos'\]"):
        GuardedPolicy(base, guard, preprocessor=pre, postprocessor=post, action_feature_names=renamed)
    with pytest.raises(ValueError, match="abort"):
        GuardedPolicy(base, guard, "retreat", preprocessor=pre, postprocessor=post)


def test_long_closed_loop_keeps_memory_and_latency_flat(piper_dataset, tmp_path):
    """3000 ticks of a closed loop (the camera shows the last executed pose) with a probe that passes some
    chunks and vetoes others (pause_resume, 3-tick pauses): every decision is logged, nothing grows."""
    import resource

    policy, pre, post = guarded(
        "act",
        piper_dataset,
        "mixed",
        tmp_path,
        abort="pause_resume",
        pause_s=0.1,
        guard_kwargs={"max_records": 50},
    )
    policy.reset()
    state = torch.zeros(7)
    rss = []
    for t in range(3000):
        image = torch.sigmoid(state[:3, None, None] / 20.0).expand(3, 32, 40).contiguous()  # (3, H, W)
        action = post(policy.select_action(pre({TOP: image, "observation.state": state})))[0]
        state = action.clone()
        if t in (500, 2999):
            rss.append(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)  # MiB
    decided = records(policy)
    verdicts = policy.guard.summary()["verdicts"]
    assert len(decided) == verdicts.get("pass", 0) + verdicts.get("abort", 0) + sum(
        r["source"] == "watchdog" for r in decided
    )
    assert len(decided) >= 100 and {"pass", "abort"} <= {r["verdict"] for r in decided}
    latency = np.array([r["latency_ms"] for r in decided if r["p_fail"] is not None])
    early, late = latency[: len(latency) // 2], latency[len(latency) // 2 :]
    assert np.median(late) < 2 * np.median(early) + 2.0
    assert rss[1] - rss[0] < 50, f"peak RSS grew {rss[1] - rss[0]:.0f} MiB over 2500 ticks"
    summary = policy.log.summary()
    assert summary["decisions"] == len(decided) and summary["max_latency_ms"] >= summary["mean_latency_ms"]


@pytest.mark.parametrize("arm", ["so100", "so101", "koch"])
def test_lerobot_arm_presets_hold_at_the_open_end(arm, tmp_path_factory, tmp_path):
    """Diffusion on an SO-100 / SO-101 / Koch layout (lerobot's six ``<motor>.pos`` actions, gripper 0..100 with
    0 = closed, opened to ~35 as teleoperated), its chunks closing 4 steps ahead: a failing guard's hold keeps
    the joints and opens the gripper to 100; a policy with another robot's actions is refused, naming the
    difference."""
    from lerobot_contactguard.robots import ROBOT_PRESETS
    from lerobot_contactguard.robots.trigger import GripperTrigger

    preset = ROBOT_PRESETS[arm]
    names = list(preset.action_names)
    gripper = names.index("gripper.pos")
    dataset = make_robot_dataset(
        tmp_path_factory.mktemp(arm) / "ds", names, {"top": (32, 40)}, gripper_open=35.0
    )
    base, pre, post = tiny_diffusion(dataset)
    world_model = tiny_world_model(cameras=[TOP], action_names=names, stats=dataset.meta.stats)
    guard = tiny_guard(world_model, "fail", GripperTrigger.from_preset(arm, names), **GUARD_TIMING)
    log = tmp_path / "log.jsonl"
    policy = GuardedPolicy(
        base, guard, "hold", preprocessor=pre, postprocessor=post, robot_preset=arm, decision_log=str(log)
    )
    noise = torch.zeros(1, 16, len(names))  # open 5 steps, then closed (clipped to the min-max range)
    noise[0, :5, gripper], noise[0, 5:, gripper] = 3.0, -3.0
    frames = frames_of(dataset, [TOP, "observation.state"])
    policy.reset()
    torch.manual_seed(123)
    actions = torch.stack(
        [post(policy.select_action(pre(dict(frames[t % len(frames)])), noise=noise))[0] for t in range(40)]
    )
    vetoes = [r for r in records(policy) if r["verdict"] == "abort" and r["tick"] > 0]
    assert vetoes, "the chunks must close the gripper for the test to mean anything"
    for t in {r["tick"] for r in vetoes}:
        assert actions[t, gripper] == pytest.approx(100.0, abs=1e-3)
        assert torch.allclose(actions[t, :gripper], actions[t - 1, :gripper], atol=1e-3)
    assert not (actions[:, gripper] < 15.0).any()  # never closed
    other = [n.replace("shoulder_pan", "base_yaw") for n in names]  # a guard and policy of another arm
    world_model = tiny_world_model(cameras=[TOP], action_names=other, stats=dataset.meta.stats)
    guard = tiny_guard(world_model, "fail", GripperTrigger.from_preset(arm, other), **GUARD_TIMING)
    with pytest.raises(ValueError, match=rf"those of the '{arm}' preset: .*lacks \['shoulder_pan.pos'\]"):
        GuardedPolicy(
            base, guard, preprocessor=pre, postprocessor=post, robot_preset=arm, action_feature_names=other
        )


def test_replan_runs_a_passing_candidate_that_closes_at_once(piper_dataset, frames, tmp_path):
    """The first closure is vetoed; the base policy's re-sample closes from its first step, which the guard (told
    the executed open action) judges as a closure now and passes: the candidate runs and closes at once, as a
    plan that starts closed would."""
    policy, pre, post = guarded("act", piper_dataset, "pass", tmp_path, abort="replan", replan_attempts=2)
    check, sample, vetoed = policy.guard.check, policy.adapter.sample, []

    def veto_first_pass(chunk, previous=None):
        decision = check(chunk, previous)
        is_open = previous is not None and previous[GRIPPER] > 60.0  # the executed gripper is open (armed)
        if decision.verdict == "pass" and is_open and not vetoed:
            vetoed.append(decision.tick)
            return dataclasses.replace(decision, verdict="abort", reason="vetoed by the test")
        return decision

    def closed_from_the_start(batch):
        chunk = sample(batch).clone()  # (1, T, A) normalised
        chunk[..., GRIPPER] = chunk[..., GRIPPER].min() - 1.0
        return chunk

    policy.guard.check, policy.adapter.sample = veto_first_pass, closed_from_the_start
    actions = run(policy, pre, post, frames, 30)
    decided = records(policy)
    print([(r["tick"], r["verdict"], r["source"], r["outcome"], r["closure_offset"]) for r in decided])
    veto = next(r for r in decided if r["verdict"] == "abort")
    assert [veto["tick"]] == vetoed
    candidate = next(r for r in decided if r["source"] == "replan")
    assert veto["outcome"] == "replan" and candidate["verdict"] == "pass" and candidate["closure_offset"] == 0
    tick = veto["tick"]
    assert actions[tick, GRIPPER] < 50.0 <= actions[tick - 1, GRIPPER]  # the candidate's closure ran at once
    assert not [r for r in decided if r["source"] == "watchdog"]  # covered by the candidate's pass
