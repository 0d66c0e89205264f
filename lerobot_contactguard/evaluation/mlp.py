"""Direct-MLP baseline: a small MLP on [z_t, flattened chunk] with the paper's hyperparameter sweep.

App. "Nonlinear Direct Variants": 1 (small) or 2 (large) hidden layers, hidden {32, 64, 128}, dropout
{0, .2, .5}, weight decay {1e-4, 1e-3, 1e-2}, Adam at 1e-3, early stopping with patience 20 on the AUC of an
internal validation split carved from the training data; the configuration with the best internal AUC wins.
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass, field

import numpy as np
import torch
from sklearn.model_selection import train_test_split
from sklearn.preprocessing import StandardScaler
from torch import nn
from tqdm.auto import tqdm

from lerobot_contactguard.evaluation.metrics import check_binary_labels, roc_auc

logger = logging.getLogger(__name__)


@dataclass
class MLPSweepConfig:
    """Grid and training schedule of the Direct-MLP sweep (defaults: the paper's grid)."""

    hidden_sizes: list[int] = field(default_factory=lambda: [32, 64, 128])
    """Hidden widths tried (units per hidden layer)."""
    dropouts: list[float] = field(default_factory=lambda: [0.0, 0.2, 0.5])
    """Dropout probabilities tried, each in [0, 1)."""
    weight_decays: list[float] = field(default_factory=lambda: [1e-4, 1e-3, 1e-2])
    """Adam weight decays (L2) tried, each >= 0."""
    lr: float = 1e-3
    """Adam learning rate."""
    batch_size: int = 32
    """Mini-batch size (attempts per Adam step; the last batch of an epoch may be smaller)."""
    max_epochs: int = 500
    """Upper bound on epochs (passes over the internal training split) per configuration."""
    patience: int = 20
    """Epochs without an internal-validation AUC gain before stopping."""
    val_fraction: float = 0.2
    """Share of the training attempts held out (stratified) for early stopping and selection."""
    seed: int = 0
    """Seed of the internal split and of the weight initialisation."""

    def __post_init__(self) -> None:
        for name in ("hidden_sizes", "dropouts", "weight_decays"):
            if not getattr(self, name):
                raise ValueError(f"MLPSweepConfig.{name} must not be empty")
        if any(h < 1 for h in self.hidden_sizes):
            raise ValueError(f"hidden_sizes must be >= 1, got {self.hidden_sizes}")
        if any(not 0.0 <= p < 1.0 for p in self.dropouts):
            raise ValueError(f"dropouts must be in [0, 1), got {self.dropouts}")
        if any(wd < 0 for wd in self.weight_decays):
            raise ValueError(f"weight_decays must be >= 0, got {self.weight_decays}")
        if self.lr <= 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.max_epochs < 1 or self.patience < 1:
            raise ValueError(f"max_epochs and patience must be >= 1, got {self.max_epochs}, {self.patience}")
        if not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in (0, 1), got {self.val_fraction}")

    @classmethod
    def cheap(cls) -> MLPSweepConfig:
        """A one-point grid with a short schedule, for CI and smoke runs."""
        return cls(hidden_sizes=[32], dropouts=[0.2], weight_decays=[1e-3], max_epochs=60, patience=10)


def make_mlp(in_dim: int, hidden: int, n_hidden_layers: int, dropout: float) -> nn.Sequential:
    """(B, in_dim) -> (B, 1) failure logit, `n_hidden_layers` ReLU layers of width `hidden`."""
    layers: list[nn.Module] = []
    width = in_dim
    for _ in range(n_hidden_layers):
        layers += [nn.Linear(width, hidden), nn.ReLU(), nn.Dropout(dropout)]
        width = hidden
    layers.append(nn.Linear(width, 1))
    return nn.Sequential(*layers)


def _logits(model: nn.Module, x: torch.Tensor) -> np.ndarray:
    model.eval()
    with torch.no_grad():
        return model(x).squeeze(-1).numpy()


def train_early_stopped(
    model: nn.Module,
    data: tuple[torch.Tensor, torch.Tensor, torch.Tensor, np.ndarray],
    weight_decay: float,
    cfg: MLPSweepConfig,
) -> float:
    """Mini-batch class-balanced BCE with Adam; restores the best-AUC weights and returns that AUC.

    data: x_train (N, F), y_train (N,) float, x_val (M, F), y_val (M,) int.
    """
    x_tr, y_tr, x_val, y_val = data
    pos_weight = (y_tr.numel() - y_tr.sum()) / y_tr.sum()  # N_neg / N_pos balances the classes
    loss_fn = nn.BCEWithLogitsLoss(pos_weight=pos_weight)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=weight_decay)
    best_auc, best_state, stale = -np.inf, None, 0
    for _ in range(cfg.max_epochs):
        model.train()
        for batch in torch.randperm(len(y_tr)).split(cfg.batch_size):
            opt.zero_grad()
            loss_fn(model(x_tr[batch]).squeeze(-1), y_tr[batch]).backward()
            opt.step()
        auc = roc_auc(y_val, _logits(model, x_val), "Direct-MLP internal validation")
        if auc > best_auc:
            best_auc, best_state, stale = auc, {k: v.clone() for k, v in model.state_dict().items()}, 0
        else:
            stale += 1
            if stale >= cfg.patience:
                break
    model.load_state_dict(best_state)
    return float(best_auc)


