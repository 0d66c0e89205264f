"""The protocol of the paper's external-detector table: seeded, repeated stratified k-fold CV and a paired
bootstrap of the AUC difference between two methods on the same out-of-fold predictions."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import rankdata
from sklearn.model_selection import StratifiedGroupKFold, StratifiedKFold
from tqdm.auto import tqdm

from lerobot_contactguard.evaluation.baselines import CURRENT, DIRECT_LINEAR, GUARD, ORACLE, RND, STEP_SIZE
from lerobot_contactguard.evaluation.methods import Scorer
from lerobot_contactguard.evaluation.metrics import check_binary_labels


@dataclass
class CVConfig:
    """Repeated stratified k-fold cross-validation and the paired bootstrap (defaults: the paper's)."""

    enabled: bool = True
    """Run the protocol at all (it refits every cross-validated method seeds x folds times)."""
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4])
    """One fold assignment per seed; the table reports mean +- std over seeds."""
    n_folds: int = 5
    """Folds per seed (>= 2)."""
    group_by_episode: bool = True
    """Keep the attempts of one episode in one fold (StratifiedGroupKFold), so no episode leaks across folds."""
    methods: list[str] = field(
        default_factory=lambda: [GUARD, CURRENT, STEP_SIZE, DIRECT_LINEAR, RND, ORACLE]
    )
    """Rows to cross-validate (names as in the held-out table; methods not run are skipped)."""
    reference: str = CURRENT
    """The bootstrap reports the AUC difference of every other cross-validated method minus this one."""
    n_bootstrap: int = 1000
    """Bootstrap replicates (>= 100)."""
    confidence: float = 0.95
    """Two-sided confidence level of the percentile interval, in (0, 1)."""
    bootstrap_seed: int = 0
    """Seed of the bootstrap resampling."""
    readout_every: int = 5
    """Steps (frames) between the horizons at which the readout curve cross-validates the probe on the real
    and the predicted latents (``evaluation/readout.py``; also step 1 and K); 0: no readout curve."""

    def __post_init__(self) -> None:
        if not self.seeds:
            raise ValueError("CVConfig.seeds must not be empty")
        if self.n_folds < 2:
            raise ValueError(f"n_folds must be >= 2, got {self.n_folds}")
        if self.n_bootstrap < 100:
            raise ValueError(f"n_bootstrap must be >= 100, got {self.n_bootstrap}")
        if not 0.0 < self.confidence < 1.0:
            raise ValueError(f"confidence must be in (0, 1), got {self.confidence}")
        if self.readout_every < 0:
            raise ValueError(f"readout_every must be >= 0 (0: off), got {self.readout_every}")


def fold_splitter(cfg: CVConfig, seed: int) -> StratifiedKFold | StratifiedGroupKFold:
    cls = StratifiedGroupKFold if cfg.group_by_episode else StratifiedKFold
    return cls(n_splits=cfg.n_folds, shuffle=True, random_state=seed)


def out_of_fold_scores(
    make_scorer: Callable[[], Scorer],
    x: np.ndarray,
    y: np.ndarray,
    groups: np.ndarray,
    cfg: CVConfig,
    desc: str = "cv",
    x_score: np.ndarray | None = None,
) -> np.ndarray:
    """Out-of-fold failure scores (S, N): row s holds each attempt's score from the fold that held it out.

    x: (N, F) features, y: (N,) labels (1 = failure), groups: (N,) episode ids (used if group_by_episode).
    x_score: (N, F) the features the held-out attempts are scored on, where they differ from those the
    scorer is fit on (the guard's cross-fitted forecasts, ``evaluation/cross_fit.py``); None: ``x``.
    A scorer with ``fit_scored(x, y, x_score, groups)`` (``out_of_fold.ForecastChosenCProbe``) is fit with its
    training attempts' ``x_score`` and episodes too, to choose its settings on their out-of-fold scores.
    """
    x_score = x if x_score is None else x_score
    y = check_binary_labels(y, f"{desc}: cross-validation pool")
    if np.bincount(y).min() < cfg.n_folds:
        raise ValueError(
            f"{desc}: {cfg.n_folds}-fold CV needs >= {cfg.n_folds} attempts of each class, got {np.bincount(y).tolist()}"
        )
    oof = np.full((len(cfg.seeds), len(y)), np.nan)
    jobs = [
        (s, seed, fold)
        for s, seed in enumerate(cfg.seeds)
        for fold in fold_splitter(cfg, seed).split(x, y, groups if cfg.group_by_episode else None)
    ]
    for s, _seed, (train_idx, test_idx) in tqdm(jobs, desc=desc, leave=False):
        scorer = make_scorer()
        if hasattr(scorer, "fit_scored"):
            scorer.fit_scored(x[train_idx], y[train_idx], x_score[train_idx], groups[train_idx])
        else:
            scorer.fit(x[train_idx], y[train_idx])
        oof[s, test_idx] = scorer.predict_proba(x_score[test_idx])
    return oof


def per_seed_auc(y: np.ndarray, oof: np.ndarray) -> np.ndarray:
    """AUC (S,) of each seed's pooled out-of-fold scores oof (S, N), all rows at once.

    The Mann-Whitney form of roc_auc_score (ties count one half): the bootstrap calls this thousands of
    times, where scikit-learn's per-call input validation would dominate the run time.
    """
    ranks = rankdata(oof, axis=1)  # (S, N), ties get their average rank
    n_pos = int(y.sum())
    n_neg = len(y) - n_pos
    return (ranks[:, y == 1].sum(axis=1) - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg)


@dataclass(frozen=True)
class BootstrapCI:
    """Paired bootstrap of mean-over-seeds AUC(a) - AUC(b)."""

    difference: float
    low: float
    high: float
    confidence: float
    n_bootstrap: int

    @property
    def excludes_zero(self) -> bool:
        return self.low > 0.0 or self.high < 0.0


def stratified_resample(y: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices (N,) drawn with replacement within each class, so every replicate keeps both classes."""
    parts = [rng.choice(np.flatnonzero(y == c), size=int((y == c).sum()), replace=True) for c in (0, 1)]
    return np.concatenate(parts)


def paired_bootstrap_auc_difference(
    y: np.ndarray, oof_a: np.ndarray, oof_b: np.ndarray, cfg: CVConfig, desc: str = "bootstrap"
) -> BootstrapCI:
    """CI of AUC(a) - AUC(b); both methods are scored on the same resampled attempts (paired).

    y: (N,), oof_a / oof_b: (S, N) out-of-fold scores of the two methods under the same seeds.
    """
    y = check_binary_labels(y, desc)
    rng = np.random.default_rng(cfg.bootstrap_seed)
    point = float(np.mean(per_seed_auc(y, oof_a) - per_seed_auc(y, oof_b)))
    diffs = np.empty(cfg.n_bootstrap)
    for b in tqdm(range(cfg.n_bootstrap), desc=desc, leave=False):
        idx = stratified_resample(y, rng)
        diffs[b] = np.mean(per_seed_auc(y[idx], oof_a[:, idx]) - per_seed_auc(y[idx], oof_b[:, idx]))
    alpha = (1.0 - cfg.confidence) / 2
    low, high = np.quantile(diffs, [alpha, 1.0 - alpha])
    return BootstrapCI(point, float(low), float(high), cfg.confidence, cfg.n_bootstrap)
