"""Cross-fitted forecasts: what the guard's forecaster forecasts for an episode it was not fit on.

The second stage fits the forecaster on every non-test episode without labels, so the probe's training and
validation attempts are among its fitting windows, and a forecast of them can reproduce their real future
from memory. A cross-validation that scores those forecasts measures recall of seen futures, not a forecast
(docs/results.md, "The guard's CV scores forecasts of episodes the forecaster never saw"). ``CrossFitter``
refits the forecaster ``folds`` times, each time without the windows of one fold of the episodes (episode id
modulo ``folds`` in the merged cache, over every dataset it was fit on), with the form, ridge strength and
settings of the guard's own fit, and forecasts each attempt from the refit that left its episode out. Attempts
of datasets the forecaster never saw keep the deployed forecast. Each refit sees (folds - 1) / folds of the
windows, so these forecasts are, if anything, slightly worse than the deployed forecaster's on a new episode.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from torch import Tensor

from lerobot_contactguard.attempts.dataset_files import missing_datasets
from lerobot_contactguard.features import AttemptFeatures
from lerobot_contactguard.robots.trigger import TriggerConfig
from lerobot_contactguard.train_predictor import (
    LATENTS_DIR,
    anchored_windows,
    read_latents,
    read_summary,
    with_forecaster,
)
from lerobot_contactguard.world_model.forecaster import ForecasterConfig, fit_forecaster
from lerobot_contactguard.world_model.latent_training import EpisodeLatents

CROSS_FIT_FOLDS = 5
"""Episode folds of the cross-fitted forecasts."""


class CrossFitter:
    """Cross-fitted z_hat_{t+K} of labelled attempts for a world model with a fitted forecaster.

    world_model: the world model whose forecaster is refit (its form, ``forecast_landmarks`` and
        ``forecast_plan_residual`` and ``forecast_segments``, is kept).
    cache, rows: the merged latent cache and its anchored rows, the forecaster's fitting windows.
    shifts: dataset root -> the offset of its episode ids in ``cache`` (``EpisodeLatents.concat``'s).
    cfg: the fit's settings; its one ridge strength (``alphas``) is the one the forecaster was fit with.
    """

    def __init__(
        self,
        world_model,
        cache: EpisodeLatents,
        rows: Tensor,
        shifts: dict[Path, int],
        cfg: ForecasterConfig,
        folds: int = CROSS_FIT_FOLDS,
    ):
        self.world_model, self.cache, self.rows, self.cfg, self.folds = world_model, cache, rows, cfg, folds
        self.shift = {Path(root).resolve(): int(s) for root, s in shifts.items()}
        self.fitted_episodes = cache.episode_ids().numpy()  # (E,) the merged cache's episode ids
        self.horizon, self._refits = world_model.forecaster.horizon, {}

    @classmethod
    def from_stage2(
        cls,
        world_model,
        stage2: Path,
        roots: list[Path] | None = None,
        folds: int = CROSS_FIT_FOLDS,
        needed_by: str = "--cross_fit",
    ) -> CrossFitter:
        """For the guard's world model, from the contactguard-train-predictor output ``stage2`` that wrote it
        (``train_predictor.json`` and ``latents/``; its fingerprint must be the world model's); ``roots``: the
        datasets it was fit on, in the command's order (None: those it recorded); ``needed_by`` (the flag or
        command) opens the errors."""
        stage2 = Path(stage2)
        summary = read_summary(stage2, needed_by)
        if world_model.forecaster is None or not summary.get("forecaster_fit"):
            raise ValueError(
                f"{needed_by}: {stage2} fit no forecaster, or the guard's world model has none; "
                "cross-fitting is for a world model whose guard reads the forecaster."
            )
        if summary["fingerprint"] != world_model.fingerprint():
            raise ValueError(
                f"{needed_by}: {stage2} wrote another world model (fingerprint "
                f"{summary['fingerprint'][:12]}, the guard's is {world_model.fingerprint()[:12]})."
            )
        roots = [Path(d) for d in summary["datasets"]] if roots is None else [Path(r) for r in roots]
        missing = missing_datasets(roots)
        if missing:
            raise FileNotFoundError(
                f"{needed_by}: {stage2} was fit on the LeRobot datasets {missing}, which are not there (a relative "
                "path is read from the current directory): run from the directory it was written from, or put "
                "the datasets back at those paths."
            )
        caches = [
            read_latents(stage2 / LATENTS_DIR / f"{i}_{r.name}.safetensors") for i, r in enumerate(roots)
        ]
        trigger = TriggerConfig(**summary["trigger"]).build(world_model.config.action_feature_names or [])
        cfg = ForecasterConfig(
            **{
                **summary["forecaster"],
                "landmarks": world_model.forecaster.n_landmarks,
                "plan_residual": world_model.forecaster.plan_residual,
                "segments": world_model.forecaster.segments,
                "alphas": [summary["forecaster_fit"]["alpha"]],
            }
        )
        horizon = world_model.forecaster.horizon
        cache, rows = anchored_windows(world_model, roots, caches, trigger, cfg, horizon)
        return cls(world_model, cache, rows, episode_shifts(roots, caches), cfg, folds)

    def forecasts(self, attempts: AttemptFeatures) -> np.ndarray:
        """(N, D) z_hat_{t+K} of ``attempts``: cross-fitted for those of a dataset the forecaster was fit on,
        the deployed forecast for the others (another dataset's, or an episode left out of its dataset with
        contactguard-train-predictor --episodes). The datasets are read from the attempts' metadata."""
        out = attempts.predicted_latent(self.world_model)  # (N, D)
        episode = self.cache_episodes(attempts)  # (N,)
        for fold in np.unique(episode[episode >= 0] % self.folds):
            mine = np.flatnonzero((episode >= 0) & (episode % self.folds == fold))
            out[mine] = attempts.select(mine).predicted_latent(self._refit(int(fold)))
        return out

    def cache_episodes(self, attempts: AttemptFeatures) -> np.ndarray:
        """(N,) int64: each attempt's episode id in the merged cache, -1 for an attempt of an episode the
        forecaster was not fit on."""
        episode = np.full(len(attempts), -1, dtype=np.int64)
        for root, rows, offset in dataset_parts(attempts):
            if root.resolve() in self.shift:
                episode[rows] = attempts.episode_index[rows] - offset + self.shift[root.resolve()]
        return np.where(np.isin(episode, self.fitted_episodes), episode, -1)  # -1: an episode it left out

    def attempts_cross_fitted(self, attempts: AttemptFeatures) -> int:
        """How many of ``attempts`` come from a dataset the forecaster was fit on."""
        return int((self.cache_episodes(attempts) >= 0).sum())

    def _refit(self, fold: int):
        """The world model with its forecaster refit without the windows of the episodes in ``fold``."""
        if fold not in self._refits:
            keep = (self.cache.episode[self.rows] % self.folds) != fold
            c = self.cfg
            model = with_forecaster(self.world_model, self.horizon, c.landmarks, c.plan_residual, c.segments)
            fit_forecaster(model.forecaster, self.cache, self.rows[keep], self.cfg)
            self._refits[fold] = model
        return self._refits[fold]


def episode_shifts(roots: list[Path], caches: list[EpisodeLatents]) -> dict[Path, int]:
    """Dataset root -> the offset ``EpisodeLatents.concat`` adds to its cache's episode ids."""
    shifts = np.cumsum([0, *(int(c.episode.max()) + 1 for c in caches[:-1])])
    return {Path(root): int(s) for root, s in zip(roots, shifts, strict=True)}


def dataset_parts(attempts: AttemptFeatures) -> list[tuple[Path, slice, int]]:
    """(dataset root, the slice of its attempts, the offset added to its episode indices) for each dataset
    ``attempts`` was read from (``evaluation.data.concat_features`` records them when it merges several)."""
    parts = attempts.metadata.get("dataset_parts")
    if parts is None:
        return [(Path(attempts.metadata["dataset_root"]), slice(0, len(attempts)), 0)]
    bounds = np.cumsum([0, *(p["attempts"] for p in parts)])
    return [
        (Path(p["root"]), slice(int(a), int(b)), int(p["episode_offset"]))
        for p, a, b in zip(parts, bounds[:-1], bounds[1:], strict=True)
    ]
