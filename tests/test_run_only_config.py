"""The policy types that are run, never trained, through lerobot-train's own config: ``lerobot-train
--policy.type=contactguard_scripted`` (or ``contactguard_guarded``) stops with what to do instead."""

import draccus
import pytest
from lerobot.configs.train import TrainPipelineConfig

import lerobot_contactguard  # noqa: F401  (registers the policy types, as lerobot's plugin discovery does)


@pytest.mark.parametrize(
    ("policy_type", "advice"),
    [
        ("contactguard_scripted", "run it with lerobot-eval --env.type=contactguard_aloha"),
        ("contactguard_guarded", "then compose them with contactguard-compose"),
    ],
)
def test_lerobot_train_refuses_a_run_only_type_and_says_why(policy_type, advice):
    args = [f"--policy.type={policy_type}", "--dataset.repo_id=local/grasps", "--policy.push_to_hub=false"]
    cfg = draccus.parse(TrainPipelineConfig, args=args)
    with pytest.raises(NotImplementedError, match=f"{policy_type} is .*not trained: .*{advice}"):
        cfg.validate()  # what lerobot-train does first: it asks the policy for its optimiser preset
    policy = cfg.policy
    assert (policy.observation_delta_indices, policy.action_delta_indices, policy.reward_delta_indices) == (
        None,
        None,
        None,
    )  # one frame per batch item: lerobot's dataset loads no history or future for them
    assert policy.get_scheduler_preset() is None
