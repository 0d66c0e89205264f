"""The distilled student: it reads through the teacher what its inputs carry, and never learns from the windows
of a labelled episode it does not fit on."""

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from lerobot_contactguard.evaluation.distilled import DistilledStudent, make_student

F, D = 3, 4


def _windows(n_episodes: int, per_episode: int, seed: int):
    """Windows whose future's dimension 0 is large when |input 0| is large (a miss to either side)."""
    rng = np.random.default_rng(seed)
    episodes = np.repeat(np.arange(n_episodes), per_episode)  # (M,)
    inputs = rng.normal(size=(len(episodes), F))  # (M, F)
    futures = rng.normal(scale=0.1, size=(len(episodes), D))  # (M, D)
    futures[:, 0] += 2.0 * (np.abs(inputs[:, 0]) > 0.8)  # the outcome the future shows
    return inputs, futures, episodes


def _rows(inputs, futures, episodes):
    """Attempt rows [episode, inputs, future] and labels (failure: the future shows it)."""
    return np.concatenate([episodes[:, None], inputs, futures], axis=1), (futures[:, 0] > 1.0).astype(int)


def test_the_boosted_student_reads_a_miss_to_either_side_that_the_linear_one_cannot():
    inputs, futures, episodes = _windows(200, 5, seed=0)
    labelled = np.arange(150, 200)  # the last 50 episodes have labelled attempts: their first windows
    first = np.isin(episodes, labelled) & (np.arange(len(episodes)) % 5 == 0)
    x, y = _rows(inputs[first], futures[first], episodes[first])
    fit, scored = slice(0, 30), slice(30, 50)  # fit on 30 labelled episodes, score the other 20
    aucs = {}
    for student in ("linear", "boosted"):
        scorer = DistilledStudent(student, inputs, futures, episodes, labelled).fit(x[fit], y[fit])
        aucs[student] = roc_auc_score(y[scored], scorer.predict_proba(x[scored]))
    assert aucs["boosted"] > 0.9 and aucs["linear"] < 0.7


def test_the_windows_of_labelled_episodes_it_is_not_fit_on_are_left_out():
    inputs, futures, episodes = _windows(60, 4, seed=1)
    labelled = np.arange(40, 60)
    first = np.isin(episodes, labelled) & (np.arange(len(episodes)) % 4 == 0)
    x, y = _rows(inputs[first], futures[first], episodes[first])
    scorer = DistilledStudent("boosted", inputs, futures, episodes, labelled).fit(x[:10], y[:10])
    poisoned = futures.copy()
    poisoned[np.isin(episodes, labelled[10:])] *= -50.0  # the scored episodes' windows: never read
    same = DistilledStudent("boosted", inputs, poisoned, episodes, labelled).fit(x[:10], y[:10])
    assert np.array_equal(scorer.predict_proba(x[10:]), same.predict_proba(x[10:]))
    changed = futures.copy()
    changed[np.isin(episodes, labelled[:10])] *= -50.0  # the fitted episodes' windows: read
    other = DistilledStudent("boosted", inputs, changed, episodes, labelled).fit(x[:10], y[:10])
    assert not np.array_equal(scorer.predict_proba(x[10:]), other.predict_proba(x[10:]))


def test_bad_input_is_named():
    inputs, futures, episodes = _windows(5, 2, seed=2)
    with pytest.raises(ValueError, match=r"windows disagree in length: inputs \(10, 3\), futures \(9, 4\)"):
        DistilledStudent("linear", inputs, futures[:9], episodes, episodes)
    with pytest.raises(ValueError, match=r"unknown student 'tree'; choose from \('linear', 'boosted'\)"):
        make_student("tree")
