"""ContactGuard online: rolling latent cache, decisions, short chunks, fail-safe verdicts, bad input."""

import json
import logging
import math

import numpy as np
import pytest
import torch
from helpers.tiny_guard import (
    ACTION_MEAN,
    ACTION_NAMES,
    ACTION_STD,
    CAMERAS,
    GRIPPERS,
    aloha_trigger,
    chunk,
    frames,
    tiny_guard,
    tiny_probe,
    tiny_world_model,
)

from lerobot_contactguard.guard import ContactGuard, GuardConfig, GuardMetadata
from lerobot_contactguard.probe import FailureProbe
from lerobot_contactguard.robots.trigger import GripperTrigger


@pytest.fixture(scope="module")
def world_model():
    return tiny_world_model()


@pytest.fixture(scope="module")
def probe(world_model):
    return tiny_probe(world_model)


@pytest.fixture
def guard(world_model, probe):
    return tiny_guard(world_model, probe)


@pytest.fixture
def rng():
    return np.random.default_rng(7)


@torch.inference_mode()
def reference_p_fail(world_model, probe, observations, actions, horizon=30):
    """P(fail) computed by hand: encode the last C frames, normalise with the stats the model was built
    with, roll out the first K actions, probe the last latent."""
    c = world_model.config.n_context
    latents = [
        world_model.encode(torch.stack([o[k] for k in CAMERAS])[None, None])[0, 0] for o in observations
    ]
    latents = ([latents[0]] * c + latents)[-c:]  # oldest repeated while fewer than C were seen
    normalised = (torch.from_numpy(actions[:horizon]).double() - ACTION_MEAN) / (ACTION_STD + 1e-8)
    z = world_model.rollout(torch.stack(latents)[None], normalised.float()[None])[:, -1]
    return float(probe.predict_proba(z.double().numpy())[0])


# ----- decisions ---------------------------------------------------------------------------------------------
def test_p_fail_is_the_rollout_of_the_last_c_frames_under_the_first_k_actions(guard, world_model, probe, rng):
    observations = frames(rng, 5)
    for obs in observations:
        guard.observe(obs)
    actions = chunk("failure", closure=12, length=60)
    decision = guard.check(actions)
    assert decision.p_fail == pytest.approx(
        reference_p_fail(world_model, probe, observations, actions), abs=1e-6
    )
    assert (decision.tick, decision.closure_offset, decision.tau) == (4, 12, probe.tau)
    assert not decision.padded and not decision.fail_safe
    assert decision.latency_ms > 0


def test_context_repeats_the_oldest_latent_until_c_frames_were_seen(guard, world_model, probe, rng):
    observations = frames(rng, 2)
    actions = chunk("success")
    for n, obs in enumerate(observations, start=1):
        guard.observe(obs)
        decision = guard.check(actions)
        assert decision.p_fail == pytest.approx(
            reference_p_fail(world_model, probe, observations[:n], actions), abs=1e-6
        )
        assert f"context padded ({n} of 3 frames seen)" in decision.reason


def test_the_probe_families_give_pass_and_abort(guard, probe, rng):
    for obs in frames(rng, 3):
        guard.observe(obs)
    passed, aborted = guard.check(chunk("success", seed=11)), guard.check(chunk("failure", seed=12))
    assert passed.verdict == "pass" and passed.p_fail <= probe.tau
    assert aborted.verdict == "abort" and aborted.p_fail > probe.tau
    assert "P(fail)=" in aborted.reason and "> tau" in aborted.reason


def test_closures_beyond_k_pre_or_absent_are_not_scored(guard, rng):
    guard.observe(frames(rng)[0])
    not_yet = guard.check(chunk("failure", closure=16))
    at_anchor = guard.check(chunk("failure", closure=15))
    no_closure = guard.check(chunk("failure", closure=None))
    assert (not_yet.verdict, not_yet.closure_offset, not_yet.p_fail) == ("not_yet", 16, None)
    assert (at_anchor.verdict, at_anchor.closure_offset) == ("abort", 15)
    assert (no_closure.verdict, no_closure.closure_offset, no_closure.p_fail) == ("no_closure", None, None)


