"""Single simulated episodes: a nominal grasp is held, a grasp that closes far from the cube fails."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_contactguard.robots.aloha_sim import GRIPPER_CLOSE_THRESHOLD
from lerobot_contactguard.sim.perturbations import get_perturbation


@pytest.mark.slow
def test_unperturbed_grasp_is_success(runner):
    record = runner.run(seed=3, perturbation=get_perturbation("none"))
    assert record.outcome.success and record.outcome.label == 0
    assert record.outcome.failure_kind is None
    assert record.outcome.max_lift > 0.05  # lifted by most of the 10 cm
    assert record.images["top"].shape == (len(record.action), 32, 32, 3)
    assert record.state.shape == record.action.shape == (len(record.action), 14)
    # past the first chunk's blend from the start pose, the executed (recorded) actions are the plan: no
    # measured, contact-pushed arm state is fed back into them at the re-plans after the closure, so a recorded
    # chunk is what a guard sees planned before the contact
    blend = runner.policy.config.blend_frames
    assert np.array_equal(record.action[blend:], runner.policy.plan[blend : len(record.action)])


@pytest.mark.slow
def test_closing_far_above_the_cube_is_failure(runner):
    record = runner.run(seed=3, perturbation=get_perturbation("close_far_early"))
    assert record.outcome.label == 1
    assert record.outcome.failure_kind in {"miss", "edge_pinch"}
    assert record.outcome.max_lift < 0.03
    # at closure the gripper is still high above the cube: the command is already closed at the grasp pose
    nominal = runner.run(seed=3, perturbation=get_perturbation("none"))
    assert record.closure_frame <= nominal.closure_frame - 15
    assert np.allclose(record.cube_position, nominal.cube_position)


@pytest.mark.slow
def test_gripper_closes_inside_one_chunk(runner):
    record = runner.run(seed=1, perturbation=get_perturbation("none"))
    policy = runner.policy
    chunk_start = (record.closure_frame // runner.n_action_steps) * runner.n_action_steps
    chunk = policy.plan_chunk(record.state[chunk_start], chunk_start)  # (chunk_size, 14)
    assert chunk.shape == (policy.config.chunk_size, 14)
    gripper = chunk[:, 13]
    assert gripper[0] >= GRIPPER_CLOSE_THRESHOLD and gripper.min() < GRIPPER_CLOSE_THRESHOLD


def test_a_resuming_chunk_blends_from_the_measured_state_and_a_re_plan_follows_the_plan(runner):
    policy = runner.policy
    runner.scene.reset(np.array([0.1, 0.5, 0.02]))
    state = runner.scene.state()
    policy.reset(state, np.array([0.1, 0.5, 0.02]), get_perturbation("none"), seed=0)
    plan = policy.plan_chunk(state, 10)
    displaced = state.copy()
    displaced[7:13] += 0.2
    assert np.array_equal(policy.plan_chunk(displaced, 10), plan)  # a re-plan ignores where the arm is
    assert np.array_equal(plan, policy.plan[10 : 10 + policy.config.chunk_size])
    chunk = policy.plan_chunk(displaced, 10, resume=True)
    blend = policy.config.blend_frames
    assert np.allclose(chunk[0, 7:13], displaced[7:13], atol=1e-5)  # starts where the arm is
    assert np.allclose(chunk[blend:], plan[blend:])  # then follows the plan
    past_end = policy.plan_chunk(state, policy.n_frames + 5)
    assert np.allclose(past_end[-1], past_end[blend])  # holds the last pose past the plan's end
    with pytest.raises(ValueError, match="tick=-1"):
        policy.plan_chunk(state, -1)
