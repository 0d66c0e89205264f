"""BasePolicyAdapter on real tiny lerobot policies: the chunks each policy plans inside its own select_action,
Diffusion's full horizon, ACT's queue and temporal ensembling; loading a base policy directory strictly and
naming its actions."""

import json

import pytest
import torch
from guarded.builders import PIPER_NAMES, TOP, frames_of, save_base_policy, tiny_act, tiny_diffusion
from safetensors.torch import load_file, save_file

from lerobot_contactguard.guarded.base_policies import BasePolicyAdapter, base_action_names, load_base_policy

A = len(PIPER_NAMES)


@pytest.fixture(scope="module")
def frames(piper_dataset):
    return frames_of(piper_dataset, [TOP, "observation.state"])


def drive(policy, preprocessor, frames, ticks):
    """Runs ``ticks`` of the policy's own select_action under an adapter; returns the adapter, the executed
    actions (ticks, A) normalised and, per planned chunk, (tick, chunk (1, T, A), its full horizon)."""
    planned, tick = [], 0

    def on_chunk(chunk, batch):
        planned.append((tick, chunk, adapter.full_horizon(chunk)))

    adapter = BasePolicyAdapter(policy, on_chunk)
    torch.manual_seed(0)
    executed = []
    for tick in range(ticks):
        executed.append(policy.select_action(preprocessor(dict(frames[tick % len(frames)])))[0])  # (A,)
    return adapter, torch.stack(executed), planned


def test_diffusion_chunks_are_queued_unchanged_and_extend_to_the_full_horizon(piper_dataset, frames):
    policy, pre, _ = tiny_diffusion(piper_dataset)  # n_obs_steps 2, horizon 16, n_action_steps 8
    adapter, executed, planned = drive(policy, pre, frames, ticks=9)
    assert [tick for tick, _, _ in planned] == [0, 8]  # a chunk each n_action_steps, in select_action
    for tick, chunk, full in planned:
        assert chunk.shape == (1, 8, A) and full.shape == (1, 16 - 2 + 1, A)
        torch.testing.assert_close(full[:, :8], chunk, rtol=0, atol=0)  # the horizon extends the chunk
        torch.testing.assert_close(executed[tick : tick + 8], chunk[0, : len(executed) - tick])
    assert not adapter.ensembling and adapter.executed_steps(8) == 8 and adapter.remaining_end(15, 8) == 8


def test_a_diffusion_sample_reads_this_ticks_queues_and_is_no_plan(piper_dataset, frames):
    policy, pre, _ = tiny_diffusion(piper_dataset)
    adapter, _, planned = drive(policy, pre, frames, ticks=3)
    batch = pre(dict(frames[2]))  # has no stacked-images key: the adapter adds the one select_action made
    candidate = adapter.sample(batch)
    assert candidate.shape == (1, 8, A) and len(planned) == 1
    assert adapter.full_horizon(candidate).shape == (1, 15, A)
    adapter.reset()
    with pytest.raises(KeyError):  # without it Diffusion has no images to condition on
        adapter.sample(batch)


def test_act_with_a_queue_executes_n_action_steps_of_each_chunk(piper_dataset, frames):
    policy, pre, _ = tiny_act(piper_dataset, n_action_steps=5)  # chunk_size 20
    adapter, executed, planned = drive(policy, pre, frames, ticks=10)
    assert [tick for tick, _, _ in planned] == [0, 5]
    for tick, chunk, full in planned:
        assert full is chunk and chunk.shape == (1, 20, A)  # an ACT chunk is its whole horizon
        torch.testing.assert_close(executed[tick : tick + 5], chunk[0, :5])
    assert adapter.executed_steps(20) == 5 and adapter.remaining_end(20, 5) == 5


def test_act_with_temporal_ensembling_plans_every_tick_and_executes_one_step(piper_dataset, frames):
    policy, pre, _ = tiny_act(piper_dataset, temporal_ensemble_coeff=0.01, n_action_steps=1)
    adapter, executed, planned = drive(policy, pre, frames, ticks=4)
    assert adapter.ensembling and [tick for tick, _, _ in planned] == [0, 1, 2, 3]
    assert all(chunk.shape == (1, 20, A) for _, chunk, _ in planned)
    torch.testing.assert_close(executed[0], planned[0][1][0, 0])  # the first blend is the first chunk's
    assert not torch.allclose(executed[1], planned[1][1][0, 0])  # later ones blend older chunks in
    assert adapter.executed_steps(20) == 1 and adapter.remaining_end(20, 1) == 20


def test_a_base_policy_directory_loads_strictly_on_the_given_device(piper_dataset, tmp_path):
    act = tiny_act(piper_dataset)
    directory = save_base_policy(act, tmp_path / "act")
    loaded = load_base_policy(directory, device="cpu")
    assert type(loaded) is type(act[0]) and loaded.config.device == "cpu"
    for name, value in act[0].state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[name], value)
    weights = directory / "model.safetensors"
    state = load_file(weights)
    state.pop(next(iter(state)))
    save_file(state, weights)
    with pytest.raises(RuntimeError, match="Missing key"):
        load_base_policy(directory)


def test_action_names_come_from_the_config_else_the_training_dataset(piper_dataset, tmp_path):
    policy = tiny_act(piper_dataset)[0]
    assert base_action_names(tmp_path, policy.config) is None  # no names, no train_config.json
    (tmp_path / "train_config.json").write_text(json.dumps({"dataset": {"root": str(piper_dataset.root)}}))
    assert base_action_names(tmp_path, policy.config) == PIPER_NAMES
    policy.config.action_feature_names = ["a", "b"]
    assert base_action_names(tmp_path, policy.config) == ["a", "b"]
