"""Out-of-fold scores of pooled labelled attempts, fit on one feature and scored on another (the probe fit on
the real z_{t+K}, scoring forecasts), and the probe C chosen on them: what ``contactguard-fit --tau_from=out_of_fold``
chooses tau and C on, and what ``contactguard-eval``'s cross-validation repeats inside each fold."""

from dataclasses import dataclass, replace

import numpy as np

from lerobot_contactguard.evaluation.cross_validation import CVConfig, out_of_fold_scores, per_seed_auc
from lerobot_contactguard.evaluation.methods import RecordedRowsScorer
from lerobot_contactguard.probe import FailureProbe, ProbeConfig, best_C

TAU_FOLDS = 5
"""Folds of ``contactguard-fit --tau_from=out_of_fold`` (``FitConfig.tau_folds``'s default)."""
TAU_FOLD_SEEDS = (0, 1, 2, 3, 4)
"""Its fold assignments (``FitConfig.tau_fold_seeds``'s default)."""


@dataclass
class OutOfFoldInputs:
    """What the out-of-fold scores of the training and validation attempts pooled are computed from."""

    fit_x: np.ndarray
    """(N, D) the features each fold's probe is fit on (``fit_on``; NaN rows, futures past an episode's end,
    are left out of each fit)."""
    score_x: np.ndarray
    """(N, D) the forecasts the held-out attempts are scored on (cross-fitted with ``cross_fit``)."""
    labels: np.ndarray
    """(N,) 1 = failure."""
    groups: np.ndarray
    """(N,) episode ids, distinct across the splits: one episode's attempts share a fold."""


def out_of_fold_p_fail(inputs: OutOfFoldInputs, probe: ProbeConfig, folds: CVConfig) -> np.ndarray:
    """Out-of-fold P(fail) (S, N) of the pooled attempts, one row per seed of ``folds`` (``FitConfig.tau_cv``):
    each fold's probe fit with ``probe`` on the other folds' ``fit_x``, scoring the held-out attempts'
    ``score_x``."""
    return out_of_fold_scores(
        lambda: RecordedRowsScorer(FailureProbe(probe)),
        inputs.fit_x,
        inputs.labels,
        inputs.groups,
        folds,
        desc="--tau_from=out_of_fold",
        x_score=inputs.score_x,
    )


C_ON_FORECASTS = "out-of-fold AUC of the forecasts of train and val"
"""How ``forecast_chosen_C`` chose C, in the probe's metadata (``C_chosen_by``) and the fit's summary."""


def forecast_chosen_C(
    inputs: OutOfFoldInputs, probe: ProbeConfig, folds: CVConfig
) -> tuple[float, dict[float, float], np.ndarray]:
    """``fit_on=future`` with ``probe.C_grid``: the C of the grid whose out-of-fold P(fail) of the forecasts
    has the highest ROC AUC (the mean over ``folds``' assignments; ties go to the smaller C), each C's AUC, and
    that C's out-of-fold P(fail) (S, N), which then choose tau. A CV on the real futures alone would choose
    the C that reads the future best, not the forecast the guard scores."""
    scores = {
        float(c): out_of_fold_p_fail(inputs, replace(probe, C=float(c), C_grid=[]), folds)
        for c in sorted(probe.C_grid)
    }
    auc = {c: float(per_seed_auc(inputs.labels, oof).mean()) for c, oof in scores.items()}
    chosen = best_C(auc)
    return chosen, auc, scores[chosen]


class ForecastChosenCProbe:
    """The guard's probe as ``contactguard-fit --fit_on=future --probe.C_grid`` makes it, for a cross-validation
    fold: C chosen by ``forecast_chosen_C`` on the fold's own training attempts, then the probe fit there at
    that C. So the held-out fold takes no part in the choice (a refit at the C that contactguard-fit chose on
    every training and validation attempt would let it). ``chosen`` collects each fit's C."""

    def __init__(self, probe: ProbeConfig, folds: CVConfig, chosen: list[float] | None = None) -> None:
        self._probe, self._folds = probe, folds
        self._chosen = chosen if chosen is not None else []
        self._scorer: RecordedRowsScorer | None = None
        self.tau = None

    def fit(self, x: np.ndarray, y: np.ndarray) -> "ForecastChosenCProbe":
        raise TypeError(
            "ForecastChosenCProbe chooses C on the forecasts of its training attempts: call "
            "fit_scored(x, y, x_score, groups)"
        )

    def fit_scored(
        self, x: np.ndarray, y: np.ndarray, x_score: np.ndarray, groups: np.ndarray
    ) -> "ForecastChosenCProbe":
        """x: (N, D) real z_{t+K} (NaN past an episode's end), x_score: (N, D) their forecasts, y: (N,)
        labels, groups: (N,) episode ids."""
        C, _, _ = forecast_chosen_C(OutOfFoldInputs(x, x_score, y, groups), self._probe, self._folds)
        self._chosen.append(C)
        self._scorer = RecordedRowsScorer(FailureProbe(replace(self._probe, C=C, C_grid=[]))).fit(x, y)
        return self

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        if self._scorer is None:
            raise RuntimeError("ForecastChosenCProbe.predict_proba before fit_scored")
        return self._scorer.predict_proba(x)
