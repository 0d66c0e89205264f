"""Second training stage of the world model: the predictor on cached latents, open loop over K steps.

``lerobot-train --policy.type=contactguard_wm`` trains encoder and predictor together, one optimiser step per
decoded batch of frames. On a CPU that budget buys the encoder a usable latent but leaves the predictor far
from predicting what a planned contact does K steps ahead (docs/architecture.md, "Two training stages").
This stage freezes the encoder, encodes every frame of the unlabelled datasets once (``EpisodeLatents``), and
then trains the action embedder and predictor alone on windows of C real latents followed by K open-loop
targets: the rollout the guard runs, with its own compounding errors, at a cost of milliseconds per window
instead of a decoded image batch. Episodes held out of training choose the checkpoint that is kept.

Time indexing is the world model's: window start ``s`` (a frame with C-1 frames before it) gives context
frames ``s-C+1 .. s``, actions ``s .. s+K-1`` and targets ``s+1 .. s+K``; targets past the episode end are
masked out (their actions repeat the episode's last action).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

logger = logging.getLogger(__name__)


@dataclass
class EpisodeLatents:
    """Every frame of some episodes, encoded: the cache the second stage trains on.

    Attributes:
        latents: (N, D) float32 z of every frame, episodes one after another in frame order.
        actions: (N, A) float32 actions of the same frames, in the world model's normalised space.
        episode: (N,) int64 episode id of each frame (distinct across the datasets that were merged).
    """

    latents: Tensor
    actions: Tensor
    episode: Tensor

    def __post_init__(self) -> None:
        n = len(self.latents)
        if (
            self.latents.ndim != 2
            or self.actions.ndim != 2
            or len(self.actions) != n
            or len(self.episode) != n
        ):
            raise ValueError(
                f"EpisodeLatents needs latents (N, D), actions (N, A) and episode (N,) with one N; got "
                f"{tuple(self.latents.shape)}, {tuple(self.actions.shape)}, {tuple(self.episode.shape)}."
            )
        if n and not bool((self.episode[1:] >= self.episode[:-1]).all()):
            raise ValueError("EpisodeLatents.episode must be sorted: frames of one episode are contiguous.")

    def __len__(self) -> int:
        return len(self.latents)

    def episode_ids(self) -> Tensor:
        """(E,) the distinct episode ids, in order."""
        return torch.unique_consecutive(self.episode)

    def select_episodes(self, ids: Tensor) -> EpisodeLatents:
        """Only the frames of the episodes in ``ids``."""
        keep = torch.isin(self.episode, ids)
        return EpisodeLatents(self.latents[keep], self.actions[keep], self.episode[keep])

    @staticmethod
    def concat(parts: list[EpisodeLatents]) -> EpisodeLatents:
        """One cache over several datasets; each part's episode ids are shifted past the previous part's."""
        offset, episodes = 0, []
        for part in parts:
            episodes.append(part.episode + offset)
            offset = int(episodes[-1].max()) + 1 if len(part) else offset
        return EpisodeLatents(
            torch.cat([p.latents for p in parts]), torch.cat([p.actions for p in parts]), torch.cat(episodes)
        )


class WindowSampler:
    """Windows (context, actions, targets, mask) over the episodes of an ``EpisodeLatents``.

    A start is valid when C-1 frames of its episode precede it and at least one target follows it;
    ``stride`` keeps every stride-th valid start (a cheaper, still even, set for evaluation).
    """

    def __init__(self, cache: EpisodeLatents, n_context: int, horizon: int, stride: int = 1):
        if n_context < 1 or horizon < 1 or stride < 1:
            raise ValueError(f"n_context={n_context}, horizon={horizon} and stride={stride} must be >= 1.")
        self.cache, self.n_context, self.horizon = cache, n_context, horizon
        _, counts = torch.unique_consecutive(cache.episode, return_counts=True)  # (E,) frames per episode
        last = torch.repeat_interleave(torch.cumsum(counts, 0) - 1, counts)  # (N,) row of the episode's end
        first = last - torch.repeat_interleave(counts, counts) + 1  # (N,) row of the episode's start
        self.episode_end = last
        rows = torch.arange(len(cache))
        self.starts = rows[(rows - first >= n_context - 1) & (rows < last)][::stride]  # (S,)
        if len(self.starts) == 0:
            raise ValueError(
                f"no training window: every episode is shorter than n_context + 1 = {n_context + 1} frames."
            )

    def __len__(self) -> int:
        return len(self.starts)

    def windows(self, starts: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """starts (B,) rows -> context (B, C, D), actions (B, K, A), targets (B, K, D), mask (B, K) bool."""
        c, k = self.n_context, self.horizon
        ctx_rows = starts[:, None] + torch.arange(1 - c, 1)  # (B, C)
        ahead = starts[:, None] + torch.arange(1, k + 1)  # (B, K) target rows
        end = self.episode_end[starts][:, None]  # (B, 1)
        mask = ahead <= end
        act_rows = torch.minimum(ahead - 1, end)  # action s+i drives frame s+i -> s+i+1
        target_rows = torch.minimum(ahead, end)
        z, a = self.cache.latents, self.cache.actions
        return z[ctx_rows], a[act_rows], z[target_rows], mask

    def sample(self, batch_size: int, generator: torch.Generator) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``batch_size`` windows with starts drawn uniformly (with replacement)."""
        pick = torch.randint(len(self.starts), (batch_size,), generator=generator)
        return self.windows(self.starts[pick])


