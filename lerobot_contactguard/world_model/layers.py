"""Building blocks of the ContactGuard world model: encoder, action embedder, AdaLN-zero predictor."""

from typing import Any, NamedTuple

import timm
import torch
import torch.nn.functional as F
from einops import rearrange
from torch import Tensor, nn

from lerobot_contactguard.world_model.configuration_contactguard_wm import VIEW_FUSIONS


class MultiViewEncoder(nn.Module):
    """One timm backbone shared by all V views; the V view embeddings fused into one vector (``mean``: their
    average, the paper; ``concat``: side by side, so that no view's content is averaged away), then a linear
    map to D followed by BatchNorm.

    Inputs are float images in [0, 1] of any size; they are resized to ``image_size`` (bilinear,
    antialiased) and standardised with the backbone's mean/std.
    """

    def __init__(
        self,
        encoder_name: str,
        image_size: int,
        latent_dim: int,
        encoder_kwargs: dict[str, Any],
        n_views: int = 1,
        view_fusion: str = "mean",
    ):
        super().__init__()
        if view_fusion not in VIEW_FUSIONS:
            raise ValueError(f"view_fusion={view_fusion!r} is not one of {VIEW_FUSIONS}.")
        self.image_size = image_size
        self.n_views = n_views
        self.view_fusion = view_fusion
        self.backbone = timm.create_model(
            encoder_name, pretrained=False, num_classes=0, img_size=image_size, **encoder_kwargs
        )
        fused = self.backbone.num_features * (n_views if view_fusion == "concat" else 1)
        self.proj = nn.Linear(fused, latent_dim)
        # BatchNorm on the latent (as LeWorldModel's projector): a from-scratch ViT maps all images to
        # nearly the same embedding, and the MSE term would shrink that further before SIGReg's
        # (vanishing near a point mass) gradient could spread it; BN (no affine: the MSE would shrink its
        # scale) keeps every dimension at unit scale, and SIGReg shapes the joint distribution.
        self.norm = nn.BatchNorm1d(latent_dim, affine=False)
        cfg = self.backbone.pretrained_cfg
        self.register_buffer("pixel_mean", torch.tensor(cfg.get("mean", (0.5,) * 3)).view(1, 3, 1, 1), False)
        self.register_buffer("pixel_std", torch.tensor(cfg.get("std", (0.5,) * 3)).view(1, 3, 1, 1), False)

    def forward(self, images: Tensor) -> Tensor:
        """images: (N, V, 3, H, W) in [0, 1] -> (N, D)."""
        n_views = images.shape[1]
        if self.view_fusion == "concat" and n_views != self.n_views:
            raise ValueError(
                f"this encoder concatenates {self.n_views} views; got images of {n_views} views "
                f"(shape {tuple(images.shape)})."
            )
        x = rearrange(images, "n v c h w -> (n v) c h w")  # (N*V, 3, H, W)
        if x.shape[-2:] != (self.image_size, self.image_size):
            size = (self.image_size, self.image_size)
            x = F.interpolate(x, size=size, mode="bilinear", antialias=True, align_corners=False)
        x = (x - self.pixel_mean) / self.pixel_std
        feats = self.backbone(x)  # (N*V, F)
        if self.view_fusion == "concat":
            feats = rearrange(feats, "(n v) f -> n (v f)", v=n_views)  # (N, V*F)
        else:
            feats = rearrange(feats, "(n v) f -> n v f", v=n_views).mean(dim=1)  # (N, F)
        return self.norm(self.proj(feats))  # (N, D)


class ActionEmbedder(nn.Module):
    """Per-step action embedding: a 1x1 temporal convolution, then a 2-layer MLP."""

    def __init__(self, action_dim: int, dim: int):
        super().__init__()
        self.conv = nn.Conv1d(action_dim, dim, kernel_size=1)
        self.mlp = nn.Sequential(nn.Linear(dim, dim), nn.SiLU(), nn.Linear(dim, dim))

    def forward(self, actions: Tensor) -> Tensor:
        """actions: (B, K, A) -> (B, K, D)."""
        x = self.conv(rearrange(actions, "b k a -> b a k"))  # (B, D, K)
        return self.mlp(rearrange(x, "b d k -> b k d"))  # (B, K, D)


