"""Encoder, action embedder and predictor: shapes, causality, AdaLN-zero, the last-token shortcut."""

import pytest
import torch

from lerobot_contactguard.world_model.layers import AdaLNZeroBlock, MultiViewEncoder, Predictor

D, C = 32, 4


def _block(seed: int = 0) -> AdaLNZeroBlock:
    torch.manual_seed(seed)
    block = AdaLNZeroBlock(D, heads=2, head_dim=8, ffn_dim=64).eval()
    torch.nn.init.normal_(block.ada[1].weight, std=0.5)  # leave the identity start: a real modulation
    return block


def test_block_is_causal_a_later_token_never_changes_an_earlier_output():
    block = _block()
    x = torch.randn(2, C, D)  # (N, C, D)
    mod = block.modulation(torch.randn(2, D))  # (N, 6, D)
    out = block(x, mod)
    for j in range(C):
        x2 = x.clone()
        x2[:, j] += torch.randn(2, D)
        out2 = block(x2, mod)
        torch.testing.assert_close(out2[:, :j], out[:, :j])
        assert not torch.allclose(out2[:, j:], out[:, j:])


def test_last_only_equals_the_last_row_of_the_full_output():
    block = _block(1)
    x, mod = torch.randn(3, C, D), block.modulation(torch.randn(3, D))
    torch.testing.assert_close(block(x, mod, last_only=True), block(x, mod)[:, -1:])


def test_adaln_zero_starts_as_identity_and_the_condition_matters_once_trained():
    torch.manual_seed(0)
    block = AdaLNZeroBlock(D, heads=2, head_dim=8, ffn_dim=64)
    x = torch.randn(2, C, D)
    torch.testing.assert_close(block(x, block.modulation(torch.randn(2, D))), x)
    block = _block()
    assert not torch.allclose(
        block(x, block.modulation(torch.randn(2, D))), block(x, block.modulation(torch.randn(2, D)))
    )


def test_predictor_uses_only_its_window_and_its_action():
    torch.manual_seed(0)
    predictor = Predictor(D, n_context=C, depth=2, heads=2, head_dim=8, ffn_dim=64, head_mult=4).eval()
    for block in predictor.blocks:
        torch.nn.init.normal_(block.ada[1].weight, std=0.5)
    window, cond = torch.randn(5, C, D), torch.randn(5, D)
    out = predictor(window, cond)  # (N, D)
    assert out.shape == (5, D)
    other = predictor(window, cond.roll(1, dims=0))
    assert not torch.allclose(out, other)  # the action conditions the prediction
    torch.testing.assert_close(predictor(window[:2], cond[:2]), out[:2])  # windows are independent


@pytest.mark.parametrize("size", [(24, 40), (64, 48)])
def test_encoder_takes_any_image_size_and_pools_views(size):
    torch.manual_seed(0)
    encoder = MultiViewEncoder("vit_tiny_patch16_224", 32, D, {"depth": 1, "patch_size": 8}).eval()
    images = torch.rand(2, 3, 3, *size)  # (N, V, 3, H, W)
    z = encoder(images)
    assert z.shape == (2, D)
    swapped = encoder(images[:, [2, 0, 1]])  # mean-pooling makes the latent independent of view order
    torch.testing.assert_close(swapped, z, rtol=1e-4, atol=1e-5)
    assert not torch.allclose(encoder(images[:, :1]), z)


def test_concat_fusion_keeps_each_view_apart_and_checks_the_view_count():
    torch.manual_seed(0)
    kwargs = {"depth": 1, "patch_size": 8}
    encoder = MultiViewEncoder("vit_tiny_patch16_224", 32, D, kwargs, n_views=3, view_fusion="concat").eval()
    assert encoder.proj.in_features == 3 * encoder.backbone.num_features
    images = torch.rand(2, 3, 3, 32, 32)  # (N, V, 3, H, W)
    z = encoder(images)
    assert z.shape == (2, D)
    # which view shows what matters: swapping two views changes the latent (the mean would not notice)
    assert not torch.allclose(encoder(images[:, [1, 0, 2]]), z, atol=1e-3)
    with pytest.raises(ValueError, match="concatenates 3 views; got images of 2 views"):
        encoder(images[:, :2])
    with pytest.raises(ValueError, match="view_fusion='sum' is not one of"):
        MultiViewEncoder("vit_tiny_patch16_224", 32, D, kwargs, n_views=3, view_fusion="sum")