def rollout_step_errors(
    world_model, context: Tensor, actions: Tensor, targets: Tensor, mask: Tensor, batch_size: int = 256
) -> dict[str, list[float]]:
    """How a K-step rollout tracks the real latents, per step k = 1..K.

    context (N, C, D), actions (N, K, A) normalised, targets (N, K, D) the real z_{t+1..t+K}, mask (N, K) bool
    (False: no real frame there). Returns ``rollout`` and ``persistence`` (the "nothing changes" prediction
    z_t): MSE per feature; ``cosine``: the cosine between the predicted and the real change z_{t+k} - z_t;
    ``count``: the unmasked rows per step.
    """
    k = actions.shape[1]
    sums = {
        name: torch.zeros(k, dtype=torch.float64) for name in ("rollout", "persistence", "cosine", "count")
    }
    with torch.no_grad():
        for begin in range(0, len(context), batch_size):
            part = slice(begin, begin + batch_size)
            ctx, target, m = context[part], targets[part], mask[part].double()
            pred = world_model.rollout(ctx, actions[part])  # (B, K, D)
            now = ctx[:, -1:]  # (B, 1, D)
            sums["rollout"] += ((pred - target) ** 2).mean(-1).double().mul(m).sum(0)
            sums["persistence"] += ((now - target) ** 2).mean(-1).double().mul(m).sum(0)
            sums["cosine"] += F.cosine_similarity(pred - now, target - now, dim=-1).double().mul(m).sum(0)
            sums["count"] += m.sum(0)
    count = sums["count"].clamp(min=1)
    out = {name: (sums[name] / count).tolist() for name in ("rollout", "persistence", "cosine")}
    return {**out, "count": sums["count"].long().tolist()}


def open_loop_error(world_model, sampler: WindowSampler) -> dict[str, list[float]]:
    """``rollout_step_errors`` over every window of ``sampler`` (targets past an episode end left out)."""
    ctx, actions, targets, mask = sampler.windows(sampler.starts)
    return rollout_step_errors(world_model, ctx, actions, targets, mask)


