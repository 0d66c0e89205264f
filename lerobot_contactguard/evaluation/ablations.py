"""Action-conditioning ablations (paper Sec. "Offline Diagnostics"): corrupt the planned chunk, re-roll the world
model, and score again; and the counterfactual swap of a successful attempt's chunk for a failed one's.

A monitor that reads the consequence of the specific pending action must lose AUC when chunks are shuffled
across episodes; one whose features ignore the actions (Current latent, or a world model deaf to actions) must
not change at all, which the tests check.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from tqdm.auto import tqdm

from lerobot_contactguard.evaluation.held_out import (
    MethodResult,
    NotRun,
    Splits,
    ThresholdConfig,
    evaluate_method,
)
from lerobot_contactguard.evaluation.methods import Method, Scorer

if TYPE_CHECKING:
    from lerobot_contactguard.features import AttemptFeatures

VARIANTS = ("shuffled", "zero", "mean")


@dataclass
class AblationConfig:
    """Which corruptions to run and how their monitor is scored."""

    enabled: bool = True
    """Run the ablations at all."""
    variants: list[str] = field(default_factory=lambda: list(VARIANTS))
    """Subset of "shuffled" (chunks permuted across episodes), "zero" (the action that is 0 in robot units) and
    "mean" (every step replaced by the mean normalised action of the split)."""
    refit_probe: bool = False
    """False: the guard's frozen probe and tau score the corrupted rollouts (an intervention on the deployed
    monitor). True: a fresh probe is fit on corrupted train rollouts and thresholded on corrupted validation."""
    counterfactual: bool = True
    """Run the counterfactual action swap on the test split's successes."""
    seed: int = 0
    """Seed of the shuffles and of the failed chunk drawn for each success."""

    def __post_init__(self) -> None:
        unknown = sorted(set(self.variants) - set(VARIANTS))
        if unknown:
            raise ValueError(f"unknown ablation variants {unknown}; choose from {list(VARIANTS)}")


def shuffle_across_episodes(episode_index: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A permutation perm (N,) with episode_index[perm[i]] != episode_index[i] for every i.

    Attempts are grouped by episode in random order and rotated by the largest episode's size, so each attempt
    receives the chunk of an attempt from another episode. Needs no episode to hold more than half the attempts.
    """
    episode_index = np.asarray(episode_index)
    n = len(episode_index)
    episodes, sizes = np.unique(episode_index, return_counts=True)
    if len(episodes) < 2 or 2 * sizes.max() > n:
        raise ValueError(
            f"cannot shuffle chunks across episodes: {n} attempts in {len(episodes)} episodes, the largest "
            f"holds {sizes.max()} (must be at most half)"
        )
    episode_rank = dict(zip(rng.permutation(episodes).tolist(), range(len(episodes)), strict=True))
    order = rng.permutation(n)
    order = order[np.argsort([episode_rank[e] for e in episode_index[order]], kind="stable")]
    perm = np.empty(n, dtype=np.int64)
    perm[order] = np.roll(order, -int(sizes.max()))
    return perm


def shuffled_actions(attempts: AttemptFeatures, rng: np.random.Generator) -> np.ndarray:
    """(N, K, A): every attempt gets the chunk of an attempt from another episode."""
    return np.asarray(attempts.actions)[shuffle_across_episodes(attempts.episode_index, rng)]


def zero_actions(attempts: AttemptFeatures, zero_action: np.ndarray) -> np.ndarray:
    """(N, K, A): every step is `zero_action` (A,), the normalised image of a 0 command in robot units."""
    return np.broadcast_to(np.asarray(zero_action, dtype=np.float32), np.shape(attempts.actions)).copy()


def mean_actions(attempts: AttemptFeatures) -> np.ndarray:
    """(N, K, A): every step is the mean normalised action (A,) over the split's attempts and steps."""
    actions = np.asarray(attempts.actions)
    return np.broadcast_to(actions.mean(axis=(0, 1)), actions.shape).copy()


def variant_actions(
    variant: str, attempts: AttemptFeatures, zero_action: np.ndarray, rng: np.random.Generator
) -> np.ndarray:
    if variant == "shuffled":
        return shuffled_actions(attempts, rng)
    if variant == "zero":
        return zero_actions(attempts, zero_action)
    return mean_actions(attempts)


def run_ablations(
    guard: Method,
    refit: Callable[[], Scorer],
    splits: Splits,
    cfg: AblationConfig,
    threshold: ThresholdConfig,
    zero_action: np.ndarray,
) -> dict[str, MethodResult | NotRun]:
    """Evaluate the guard's features under each corrupted chunk; `refit` makes the probe for refit_probe=True."""
    results: dict[str, MethodResult | NotRun] = {}
    for variant in tqdm(cfg.variants, desc="ablations", leave=False):
        rng = np.random.default_rng(cfg.seed)
        method = replace(guard, name=f"{guard.name} ({variant} actions)")
        if cfg.refit_probe:
            method = replace(method, make_scorer=refit, trained=True)
        needed = splits.present() if method.trained else {"test": splits.test}
        try:
            actions = {
                name: variant_actions(variant, feats, zero_action, rng) for name, feats in needed.items()
            }
        except ValueError as err:  # e.g. too few episodes to shuffle across
            results[variant] = NotRun(method.name, str(err))
            continue
        results[variant] = evaluate_method(method, splits, threshold, actions)
    return results


def failed_chunk_swap(attempts: AttemptFeatures, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(success indices (M,), actions (N, K, A)) where each success carries a failed attempt's chunk.

    The failed attempt is drawn from another episode when one exists; failures keep their own chunks.
    """
    labels, episodes = np.asarray(attempts.labels), np.asarray(attempts.episode_index)
    actions = np.asarray(attempts.actions).copy()
    successes, failures = np.flatnonzero(labels == 0), np.flatnonzero(labels == 1)
    if not len(successes) or not len(failures):
        raise ValueError(
            f"the counterfactual swap needs successes and failures, got {len(successes)} and {len(failures)}"
        )
    for s in successes:
        elsewhere = failures[episodes[failures] != episodes[s]]
        actions[s] = actions[rng.choice(elsewhere if len(elsewhere) else failures)]
    return successes, actions


@dataclass(frozen=True)
class SwapResult:
    """Change in P(fail) on successes when only their chunk is swapped for a failed attempt's."""

    name: str
    mean_delta: float
    std_delta: float
    fraction_raised: float
    n_successes: int


def counterfactual_swap(
    fitted: dict[str, tuple[Method, Scorer]], test: AttemptFeatures, seed: int = 0
) -> dict[str, SwapResult]:
    """Mean P(fail | swapped chunk) - P(fail | own chunk) over the test successes, per fitted method."""
    successes, swapped = failed_chunk_swap(test, np.random.default_rng(seed))
    results = {}
    for name, (method, scorer) in tqdm(fitted.items(), desc="counterfactual swap", leave=False):
        before = scorer.predict_proba(method.features(test, None)[successes])
        after = scorer.predict_proba(method.features(test, swapped)[successes])
        delta = np.asarray(after, dtype=np.float64) - np.asarray(before, dtype=np.float64)
        results[name] = SwapResult(
            name, float(delta.mean()), float(delta.std()), float((delta > 0).mean()), len(delta)
        )
    return results
