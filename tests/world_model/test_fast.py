"""The world model's inference paths (``world_model.fast``) against the exact float32 reference on random
weights: each within a stated tolerance; a path that cannot be built falls back to fp32 with a warning."""

import logging

import pytest
import torch
from helpers.tiny_guard import tiny_world_model

from lerobot_contactguard.world_model import fast
from lerobot_contactguard.world_model.fast import RolloutStep, make_encoder, make_rollout

# Tolerances on the largest ||z - z_fp32|| / ||z_fp32|| over latents (random tiny weights, K=30).
COMPILED_TOL = 1e-4  # float32, other order of additions
BF16_ROLLOUT_TOL = 0.1  # bfloat16 (8-bit mantissa) arithmetic, compounded over 30 steps
BF16_ENCODE_TOL = 0.05
INT8_ENCODE_TOL = 0.1  # int8 weights per channel, int8 activations per tensor


def _rel(z: torch.Tensor, ref: torch.Tensor) -> float:
    return float(((z - ref).norm(dim=-1) / ref.norm(dim=-1)).max())


@pytest.fixture(scope="module")
def world_model():
    return tiny_world_model(seed=3)


@pytest.fixture(scope="module")
def inputs(world_model):
    gen = torch.Generator().manual_seed(0)
    context = torch.randn(1, 3, world_model.config.latent_dim, generator=gen)
    actions = torch.randn(1, 30, world_model.action_dim, generator=gen)
    images = torch.rand(2, 1, 3, 3, 32, 32, generator=gen)
    return context, actions, images


@torch.inference_mode()
def test_the_step_with_written_out_attention_repeats_the_rollout(world_model, inputs):
    context, actions, _ = inputs
    ref = world_model.rollout(context, actions)
    pred, step = world_model.predictor, RolloutStep(world_model)
    mods = pred.rollout_modulation(
        pred.modulation(world_model.action_embedder(actions)[0])
    )  # (depth,6,K,1,D)
    window, out = context, []
    for k in range(actions.shape[1]):
        z, window = step(window, mods[:, :, k : k + 1])
        out.append(z)
    assert _rel(torch.stack(out, 1), ref) < 1e-5


@torch.inference_mode()
def test_bf16_rollout_is_within_its_tolerance(world_model, inputs):
    context, actions, _ = inputs
    roll, used = make_rollout(world_model, "bf16")
    assert used == "bf16"
    assert 0 < _rel(roll(context, actions), world_model.rollout(context, actions)) < BF16_ROLLOUT_TOL


@pytest.mark.parametrize(("path", "tol"), [("bf16", BF16_ENCODE_TOL), ("int8", INT8_ENCODE_TOL)])
@torch.inference_mode()
def test_approximate_encoders_are_within_their_tolerance(world_model, inputs, path, tol):
    _, _, images = inputs
    encode, used = make_encoder(world_model, path)
    assert used == path
    z = encode(images)
    assert z.shape == (2, 1, world_model.config.latent_dim) and z.dtype == torch.float32
    assert 0 < _rel(z[:, 0], world_model.encode(images)[:, 0]) < tol


def test_exact_paths_are_the_model_methods(world_model):
    assert make_encoder(world_model, "fp32") == (world_model.encode, "fp32")
    assert make_rollout(world_model, "fp32") == (world_model.rollout, "fp32")


def test_an_unknown_path_is_named():
    with pytest.raises(ValueError, match=r"`rollout_path` must be one of \('fp32', 'bf16', 'compiled'\)"):
        fast.check_path("rollout", "int4")


def test_a_path_that_cannot_be_built_falls_back_to_fp32_with_a_warning(world_model, monkeypatch, caplog):
    def no_compiler(*args, **kwargs):
        raise RuntimeError("no C++ compiler")

    monkeypatch.setattr(fast, "_load_or_compile_step", no_compiler)
    monkeypatch.setattr(fast, "_int8_encoder", no_compiler)
    with caplog.at_level(logging.WARNING, logger=fast.__name__):
        assert make_rollout(world_model, "compiled") == (world_model.rollout, "fp32")
        assert make_encoder(world_model, "int8") == (world_model.encode, "fp32")
    assert "rollout_path='compiled' is unavailable here (RuntimeError: no C++ compiler)" in caplog.text
    assert "encode_path='int8' is unavailable here" in caplog.text


@pytest.mark.slow  # AOTInductor compiles C++: about a minute
@torch.inference_mode()
def test_compiled_rollout_matches_fp32_and_is_cached(world_model, inputs, tmp_path):
    context, actions, _ = inputs
    roll = fast.CompiledRollout(world_model, cache_dir=tmp_path, max_autotune=False)
    assert len(list(tmp_path.glob("rollout_step-*.pt2"))) == 1
    ref = world_model.rollout(context, actions)
    assert _rel(roll(context, actions), ref) < COMPILED_TOL
    batch = torch.cat([context, context + 0.1])  # other batch sizes run the fp32 loop
    assert torch.equal(
        roll(batch, actions.expand(2, -1, -1)), world_model.rollout(batch, actions.expand(2, -1, -1))
    )
    again = fast.CompiledRollout(world_model, cache_dir=tmp_path, max_autotune=False)  # loaded, not compiled
    assert _rel(again(context, actions), ref) < COMPILED_TOL