def open_loop_loss(world_model, ctx: Tensor, actions: Tensor, target: Tensor, mask: Tensor) -> Tensor:
    """Mean next-latent MSE over the valid targets of an open-loop rollout (differentiable)."""
    pred, _ = world_model.predict_open_loop(ctx, actions)  # (B, K, D)
    per_step = F.mse_loss(pred, target, reduction="none").mean(-1)  # (B, K)
    return (per_step * mask).sum() / mask.sum().clamp(min=1)


TRAINED_MODULES = ("action_embedder", "predictor")
"""What the second stage trains (the encoder stays frozen)."""


def is_trained(state_key: str) -> bool:
    """Whether a world-model state-dict key belongs to a module the second stage trains."""
    return state_key.split(".", 1)[0] in TRAINED_MODULES


def trainable_parameters(world_model) -> list[torch.nn.Parameter]:
    """The parameters of ``TRAINED_MODULES``."""
    return [p for name, p in world_model.named_parameters() if is_trained(name)]


def cosine_lr(step: int, total: int, warmup: int, peak: float, final: float) -> float:
    """Linear warm-up to ``peak`` over ``warmup`` steps, then cosine decay to ``final`` at ``total``."""
    if step < warmup:
        return peak * (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, total - warmup))
    return final + 0.5 * (peak - final) * (1 + math.cos(math.pi * progress))


def split_episodes(ids: Tensor, val_fraction: float, seed: int) -> tuple[Tensor, Tensor]:
    """(train ids, held-out ids): a seeded ``val_fraction`` of the episodes (at least one) held out."""
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction={val_fraction} must be in (0, 1).")
    if len(ids) < 2:
        raise ValueError(f"holding episodes out needs at least 2 episodes, got {len(ids)}.")
    order = torch.from_numpy(np.random.default_rng(seed).permutation(len(ids)))
    n_val = max(1, round(val_fraction * len(ids)))
    return ids[order[n_val:]].sort().values, ids[order[:n_val]].sort().values


@dataclass
class PredictorTrainingConfig:
    """How the second stage trains the predictor on cached latents.

    Attributes:
        horizon: K, open-loop steps per training window (frames); the guard's rollout length. Default 30.
        steps: optimiser steps. Default 3000.
        batch_size: windows per step. Default 64.
        lr: AdamW peak learning rate. Default 3e-4.
        final_lr: learning rate at the end of the cosine decay. Default 1e-5.
        warmup_steps: linear warm-up (optimiser steps). Default 100.
        weight_decay: AdamW weight decay. Default 1e-3.
        grad_clip_norm: gradient clipping max norm. Default 1.0.
        eval_every: steps between evaluations on the held-out episodes (and checkpoints). Default 250.
        val_fraction: fraction of the episodes held out to choose the kept step (at least one). Default 0.1.
        seed: seed of the held-out split and the window draws. Default 0.
    """

    horizon: int = 30
    steps: int = 3000
    batch_size: int = 64
    lr: float = 3e-4
    final_lr: float = 1e-5
    warmup_steps: int = 100
    weight_decay: float = 1e-3
    grad_clip_norm: float = 1.0
    eval_every: int = 250
    val_fraction: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("horizon", "steps", "batch_size", "eval_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"`{name}` must be a positive integer, got {value!r}.")
        if self.lr <= 0 or self.final_lr < 0 or self.final_lr > self.lr:
            raise ValueError(
                f"need 0 <= final_lr <= lr and lr > 0; got lr={self.lr}, final_lr={self.final_lr}."
            )
        for name in ("warmup_steps", "weight_decay", "grad_clip_norm"):
            if getattr(self, name) < 0:
                raise ValueError(f"`{name}` must be >= 0, got {getattr(self, name)!r}.")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"`val_fraction` must be in (0, 1), got {self.val_fraction}.")


