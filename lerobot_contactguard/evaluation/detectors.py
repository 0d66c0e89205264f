"""Success-only reference detector: random network distillation (RND, Burda et al. 2019) on latents.

A frozen, randomly initialised target network maps a standardised latent to an embedding; a predictor network
is trained to match it on *successful* attempts only. The failure score of an attempt is the predictor's squared
error: high where the latent is novel relative to successes. Failures are never used for fitting; only the
threshold is chosen on validation, as for every other monitor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from sklearn.preprocessing import StandardScaler
from torch import nn


@dataclass
class RNDConfig:
    """Networks and schedule of the RND detector."""

    embed_dim: int = 64
    """Width of the target embedding that the predictor regresses."""
    hidden_dim: int = 128
    """Hidden width of the target and predictor MLPs."""
    epochs: int = 300
    """Full-batch Adam epochs on the successful training attempts."""
    lr: float = 1e-3
    """Adam learning rate."""
    weight_decay: float = 1e-4
    """Adam weight decay of the predictor."""
    seed: int = 0
    """Seed of both networks' initialisation."""

    def __post_init__(self) -> None:
        if self.embed_dim < 1 or self.hidden_dim < 1:
            raise ValueError(
                f"embed_dim and hidden_dim must be >= 1, got {self.embed_dim}, {self.hidden_dim}"
            )
        if self.epochs < 1:
            raise ValueError(f"epochs must be >= 1, got {self.epochs}")
        if self.lr <= 0 or self.weight_decay < 0:
            raise ValueError(f"need lr > 0 and weight_decay >= 0, got {self.lr}, {self.weight_decay}")


def _mlp(in_dim: int, hidden: int, out_dim: int) -> nn.Sequential:
    """(B, in_dim) -> (B, out_dim)."""
    return nn.Sequential(nn.Linear(in_dim, hidden), nn.ReLU(), nn.Linear(hidden, out_dim))


class RNDDetector:
    """Novelty scorer for evaluation (a ``Scorer``); `fit` reads only the rows with label 0."""

    def __init__(self, cfg: RNDConfig | None = None) -> None:
        self.cfg = cfg or RNDConfig()
        self.tau: float | None = None
        self._scaler: StandardScaler | None = None
        self._target: nn.Module | None = None
        self._predictor: nn.Module | None = None

    def fit(self, x: np.ndarray, y: np.ndarray) -> RNDDetector:
        """Distil the random target on the successes of x (N, F); failures (y == 1) are discarded."""
        successes = np.asarray(x)[np.asarray(y) == 0]
        if len(successes) < 2:
            raise ValueError(f"RND needs at least 2 successful training attempts, got {len(successes)}")
        self._scaler = StandardScaler().fit(successes)
        torch.manual_seed(self.cfg.seed)
        dim = successes.shape[1]
        self._target = _mlp(dim, self.cfg.hidden_dim, self.cfg.embed_dim).requires_grad_(False)
        self._predictor = _mlp(dim, self.cfg.hidden_dim, self.cfg.embed_dim)
        z = torch.as_tensor(self._scaler.transform(successes), dtype=torch.float32)  # (Ns, F)
        goal = self._target(z)  # (Ns, E)
        opt = torch.optim.Adam(
            self._predictor.parameters(), lr=self.cfg.lr, weight_decay=self.cfg.weight_decay
        )
        for _ in range(self.cfg.epochs):
            opt.zero_grad()
            ((self._predictor(z) - goal) ** 2).mean().backward()
            opt.step()
        return self

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        """Novelty score (N,): mean squared distillation error (not a probability; higher = more novel)."""
        if self._predictor is None or self._target is None or self._scaler is None:
            raise RuntimeError("RNDDetector.predict_proba called before fit")
        z = torch.as_tensor(self._scaler.transform(x), dtype=torch.float32)
        with torch.no_grad():
            return ((self._predictor(z) - self._target(z)) ** 2).mean(dim=-1).numpy().astype(np.float64)