class AdaLNZeroBlock(nn.Module):
    """Pre-norm Transformer block with causal self-attention, modulated by a condition (AdaLN-zero).

    The modulation (shift, scale, gate for attention and for the MLP) is a linear map of the condition,
    zero-initialised so that every block starts as the identity. It is computed by ``modulation`` apart
    from ``forward`` so that a rollout can compute it for all K actions in one batched call.
    """

    def __init__(self, dim: int, heads: int, head_dim: int, ffn_dim: int):
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.qkv = nn.Linear(dim, 3 * heads * head_dim)
        self.out = nn.Linear(heads * head_dim, dim)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.mlp = nn.Sequential(
            nn.Linear(dim, ffn_dim), nn.GELU(approximate="tanh"), nn.Linear(ffn_dim, dim)
        )
        self.ada = nn.Sequential(nn.SiLU(), nn.Linear(dim, 6 * dim))
        nn.init.zeros_(self.ada[1].weight)
        nn.init.zeros_(self.ada[1].bias)

    def modulation(self, cond: Tensor) -> Tensor:
        """cond: (N, D) -> (N, 6, D): shift/scale/gate for attention, then for the MLP."""
        return rearrange(self.ada(cond), "n (six d) -> n six d", six=6)

    def forward(self, x: Tensor, mod: Tensor, last_only: bool = False) -> Tensor:
        """x: (N, C, D), mod: (N, 6, D) -> (N, C, D), or (N, 1, D) for the last token if ``last_only``.

        ``last_only`` computes only the last position's output (all positions still serve as keys and
        values); with causal attention it equals the last row of the full output.
        """
        shift1, scale1, gate1, shift2, scale2, gate2 = mod.unsqueeze(2).unbind(1)  # each (N, 1, D)
        h = torch.addcmul(shift1, self.norm1(x), 1 + scale1)  # (N, C, D)
        q, k, v = rearrange(self.qkv(h), "n c (three h e) -> three n h c e", three=3, h=self.heads)
        if last_only:
            x, q = x[:, -1:], q[:, :, -1:]  # (N, 1, D), (N, H, 1, E): the last query sees every key
        attn = F.scaled_dot_product_attention(q, k, v, is_causal=not last_only)  # (N, H, C', E)
        x = torch.addcmul(x, gate1, self.out(rearrange(attn, "n h c e -> n c (h e)")))
        return torch.addcmul(x, gate2, self.mlp(torch.addcmul(shift2, self.norm2(x), 1 + scale2)))