@dataclass
class TrainingState:
    """Everything a resumed run needs (saved with ``torch.save``).

    Attributes:
        step: optimiser steps done.
        model: the trainable parameters' state (action embedder and predictor), by state-dict name.
        optimizer: AdamW's state dict.
        generator: the window sampler's RNG state.
        history: one row per evaluation: step, train loss, held-out MSE at step K and averaged over 1..K.
        best_step: the evaluated step with the lowest held-out MSE at step K (0 = before training).
        best_model: the trainable parameters at ``best_step``.
    """

    step: int
    model: dict[str, Tensor]
    optimizer: dict
    generator: Tensor
    history: list[dict]
    best_step: int
    best_model: dict[str, Tensor]


def trainable_state(world_model) -> dict[str, Tensor]:
    """A detached copy of the action embedder's and predictor's weights, by the world model's key names."""
    return {k: v.detach().clone() for k, v in world_model.state_dict().items() if is_trained(k)}


def evaluate_held_out(world_model, sampler: WindowSampler, step: int, train_loss: float) -> dict:
    """One history row: the held-out open-loop MSE at step K and over 1..K, with the persistence reference."""
    was_training = world_model.training
    world_model.eval()
    err = open_loop_error(world_model, sampler)
    world_model.train(was_training)
    return {
        "step": step,
        "train_loss": train_loss,
        "val_mse_at_k": err["rollout"][-1],
        "val_mse_mean": float(np.mean(err["rollout"])),
        "persistence_mse_at_k": err["persistence"][-1],
    }


def train_predictor(
    world_model,
    train: WindowSampler,
    held_out: WindowSampler,
    cfg: PredictorTrainingConfig,
    state: TrainingState | None = None,
    on_checkpoint=None,
    progress=None,
) -> TrainingState:
    """Train the action embedder and predictor of ``world_model`` in place on open-loop windows.

    ``state`` resumes a run; ``on_checkpoint(state)`` is called after every evaluation; ``progress`` (a tqdm
    bar or None) is advanced per step. At the end the world model holds the weights of ``best_step``.
    """
    params = trainable_parameters(world_model)
    for p in world_model.parameters():
        p.requires_grad_(False)
    for p in params:
        p.requires_grad_(True)
    optimizer = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    generator = torch.Generator().manual_seed(cfg.seed)
    if state is None:
        first = evaluate_held_out(world_model, held_out, 0, float("nan"))
        state = TrainingState(0, {}, {}, generator.get_state(), [first], 0, trainable_state(world_model))
    else:
        world_model.load_state_dict(state.model, strict=False)
        optimizer.load_state_dict(state.optimizer)
        generator.set_state(state.generator)
    world_model.train()
    losses = []
    for step in range(state.step, cfg.steps):
        for group in optimizer.param_groups:
            group["lr"] = cosine_lr(step, cfg.steps, cfg.warmup_steps, cfg.lr, cfg.final_lr)
        loss = open_loop_loss(world_model, *train.sample(cfg.batch_size, generator))
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip_norm)
        optimizer.step()
        losses.append(loss.item())
        if progress is not None:
            progress.update(1)
            progress.set_postfix(loss=f"{loss.item():.4f}")
        if (step + 1) % cfg.eval_every == 0 or step + 1 == cfg.steps:
            row = evaluate_held_out(world_model, held_out, step + 1, float(np.mean(losses)))
            losses = []
            logger.info(
                "step %d: train loss %.4f, held-out MSE at K %.4f (z_t: %.4f), mean over 1..K %.4f",
                row["step"],
                row["train_loss"],
                row["val_mse_at_k"],
                row["persistence_mse_at_k"],
                row["val_mse_mean"],
            )
            state.history.append(row)
            if row["val_mse_at_k"] < min(r["val_mse_at_k"] for r in state.history[:-1]):
                state.best_step, state.best_model = step + 1, trainable_state(world_model)
            state.step = step + 1
            state.model, state.optimizer = trainable_state(world_model), optimizer.state_dict()
            state.generator = generator.get_state()
            if on_checkpoint is not None:
                on_checkpoint(state)
    world_model.load_state_dict(state.best_model, strict=False)
    world_model.eval()
    return state