def test_a_chunk_that_starts_closed_has_no_closure_to_guard(guard, rng):
    guard.observe(frames(rng)[0])
    assert guard.check(chunk("failure", closure=0)).verdict == "no_closure"


def test_a_chunk_that_starts_closed_after_an_open_action_closes_now(guard, rng):
    """Given the action executed last (gripper open), a chunk whose first step is closed is a closure 0 steps
    ahead, scored like any other; with a closed last action it is no closure."""
    guard.observe(frames(rng)[0])
    actions = chunk("failure")
    offset = guard.trigger.first_closure(actions)
    rest = actions[offset:]  # starts with the closing step
    opened = actions[offset - 1]
    decision = guard.check(rest, previous=opened)
    assert (decision.closure_offset, decision.verdict) == (0, "abort") and decision.p_fail is not None
    assert guard.check(rest, previous=rest[0]).verdict == "no_closure"
    assert guard.check(rest).verdict == "no_closure"


def test_each_frame_is_encoded_once(guard, world_model, rng):
    calls = []
    handle = world_model.encoder.register_forward_hook(lambda module, args, out: calls.append(args[0].shape))
    try:
        for obs in frames(rng, 4):
            guard.observe(obs)
            for kind in ("success", "failure", "success"):
                guard.check(chunk(kind))
    finally:
        handle.remove()
    assert calls == [torch.Size([1, 3, 3, 32, 32])] * 4  # one (N=1, V=3) call per tick, none per check


# ----- chunks shorter or longer than K -----------------------------------------------------------------------
def test_a_short_chunk_holds_its_last_action_and_says_so(guard, rng):
    guard.observe(frames(rng)[0])
    full = chunk("failure", length=30)
    held = full.copy()
    held[20:] = full[19]
    short, explicit = guard.check(full[:20]), guard.check(held)
    assert short.padded and not explicit.padded
    assert short.p_fail == pytest.approx(explicit.p_fail, abs=1e-7)
    assert "chunk of 20 < K=30 steps, last action held" in short.reason


def test_only_the_first_k_actions_are_rolled_out(guard, rng):
    guard.observe(frames(rng)[0])
    actions = chunk("success", length=80)
    altered = actions.copy()
    altered[30:, :6] += 5.0  # beyond K: must not matter
    assert guard.check(actions).p_fail == guard.check(altered).p_fail
    altered[29, :6] += 5.0  # the K-th action: must matter
    assert guard.check(altered).p_fail != guard.check(actions).p_fail


def test_the_chunk_is_normalised_with_the_world_models_stats(guard, world_model, probe, rng):
    observations = frames(rng, 1)
    guard.observe(observations[0])
    actions = chunk("failure")
    batched = torch.from_numpy(actions)[None]  # (1, T, A), as a policy returns it
    decision = guard.check(batched)
    assert decision.p_fail == pytest.approx(
        reference_p_fail(world_model, probe, observations, actions), abs=1e-6
    )


# ----- observations ------------------------------------------------------------------------------------------
def test_robot_style_uint8_frames_equal_float_frames(world_model, probe, rng):
    images = {key: rng.integers(0, 256, size=(32, 32, 3), dtype=np.uint8) for key in CAMERAS}
    robot_obs = {key.removeprefix("observation.images."): image for key, image in images.items()}
    policy_obs = {
        key: torch.from_numpy(image).permute(2, 0, 1)[None].float() / 255 for key, image in images.items()
    }
    decisions = []
    for obs in (robot_obs, policy_obs):
        guard = tiny_guard(world_model, probe)
        guard.observe(obs)
        decisions.append(guard.check(chunk("failure")))
    assert decisions[0].p_fail == pytest.approx(decisions[1].p_fail, abs=1e-6)


