import numpy as np
import pytest
from sklearn.metrics import roc_auc_score
from sklearn.model_selection import StratifiedGroupKFold

from lerobot_contactguard.evaluation.cross_validation import CVConfig, out_of_fold_scores
from lerobot_contactguard.evaluation.out_of_fold import (
    ForecastChosenCProbe,
    OutOfFoldInputs,
    forecast_chosen_C,
    out_of_fold_p_fail,
)
from lerobot_contactguard.probe import FailureProbe, ProbeConfig

GRID = [1e-3, 1e-2, 1.0, 100.0]
FOLDS = CVConfig(seeds=[0, 1, 2], n_folds=5)


def _inputs(n_episodes: int = 30, seed: int = 0) -> OutOfFoldInputs:
    """Two attempts per episode: the probe is fit on "futures" whose first feature carries the outcome and
    scores "forecasts" that carry it less; twenty noise features reward a strong regularisation."""
    rng = np.random.default_rng(seed)
    y = np.tile([0, 1], n_episodes)
    future = rng.normal(size=(2 * n_episodes, 21))
    future[:, 0] += 2.0 * y
    forecast = future + rng.normal(scale=1.0, size=future.shape)
    return OutOfFoldInputs(future, forecast, y, np.repeat(np.arange(n_episodes), 2))


def test_forecast_chosen_c_is_the_c_whose_out_of_fold_forecast_scores_rank_best():
    inputs = _inputs()
    chosen, auc, oof = forecast_chosen_C(inputs, ProbeConfig(C_grid=GRID), FOLDS)
    for c in GRID:  # each C's AUC is that of its own out-of-fold scores
        at_c = out_of_fold_p_fail(inputs, ProbeConfig(C=c), FOLDS)
        assert auc[c] == pytest.approx(np.mean([roc_auc_score(inputs.labels, row) for row in at_c]))
    assert max(auc.values()) - min(auc.values()) > 0.01  # the grid's Cs read the forecasts differently
    assert chosen == max(GRID, key=lambda c: (auc[c], -c))  # the best; a tie goes to the smaller C
    np.testing.assert_array_equal(oof, out_of_fold_p_fail(inputs, ProbeConfig(C=chosen), FOLDS))


def test_a_cv_fold_of_the_forecast_chosen_probe_chooses_its_c_on_its_own_training_attempts():
    """Each outer fold's C is forecast_chosen_C's on that fold's training rows alone (fit on the futures,
    scored on their forecasts), and the held-out rows are scored at it: a choice made by hand, fold by fold,
    gives the same scores. The held-out rows change the choice: on all rows it differs in some fold."""
    inputs = _inputs(n_episodes=40, seed=3)
    x, xs, y, g = inputs.fit_x, inputs.score_x, inputs.labels, inputs.groups
    outer = CVConfig(seeds=[0, 1], n_folds=4)
    chosen: list[float] = []
    oof = out_of_fold_scores(
        lambda: ForecastChosenCProbe(ProbeConfig(C_grid=GRID), FOLDS, chosen), x, y, g, outer, x_score=xs
    )
    by_hand, hand_chosen = np.full_like(oof, np.nan), []
    for s, seed in enumerate(outer.seeds):
        for fit_rows, held_out in StratifiedGroupKFold(4, shuffle=True, random_state=seed).split(x, y, g):
            rows = OutOfFoldInputs(x[fit_rows], xs[fit_rows], y[fit_rows], g[fit_rows])
            c, _, _ = forecast_chosen_C(rows, ProbeConfig(C_grid=GRID), FOLDS)
            hand_chosen.append(c)
            probe = FailureProbe(ProbeConfig(C=c)).fit(x[fit_rows], y[fit_rows])
            by_hand[s, held_out] = probe.predict_proba(xs[held_out])
    np.testing.assert_allclose(oof, by_hand)
    assert chosen == hand_chosen and len(chosen) == 8
    on_all, _, _ = forecast_chosen_C(inputs, ProbeConfig(C_grid=GRID), FOLDS)
    assert any(c != on_all for c in chosen)  # the pool's own choice is not every fold's
    with pytest.raises(TypeError, match="fit_scored"):
        ForecastChosenCProbe(ProbeConfig(C_grid=GRID), FOLDS).fit(x, y)