class Predictor(nn.Module):
    """z_hat_{i+C} = P(z_{i:i+C-1}, u_i): C context latents, one action condition, the next latent.

    Learned positional embeddings over the C window positions, ``depth`` causal AdaLN-zero blocks
    conditioned on the action embedding, a final LayerNorm, then the 2-layer projection head
    (hidden ``head_hidden_mult * D``) applied to the output at the last position.
    """

    def __init__(
        self, dim: int, n_context: int, depth: int, heads: int, head_dim: int, ffn_dim: int, head_mult: int
    ):
        super().__init__()
        self.pos = nn.Parameter(torch.zeros(1, n_context, dim))
        nn.init.trunc_normal_(self.pos, std=0.02)
        self.blocks = nn.ModuleList(AdaLNZeroBlock(dim, heads, head_dim, ffn_dim) for _ in range(depth))
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        self.head = nn.Sequential(
            nn.Linear(dim, head_mult * dim), nn.GELU(approximate="tanh"), nn.Linear(head_mult * dim, dim)
        )

    def modulation(self, cond: Tensor) -> Tensor:
        """cond: (N, D) action embeddings -> (depth, N, 6, D) modulations of every block."""
        return torch.stack([block.modulation(cond) for block in self.blocks])

    def hidden(self, window: Tensor, mod: Tensor) -> Tensor:
        """window: (N, C, D) tokens, mod: (depth, N, 6, D) -> (N, D) normalised last-position features."""
        x = window + self.pos  # (N, C, D)
        last = len(self.blocks) - 1
        for i, block in enumerate(self.blocks):
            x = block(x, mod[i], last_only=i == last)
        return self.norm(x[:, -1])  # (N, D)

    def forward(self, window: Tensor, cond: Tensor) -> Tensor:
        """window: (N, C, D), cond: (N, D) -> predicted next latent (N, D)."""
        return self.head(self.hidden(window, self.modulation(cond)))

    # ----- rollout (inference) path: the same math as ``hidden``/``head``, fewer ops per step ----------
    def rollout_weights(self, dtype: torch.dtype | None = None) -> "RolloutWeights":
        """The tensors a rollout step reads, flattened out of the modules (no copy when ``dtype`` is None
        or the parameters' own dtype; a cast copy otherwise)."""

        def cast(t: Tensor) -> Tensor:
            return t if dtype is None or t.dtype == dtype else t.detach().to(dtype)

        def weights_and_biases(*layers: nn.Module) -> tuple[Tensor, ...]:
            return tuple(cast(t) for layer in layers for t in (layer.weight, layer.bias))

        blocks = tuple(weights_and_biases(b.qkv, b.out, b.mlp[0], b.mlp[2]) for b in self.blocks)
        head = weights_and_biases(self.norm, self.head[0], self.head[2])
        return RolloutWeights(cast(self.pos), blocks, head, self.blocks[0].heads, self.norm.eps)

    @staticmethod
    def rollout_modulation(mod: Tensor) -> Tensor:
        """(depth, N, 6, D) modulations -> (depth, 6, N, 1, D) with the two scales replaced by 1 + scale,
        ready for :meth:`rollout_hidden` (elementwise the same numbers ``AdaLNZeroBlock.forward`` uses)."""
        mod = mod.unsqueeze(3).transpose(1, 2)  # (depth, 6, N, 1, D)
        one = torch.zeros(6, 1, 1, 1, dtype=mod.dtype, device=mod.device)
        one[[1, 4]] = 1.0
        return (mod + one).contiguous()  # x + 0 is exact; 1 + scale as in forward

    @staticmethod
    def rollout_hidden(
        window: Tensor, mod: Tensor, w: "RolloutWeights", explicit_attention: bool = False
    ) -> Tensor:
        """``hidden(window, mod)`` without module calls or einops.

        window (N, C, D) tokens, mod (depth, 6, N, 1, D) from :meth:`rollout_modulation` -> (N, D).
        In the parameters' dtype it is bit-for-bit the module path; in another ``w`` dtype it is that
        dtype's arithmetic. ``explicit_attention`` writes the C-token attention out as softmax(q k^T / sqrt(E)
        + causal mask) v (the same math, other rounding): for a compiler to fuse, where a C=3 attention
        kernel call costs more than the arithmetic.
        """
        n, c, d = window.shape
        x = window + w.pos  # (N, C, D)
        last = len(w.blocks) - 1
        for i, (qkv_w, qkv_b, out_w, out_b, fc1_w, fc1_b, fc2_w, fc2_b) in enumerate(w.blocks):
            shift1, scale1, gate1, shift2, scale2, gate2 = mod[i]  # each (N, 1, D), scales are 1 + scale
            h = torch.addcmul(shift1, F.layer_norm(x, (d,), eps=1e-6), scale1)
            qkv = F.linear(h, qkv_w, qkv_b).view(n, c, 3, w.heads, -1).permute(2, 0, 3, 1, 4)
            q, k, v = qkv.unbind(0)  # (N, H, C, E)
            if i == last:  # only the last position's output is needed; every position is a key/value
                x, q = x[:, -1:], q[:, :, -1:]
            if explicit_attention:
                attn = _small_attention(q, k, v, causal=i != last)  # (N, H, C', E)
            else:
                attn = F.scaled_dot_product_attention(q, k, v, is_causal=i != last)  # (N, H, C', E)
            x = torch.addcmul(
                x, gate1, F.linear(attn.transpose(1, 2).reshape(n, x.shape[1], -1), out_w, out_b)
            )
            h = torch.addcmul(shift2, F.layer_norm(x, (d,), eps=1e-6), scale2)
            x = torch.addcmul(
                x, gate2, F.linear(F.gelu(F.linear(h, fc1_w, fc1_b), approximate="tanh"), fc2_w, fc2_b)
            )
        norm_w, norm_b = w.head[:2]
        return F.layer_norm(x[:, -1], (d,), norm_w, norm_b, w.eps)  # (N, D)

    @staticmethod
    def rollout_head(h: Tensor, w: "RolloutWeights") -> Tensor:
        """``head(h)``: (N, D) hidden features -> (N, D) predicted latent."""
        head1_w, head1_b, head2_w, head2_b = w.head[2:]
        return F.linear(F.gelu(F.linear(h, head1_w, head1_b), approximate="tanh"), head2_w, head2_b)


def _small_attention(q: Tensor, k: Tensor, v: Tensor, causal: bool) -> Tensor:
    """softmax(q k^T / sqrt(E) [+ causal mask]) v for a few tokens: (N, H, Q, E), (N, H, C, E) x 2."""
    scores = (q @ k.transpose(-1, -2)) * q.shape[-1] ** -0.5  # (N, H, Q, C)
    if causal:
        c = k.shape[-2]
        mask = torch.ones(c, c, dtype=torch.bool, device=q.device).tril()[-q.shape[-2] :]
        scores = scores.masked_fill(~mask, float("-inf"))
    return scores.softmax(dim=-1) @ v


class RolloutWeights(NamedTuple):
    """The predictor's tensors as a rollout step reads them (see ``Predictor.rollout_weights``)."""

    pos: Tensor  # (1, C, D)
    blocks: tuple[tuple[Tensor, ...], ...]  # per block: qkv w/b, out w/b, fc1 w/b, fc2 w/b
    head: tuple[Tensor, ...]  # final LayerNorm w/b, head fc1 w/b, head fc2 w/b
    heads: int
    eps: float