class DirectMLP:
    """Failure scorer for evaluation (a ``Scorer``): fit(X, y) sweeps the grid, predict_proba(X), tau."""

    def __init__(self, n_hidden_layers: int, cfg: MLPSweepConfig | None = None) -> None:
        if n_hidden_layers not in (1, 2):
            raise ValueError(f"n_hidden_layers must be 1 (small) or 2 (large), got {n_hidden_layers}")
        self.n_hidden_layers = n_hidden_layers
        self.cfg = cfg or MLPSweepConfig()
        self.tau: float | None = None
        self.selected: dict[str, float] | None = None
        self._scaler: StandardScaler | None = None
        self._model: nn.Module | None = None

    def fit(self, x: np.ndarray, y: np.ndarray) -> DirectMLP:
        """Sweep the grid on a stratified internal split of (x (N, F), y (N,)); keep the best model."""
        y = check_binary_labels(y, "Direct-MLP training split")
        x_tr, x_val, y_tr, y_val = train_test_split(
            x, y, test_size=self.cfg.val_fraction, stratify=y, random_state=self.cfg.seed
        )
        check_binary_labels(y_val, "Direct-MLP internal validation split")
        self._scaler = StandardScaler().fit(x_tr)
        data = (
            torch.as_tensor(self._scaler.transform(x_tr), dtype=torch.float32),
            torch.as_tensor(y_tr, dtype=torch.float32),
            torch.as_tensor(self._scaler.transform(x_val), dtype=torch.float32),
            y_val,
        )
        best_auc = -np.inf
        grid = list(itertools.product(self.cfg.hidden_sizes, self.cfg.dropouts, self.cfg.weight_decays))
        for hidden, dropout, wd in tqdm(
            grid, desc=f"Direct-MLP sweep ({self.n_hidden_layers} hidden)", leave=False
        ):
            torch.manual_seed(self.cfg.seed)
            model = make_mlp(x.shape[1], hidden, self.n_hidden_layers, dropout)
            auc = train_early_stopped(model, data, wd, self.cfg)
            if auc > best_auc:
                best_auc, self._model = auc, model
                self.selected = {"hidden": hidden, "dropout": dropout, "weight_decay": wd, "val_auc": auc}
        logger.info("Direct-MLP (%d hidden) selected %s", self.n_hidden_layers, self.selected)
        return self

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        """P(fail) (N,) for features x (N, F)."""
        if self._model is None or self._scaler is None:
            raise RuntimeError("DirectMLP.predict_proba called before fit")
        z = torch.as_tensor(self._scaler.transform(x), dtype=torch.float32)
        return 1.0 / (1.0 + np.exp(-_logits(self._model, z)))
