"""The scripted pick planner as a lerobot policy (``contactguard_scripted``): lerobot-eval runs the benchmark's
own episodes, and a guarded policy's vetoes (hold, resume, re-sample) carry the plan on where it was."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from helpers.closed_loop_guard import SCENE
from lerobot.configs import PreTrainedConfig
from lerobot.envs.utils import preprocess_observation
from lerobot.policies import get_policy_class, make_pre_post_processors

from lerobot_contactguard.evaluation.timeline import eval_successes
from lerobot_contactguard.robots.aloha_sim import GRIPPER_CLOSE_THRESHOLD
from lerobot_contactguard.sim.configuration_contactguard_scripted import ContactGuardScriptedConfig
from lerobot_contactguard.sim.episode import EpisodeRunner
from lerobot_contactguard.sim.gym_env import ContactGuardAlohaGymEnv
from lerobot_contactguard.sim.modeling_contactguard_scripted import (
    ContactGuardScriptedPolicy,
    save_scripted_policy,
)
from lerobot_contactguard.sim.outcome import OutcomeConfig
from lerobot_contactguard.sim.scripted_policy import RIGHT_GRIPPER

pytestmark = pytest.mark.slow

ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl"}


@pytest.fixture(scope="module")
def config():
    return ContactGuardScriptedConfig(scene=SCENE)


@pytest.fixture(scope="module")
def env():
    return ContactGuardAlohaGymEnv(SCENE, OutcomeConfig(), episode_length=250, judge_after_s=2.2)


def _batch(observation: dict) -> dict:
    """One env observation as lerobot-eval hands it to a policy (batch of one)."""
    pixels = {cam: image[None].copy() for cam, image in observation["pixels"].items()}  # (1, H, W, 3)
    rest = {key: value[None] for key, value in observation.items() if key != "pixels"}
    return preprocess_observation({"pixels": pixels, **rest})


def test_lerobot_eval_runs_the_benchmarks_own_episodes(tmp_path, config):
    """The saved directory under lerobot-eval: every episode's closure and outcome are those contactguard-sim
    records for the episode seed the env drew."""
    policy_dir = save_scripted_policy(config, tmp_path / "scripted")
    log = tmp_path / "eval" / "outcomes.jsonl"
    command = [
        sys.executable, "-m", "lerobot.scripts.lerobot_eval", f"--policy.path={policy_dir}",
        "--env.type=contactguard_aloha", "--env.episode_length=150", f"--env.outcome_log={log}",
        "--env.scene.image_height=16", "--env.scene.image_width=16", "--env.scene.cameras=[top]",
        "--eval.n_episodes=3", "--eval.batch_size=1", "--seed=7", f"--output_dir={tmp_path / 'eval'}",
    ]  # fmt: skip
    proc = subprocess.run(command, env=ENV, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert [r["seed"] for r in rows] == [7, 8, 9]
    assert eval_successes(info) == [r["success"] for r in rows]
    bench = EpisodeRunner(SCENE, config.planner, OutcomeConfig(), config.n_action_steps)
    for row in rows:
        record = bench.run(row["episode_seed"], distribution=config.perturbations)
        assert row["closure_frame"] == record.closure_frame and row["judged"]
        assert (row["success"], row["failure_kind"]) == (record.outcome.success, record.outcome.failure_kind)


def test_the_type_is_registered_and_loads_strictly(tmp_path, config):
    policy_dir = save_scripted_policy(config, tmp_path / "scripted")
    loaded_config = PreTrainedConfig.from_pretrained(policy_dir)
    assert isinstance(loaded_config, ContactGuardScriptedConfig) and loaded_config.scene == SCENE
    policy = get_policy_class("contactguard_scripted").from_pretrained(policy_dir, strict=True)
    assert isinstance(policy, ContactGuardScriptedPolicy)
    assert "observation.images.top" in policy.config.image_features  # what a guard around it reads
    pre, post = make_pre_post_processors(loaded_config, pretrained_path=str(policy_dir))
    action, state = torch.randn(1, 14), torch.randn(14)
    assert torch.equal(post(action), action)  # robot units in and out
    assert torch.equal(pre({"observation.state": state})["observation.state"][0], state)


@pytest.mark.parametrize(
    "changes, match",
    [({"n_action_steps": 0}, "n_action_steps=0"), ({"action_feature_names": ["a"]}, "action_feature_names")],
)
def test_config_names_the_bad_value(changes, match):
    with pytest.raises(ValueError, match=match):
        ContactGuardScriptedConfig(**changes)


def test_a_missing_environment_state_and_a_batch_of_two_are_named(config, env):
    policy = ContactGuardScriptedPolicy(config)
    observation, _ = env.reset(seed=0)
    batch = _batch(observation)
    with pytest.raises(KeyError, match=r"observation\.environment_state"):
        policy.select_action({k: v for k, v in batch.items() if k != "observation.environment_state"})
    doubled = {k: torch.cat([v, v]) for k, v in batch.items()}
    with pytest.raises(ValueError, match="batch_size=1"):
        policy.select_action(doubled)


def _run_until(policy, env, batch, frames):
    """Steps the env with the policy's actions until ``frames`` frames ran; returns (observation, batch, actions)."""
    actions = []
    for _ in range(frames):
        action = policy.select_action(batch)[0].numpy()
        observation, *_ = env.step(action)
        batch = _batch(observation)
        actions.append(action)
    return observation, batch, np.stack(actions)