def test_views_of_different_sizes_are_resized(guard, rng):
    obs = frames(rng)[0]
    obs[CAMERAS[0]] = torch.rand(3, 48, 64)
    guard.observe(obs)
    decision = guard.check(chunk("failure"))
    assert not decision.fail_safe and decision.p_fail is not None


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda o: o.pop(CAMERAS[1]), "lacks camera 'observation.images.left_wrist'"),
        (lambda o: o.update({CAMERAS[0]: torch.rand(2, 3, 32, 32)}), "(2, 3, 32, 32)"),
        (lambda o: o.update({CAMERAS[0]: 255 * torch.rand(3, 32, 32)}), "must be in [0, 1]"),
        (lambda o: o.update({CAMERAS[2]: np.zeros((3, 32, 32), np.uint8)}), "must be (H, W, 3)"),
        (lambda o: o.update({CAMERAS[0]: torch.full((3, 32, 32), float("nan"))}), "NaN"),
    ],
)
def test_a_bad_observation_makes_the_next_decision_fail_safe(guard, rng, caplog, edit, message):
    good, bad = frames(rng, 2)
    guard.observe(good)
    edit(bad)
    with caplog.at_level(logging.WARNING, logger="lerobot_contactguard.guard"):
        guard.observe(bad)  # must not raise
        decision = guard.check(chunk("success"))
    assert (decision.verdict, decision.fail_safe, decision.closure_offset) == ("abort", True, 10)
    assert message in decision.reason and "tick 1" in decision.reason
    assert message in caplog.text
    guard.observe(good)  # recovers with a fresh history
    recovered = guard.check(chunk("success"))
    assert recovered.verdict == "pass" and "context padded (1 of 3" in recovered.reason


# ----- fail-safe ---------------------------------------------------------------------------------------------
def test_no_observation_since_reset_is_fail_safe(guard, rng):
    guard.observe(frames(rng)[0])
    guard.reset()
    decision = guard.check(chunk("success"))
    assert (decision.verdict, decision.fail_safe, decision.tick) == ("abort", True, -1)
    assert "no observation since reset()" in decision.reason


def test_a_chunk_of_the_wrong_action_size_is_fail_safe_and_named(guard, rng, caplog):
    guard.observe(frames(rng)[0])
    with caplog.at_level(logging.WARNING, logger="lerobot_contactguard.guard"):
        decision = guard.check(np.ones((40, 7), np.float32))
    assert decision.verdict == "abort" and decision.fail_safe
    assert "got shape (40, 7)" in decision.reason and "A=14" in decision.reason
    assert "got shape (40, 7)" in caplog.text


def test_a_nan_prediction_is_fail_safe(guard, rng):
    guard.observe(frames(rng)[0])
    actions = chunk("success")
    actions[3, 0] = np.nan
    decision = guard.check(actions)
    assert (decision.verdict, decision.fail_safe, decision.p_fail) == ("abort", True, None)
    assert "1 non-finite values (NaN/inf) at steps [3], actions ['left_waist.pos']" in decision.reason


def test_a_decision_over_the_latency_budget_gets_the_fail_safe_verdict(world_model, probe, rng):
    guard = tiny_guard(world_model, probe, latency_budget_ms=1e-3)
    guard.observe(frames(rng)[0])
    decision = guard.check(chunk("success"))
    assert (decision.verdict, decision.fail_safe) == ("abort", True)
    assert decision.p_fail is not None and decision.p_fail <= probe.tau  # the score is kept in the record
    assert "> budget 0.001 ms" in decision.reason
    assert guard.check(chunk("success", closure=None)).verdict == "no_closure"  # unscored: no budget


def test_fail_safe_pass_is_configurable(world_model, probe):
    guard = tiny_guard(world_model, probe, fail_safe_verdict="pass")
    decision = guard.check(chunk("failure"))
    assert (decision.verdict, decision.fail_safe) == ("pass", True)


def test_a_failing_record_callback_does_not_reach_the_control_loop(world_model, probe, rng, caplog):
    def broken(decision):
        raise OSError("disk full")

    guard = tiny_guard(world_model, probe, on_decision=broken)
    guard.observe(frames(rng)[0])
    with caplog.at_level(logging.WARNING, logger="lerobot_contactguard.guard"):
        assert guard.check(chunk("failure")).verdict == "abort"
    assert "disk full" in caplog.text