def _closure_tick(plan: np.ndarray) -> int:
    return int(np.flatnonzero(plan[:, RIGHT_GRIPPER] < GRIPPER_CLOSE_THRESHOLD)[0])


def test_a_hold_resumes_at_the_vetoed_step(config, env):
    """``hold``: the veto replaces the step just handed out by the held pose, reset(); the next chunk starts
    again from that step (the plan's clock does not run while the arm is held)."""
    policy = ContactGuardScriptedPolicy(config)
    observation, _ = env.reset(seed=3)
    observation, batch, actions = _run_until(policy, env, _batch(observation), 24)
    policy.select_action(batch)  # step 24, vetoed: a hold runs instead
    for _ in range(3):  # held three ticks, the gripper open
        observation, *_ = env.step(actions[-1])
        batch = _batch(observation)
        policy.reset()
    resumed = np.stack([policy.select_action(batch)[0].numpy() for _ in range(10)])
    plan, blend = policy.planner.plan, config.planner.blend_frames
    assert _closure_tick(plan) > 24 and policy.samples == 0
    assert np.array_equal(
        resumed[blend:], plan[24 + blend : 34]
    )  # past the blend from the measured arm: the plan


def test_after_the_guarded_policy_ran_the_closure_itself_the_plan_goes_on_closed(config, env):
    """``pause_resume``: the guarded policy executes the vetoed chunk through its closure on its own, then
    reset(); the next chunk continues after the last step it ran: the gripper never opens again."""
    policy = ContactGuardScriptedPolicy(config)
    observation, _ = env.reset(seed=5)
    _run_until(policy, env, _batch(observation), 20)
    plan = policy.planner.plan
    closure = _closure_tick(plan)
    policy.reset()
    for step in range(20, closure + 3):  # the rest of the vetoed plan, through the closure and two ramp steps
        observation, *_ = env.step(plan[step])
    _, _, after = _run_until(policy, env, _batch(observation), 30)
    assert closure > 20 and np.array_equal(
        after[:, RIGHT_GRIPPER], plan[closure + 3 : closure + 33, RIGHT_GRIPPER]
    )


def test_a_direct_chunk_request_is_a_fresh_sample_from_the_measured_arm(config, env):
    """``replan`` asks the base policy for a new chunk: a new perturbation drawn from the episode seed and the
    sample count, the idle left arm left exactly where it was commanded."""
    policy = ContactGuardScriptedPolicy(config)
    observation, _ = env.reset(seed=1)
    batch = _batch(observation)
    _, batch, actions = _run_until(policy, env, batch, 20)
    planned = policy.planner.plan.copy()
    first = policy.predict_action_chunk(batch)[0].numpy()
    second = policy.predict_action_chunk(batch)[0].numpy()
    assert policy.samples == 2 and not np.allclose(first, second)
    assert not np.allclose(policy.planner.plan[: len(planned)][:5], planned[20:25])
    assert np.array_equal(first[:, :7], np.repeat(actions[:1, :7], len(first), axis=0))
    again = ContactGuardScriptedPolicy(config)  # the same draws in another process
    assert (
        again.config.perturbations.draw(int(batch["observation.environment_state"][0, 3]), 2)[1]
        == (policy.config.perturbations.draw(int(batch["observation.environment_state"][0, 3]), 2)[1])
    )