# ----- records -----------------------------------------------------------------------------------------------
def test_records_are_bounded_and_the_summary_counts_every_decision(world_model, probe, rng):
    seen = []
    guard = tiny_guard(world_model, probe, max_records=4, on_decision=seen.append)
    for tick, obs in enumerate(frames(rng, 10)):
        guard.observe(obs)
        guard.check(chunk("failure" if tick % 2 else "success", closure=None if tick == 9 else 10))
    assert [d.tick for d in guard.records] == [6, 7, 8, 9]
    assert len(seen) == 10 and seen[-1] is guard.records[-1]
    assert len(guard._history) == 3  # the latent cache stays at C
    summary = guard.summary()
    assert summary["decisions"] == 10 and summary["scored"] == 9
    assert summary["verdicts"] == {"pass": 5, "abort": 4, "no_closure": 1}
    assert 0 < summary["mean_latency_ms"] <= summary["max_latency_ms"]
    record = seen[0].to_dict()
    assert record["verdict"] == "pass" and {"tick", "p_fail", "latency_ms", "reason"} <= set(record)
    guard.reset()  # a new episode keeps the run's records and counts
    assert guard.summary()["decisions"] == 10 and len(guard.records) == 4


# ----- construction ------------------------------------------------------------------------------------------
def test_a_probe_of_another_world_model_is_refused(probe):
    other = tiny_world_model(seed=1)
    with pytest.raises(ValueError, match="probe was fit on world model") as info:
        tiny_guard(other, probe)
    assert other.fingerprint() in str(info.value) and probe.metadata["world_model_fingerprint"] in str(
        info.value
    )


def test_a_probe_trained_at_another_anchor_is_refused(world_model, probe):
    with pytest.raises(ValueError, match="trained at k_pre=15, the guard is set to 10"):
        tiny_guard(world_model, probe, k_pre=10)


def test_a_trigger_for_other_action_names_is_refused(world_model, probe):
    trigger = GripperTrigger((6,), 0.5, gripper_names=("gripper.pos",))
    with pytest.raises(ValueError, match=r"grippers \['gripper.pos'\] at dimensions \[6\]"):
        ContactGuard(world_model, probe, trigger, fps=50)
    with pytest.raises(ValueError, match=r"dimensions \[20\] are out of range"):
        ContactGuard(world_model, probe, GripperTrigger((20,), 0.5), fps=50)


def test_a_world_model_without_action_names_is_refused(probe):
    world_model = tiny_world_model()
    world_model.config.action_feature_names = None
    with pytest.raises(ValueError, match="action_feature_names is None"):
        ContactGuard(world_model, probe, aloha_trigger(), fps=50)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"fps": 0}, "`fps` must be a positive number"),
        ({"fps": 50, "k_pre": 15, "horizon": 15}, "`horizon` \\(K\\) must be an integer > k_pre=15"),
        ({"fps": 50, "k_pre": -1}, "`k_pre` must be an integer >= 0"),
        ({"fps": 50, "fail_safe_verdict": "hold"}, "`fail_safe_verdict` must be one of"),
        ({"fps": 50, "latency_budget_ms": 0}, "`latency_budget_ms` must be > 0"),
    ],
)
def test_guard_config_names_the_bad_value(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GuardConfig(**kwargs)


def test_guard_metadata_is_validated():
    with pytest.raises(ValueError, match=r"`offline_metrics\['auc'\]` must be a finite number"):
        GuardMetadata(offline_metrics={"auc": math.nan})
    with pytest.raises(ValueError, match=r"Unknown guard metadata keys \['steps'\]"):
        GuardMetadata.from_dict({"steps": 10})


def test_action_names_and_cameras_come_from_the_world_model(guard):
    assert guard.camera_keys == CAMERAS and guard.action_names == ACTION_NAMES


def test_check_compatible_names_missing_cameras_and_differing_actions(guard):
    guard.check_compatible(["top", "left_wrist", "observation.images.right_wrist"], ACTION_NAMES)
    renamed = [*ACTION_NAMES[:6], "left_claw.pos", *ACTION_NAMES[7:]]
    with pytest.raises(
        ValueError, match=r"The input lacks camera\(s\) \['observation\.images\.right_wrist'\]"
    ):
        guard.check_compatible(CAMERAS[:2], ACTION_NAMES)
    with pytest.raises(ValueError, match=r"lacks \['left_gripper\.pos'\] and has \['left_claw\.pos'\]"):
        guard.check_compatible(CAMERAS, renamed, whose="The robot")
    with pytest.raises(ValueError, match="same names, other order"):
        guard.check_compatible(CAMERAS, ACTION_NAMES[::-1])
    with pytest.raises(ValueError, match=r"The input has 13 action values .*, the guard's world model 14"):
        guard.check_compatible(CAMERAS, ACTION_NAMES[:13])


# ----- a world model with state ------------------------------------------------------------------------------
def normalised(x: np.ndarray) -> torch.Tensor:
    """Robot units -> the tiny world model's normalised space, by hand (actions and state share stats)."""
    return ((torch.from_numpy(x).double() - ACTION_MEAN) / (ACTION_STD + 1e-8)).float()


def test_a_state_world_model_rolls_out_the_normalised_state_history(rng):
    world_model = tiny_world_model(use_state=True)
    features, labels = rng.normal(size=(20, 16)), np.arange(20) % 2
    probe = FailureProbe(metadata={"world_model_fingerprint": world_model.fingerprint()}).fit(
        features, labels
    )
    guard = tiny_guard(world_model, probe)
    observations = frames(rng, 2)
    states = [rng.normal(size=14).astype(np.float32) for _ in observations]
    for obs, state in zip(observations, states, strict=True):
        guard.observe({**obs, "observation.state": state})
    actions = chunk("failure")
    with torch.inference_mode():
        latents = [
            world_model.encode(torch.stack([o[k] for k in CAMERAS])[None, None])[0, 0] for o in observations
        ]
        context = torch.stack(latents[:1] + latents)[None]  # (1, C, D): the oldest repeated
        state = torch.stack([normalised(s) for s in states[:1] + states])[None]  # (1, C, S)
        z = world_model.rollout(context, normalised(actions[:30])[None], state)[:, -1]
    expected = float(guard.probe.predict_proba(z.double().numpy())[0])
    assert guard.check(actions).p_fail == pytest.approx(expected, abs=1e-6)
    guard.observe(observations[0])  # no state
    decision = guard.check(actions)
    assert decision.fail_safe and "lacks 'observation.state'" in decision.reason


# ----- inference paths (world_model.fast) -------------------------------------------------------------------
def test_an_approximate_path_round_trips_through_save_and_from_pretrained(world_model, probe, rng, tmp_path):
    approximate = tiny_guard(world_model, probe, encode_path="int8", rollout_path="bf16")
    assert approximate.active_paths == {"encode": "int8", "rollout": "bf16"}
    root = approximate.save_pretrained(tmp_path / "g")
    info = json.loads((root / "guard.json").read_text())
    assert (info["encode_path"], info["rollout_path"]) == ("int8", "bf16")
    loaded = ContactGuard.from_pretrained(root)
    assert loaded.config == approximate.config and loaded.active_paths == approximate.active_paths
    exact = ContactGuard.from_pretrained(root, encode_path="fp32", rollout_path="fp32")  # deployment override
    assert exact.active_paths == {"encode": "fp32", "rollout": "fp32"}
    observations, actions = frames(rng, 3), chunk("success", closure=10)
    p_fail = {}
    for name, guard in (("approximate", loaded), ("exact", exact)):
        for observation in observations:
            guard.observe(observation)
        p_fail[name] = guard.check(actions).p_fail
    assert p_fail["exact"] == pytest.approx(
        reference_p_fail(world_model, probe, observations, actions), abs=1e-6
    )  # the same tolerance as the in-memory guard against this reference
    assert p_fail["approximate"] == pytest.approx(p_fail["exact"], abs=0.1)


def test_a_guard_json_without_paths_loads_the_exact_ones(world_model, probe, tmp_path):
    root = tiny_guard(world_model, probe).save_pretrained(tmp_path / "g")
    info = json.loads((root / "guard.json").read_text())
    del info["encode_path"], info["rollout_path"]  # written before the paths existed
    (root / "guard.json").write_text(json.dumps(info))
    guard = ContactGuard.from_pretrained(root)
    assert (guard.config.encode_path, guard.config.rollout_path) == ("fp32", "fp32")


def test_a_path_whose_dependency_is_missing_falls_back_at_load(
    world_model, probe, rng, tmp_path, monkeypatch, caplog
):
    from lerobot_contactguard.world_model import fast

    def no_compiler(*args, **kwargs):
        raise RuntimeError("no C++ compiler")

    monkeypatch.setattr(fast, "_load_or_compile_step", no_compiler)
    root = tiny_guard(world_model, probe, rollout_path="compiled").save_pretrained(tmp_path / "g")
    with caplog.at_level(logging.WARNING):
        guard = ContactGuard.from_pretrained(root)
    assert guard.config.rollout_path == "compiled" and guard.active_paths["rollout"] == "fp32"
    assert "rollout_path='compiled' is unavailable here" in caplog.text
    observations, actions = frames(rng, 3), chunk("failure", closure=10)
    for observation in observations:
        guard.observe(observation)
    decision = guard.check(actions)
    assert not decision.fail_safe
    assert decision.p_fail == pytest.approx(
        reference_p_fail(world_model, probe, observations, actions), abs=1e-6
    )  # the fp32 path, within the tolerance of the in-memory guard against this reference


def test_guard_config_names_an_unknown_path():
    with pytest.raises(ValueError, match="`encode_path` must be one of"):
        GuardConfig(fps=30, encode_path="fp8")


# ----- non-finite and out-of-range input (issue 13, cases 8 and 9) ----------------------------------------------
def _nan_everywhere(actions):
    actions[:] = np.nan


def _nan_grippers(actions):
    actions[:, [6, 13]] = np.nan


def _inf_without_closure(actions):
    actions[:, [6, 13]] = 1.0  # no closure at all
    actions[20, 2] = np.inf


@pytest.mark.parametrize("spoil", [_nan_everywhere, _nan_grippers, _inf_without_closure])
def test_every_non_finite_chunk_gets_the_fail_safe_verdict(guard, rng, spoil):
    guard.observe(frames(rng)[0])
    actions = chunk("success")
    spoil(actions)
    decision = guard.check(torch.from_numpy(actions))  # a real tensor, as a policy hands it over
    assert (decision.verdict, decision.fail_safe, decision.p_fail) == ("abort", True, None)
    assert "non-finite values (NaN/inf)" in decision.reason
    assert guard.summary()["fail_safe"] == {"non_finite": 1}


@pytest.mark.parametrize(
    ("convert", "name"),
    [
        (lambda a: (a - ACTION_MEAN) / ACTION_STD, "normalised units"),
        (lambda a: np.concatenate([a[:, :6], 100 * a[:, 6:7], a[:, 7:]], axis=1), "gripper x 100"),
    ],
)
def test_a_chunk_in_other_units_is_fail_safe_not_a_confident_verdict(world_model, probe, rng, convert, name):
    training = np.concatenate([chunk(kind, seed=i) for i, kind in enumerate(["success", "failure"] * 4)])
    action_range = {"min": training.min(axis=0).tolist(), "max": training.max(axis=0).tolist()}
    guard = tiny_guard(world_model, probe, action_range=action_range)
    guard.observe(frames(rng)[0])
    assert not guard.check(chunk("success")).fail_safe  # robot units pass the check
    decision = guard.check(convert(chunk("success")).astype(np.float32))
    assert (decision.verdict, decision.fail_safe, decision.closure_offset) == ("abort", True, None), name
    assert "far outside the training action range" in decision.reason and "robot units" in decision.reason
    assert guard.summary()["fail_safe"] == {"out_of_range": 1}


def test_an_arm_joint_outside_the_training_range_is_fail_safe_only_for_a_closure_it_judges(
    world_model, probe, rng
):
    """A pose the training chunks never had leaves the closure search sound: a chunk that closes beyond k_pre or
    never is not vetoed, the closure the guard is to judge gets the fail-safe verdict at its offset; grippers in
    other units make the search itself unsound, so they are fail-safe with no closure in sight."""
    training = np.concatenate([chunk(kind, seed=i) for i, kind in enumerate(["success", "failure"] * 4)])
    action_range = {"min": training.min(axis=0).tolist(), "max": training.max(axis=0).tolist()}
    guard = tiny_guard(world_model, probe, action_range=action_range)
    guard.observe(frames(rng)[0])
    span = training[:, 0].max() - training[:, 0].min()

    def far_waist(closure):
        actions = chunk("success", closure=closure)
        actions[:, 0] = training[:, 0].min() - 2 * span  # 'left_waist.pos', an arm joint
        return actions

    assert guard.check(far_waist(None)).verdict == "no_closure"
    assert guard.check(far_waist(20)).verdict == "not_yet"
    decision = guard.check(far_waist(10))
    assert (decision.verdict, decision.fail_safe, decision.closure_offset) == ("abort", True, 10)
    assert (
        "'left_waist.pos'" in decision.reason and "far outside the training action range" in decision.reason
    )
    scaled = chunk("success", closure=None)
    scaled[:, GRIPPERS] *= 100
    decision = guard.check(scaled)
    assert (decision.verdict, decision.fail_safe, decision.closure_offset) == ("abort", True, None)
    assert guard.summary()["fail_safe"] == {"out_of_range": 2}


def test_an_action_constant_in_training_accepts_float_noise_only(world_model, probe, rng):
    """An idle arm's joint was exactly 0 in every training frame: a re-plan from the measured pose (1e-7 off)
    is judged, a value 0.01 off is not (the slack is RANGE_FLOOR, not 0)."""
    training = np.concatenate([chunk(kind, seed=i) for i, kind in enumerate(["success", "failure"] * 4)])
    training[:, 0] = 0.0
    action_range = {"min": training.min(axis=0).tolist(), "max": training.max(axis=0).tolist()}
    guard = tiny_guard(world_model, probe, action_range=action_range)
    guard.observe(frames(rng)[0])
    actions = chunk("success")
    actions[:, 0] = 1e-7
    assert not guard.check(actions).fail_safe
    actions[:, 0] = 0.01
    decision = guard.check(actions)
    assert decision.fail_safe and "'left_waist.pos' = 0.01" in decision.reason


def test_without_a_stored_range_the_world_models_stats_bound_the_chunk(guard, rng):
    guard.observe(frames(rng)[0])
    actions = chunk("success")
    actions[:, 6] *= 100  # a gripper in percent where the world model was trained on 0..1
    decision = guard.check(actions)
    assert decision.fail_safe and "'left_gripper.pos' = 100" in decision.reason


def test_a_frame_of_another_size_than_the_training_frames_is_fail_safe(world_model, probe, rng):
    guard = tiny_guard(world_model, probe, frame_shapes={key: [32, 32] for key in CAMERAS})
    observation = frames(rng)[0]
    observation[CAMERAS[1]] = torch.rand(3, 64, 48)
    guard.observe(observation)
    decision = guard.check(chunk("success"))
    assert (
        decision.fail_safe
        and "frame is 64x48 (H x W), the world model was trained on 32x32" in decision.reason
    )
    assert guard.summary()["fail_safe"] == {"no_observation": 1}
    nan_frame = frames(rng)[0]
    nan_frame[CAMERAS[0]][0, 0, 0] = float("nan")
    guard.observe(nan_frame)
    assert "NaN or infinite" in guard.check(chunk("success")).reason


def test_a_bad_action_range_is_refused(world_model, probe):
    with pytest.raises(ValueError, match="`action_range` has 3 / 3 values, the actions are 14"):
        tiny_guard(world_model, probe, action_range={"min": [0, 0, 0], "max": [1, 1, 1]})
    with pytest.raises(ValueError, match="frame_shapes"):
        tiny_guard(world_model, probe, frame_shapes={"observation.images.front": [32, 32]})
