"""How much of the outcome the forecaster's inputs carry at all: a student distilled from the future-fit probe.

The guard reads a linear forecast of z_{t+K} from [z_t, s(chunk), m(chunk)] through a probe fit on real
futures. Whether a better forecaster could read more from the same inputs is a question about those inputs,
not about a forecaster's form. ``DistilledStudent`` answers it without labels beyond the probe's own: a teacher
(the probe at the paper's settings, fit on the training attempts' real z_{t+K}) scores the real z_{t+K} of every
unlabelled fitting window of the second stage, and a student regresses the teacher's logit on the window's
[z_t, s, m], then scores attempts from their [z_t, s, m] alone. ``linear`` is a ridge (near what the linear
forecaster and the probe compose to), ``boosted`` scikit-learn's histogram gradient boosting, which can read
what a linear map cannot (a miss to either side, an interaction of the scene and the plan). The student never
fits on the windows of an episode whose attempt it scores: it leaves out the windows of every labelled episode
that is not among the attempts it is fit on. ``contactguard-bench --only='[forecaster]'
--forecaster_distilled=true`` adds its rows to the forecaster study.
"""

from __future__ import annotations

import numpy as np
from sklearn.ensemble import HistGradientBoostingRegressor
from sklearn.linear_model import Ridge
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from lerobot_contactguard.probe import FailureProbe, ProbeConfig

STUDENTS = ("linear", "boosted")
"""The students' forms (``DistilledStudent.student``)."""


def make_student(student: str):
    """A fresh regressor of the given form (``STUDENTS``), fixed seed."""
    if student == "linear":
        return make_pipeline(StandardScaler(), Ridge(alpha=1.0))
    if student == "boosted":
        return HistGradientBoostingRegressor(
            max_iter=300, learning_rate=0.05, max_leaf_nodes=15, min_samples_leaf=20, random_state=0
        )
    raise ValueError(f"unknown student {student!r}; choose from {STUDENTS}.")


class DistilledStudent:
    """A scorer of attempts rows [episode, x (F), z_{t+K} (D)] (the cache episode id, the inputs [z_t, s, m],
    the real future, NaN past an episode's end) that learns from ``windows`` and the rows it is fit on.

    student: its form, one of ``STUDENTS``.
    inputs, futures, episodes: the fitting windows' (M, F) inputs [z_t, s, m], (M, D) real z_{t+K} and (M,)
        cache episode ids.
    labelled: cache episode ids of every labelled attempt that may be scored (their windows are left out
        unless the scorer is fit on their attempts).
    """

    def __init__(
        self,
        student: str,
        inputs: np.ndarray,
        futures: np.ndarray,
        episodes: np.ndarray,
        labelled: np.ndarray,
    ):
        if not len(inputs) == len(futures) == len(episodes):
            raise ValueError(
                f"windows disagree in length: inputs {inputs.shape}, futures {futures.shape}, "
                f"episodes {episodes.shape}."
            )
        self.student, self.inputs, self.futures, self.episodes = student, inputs, futures, episodes
        self.labelled = np.unique(labelled)
        self.n_inputs = inputs.shape[1]

    def fit(self, x: np.ndarray, y: np.ndarray) -> DistilledStudent:
        episode, future = x[:, 0], x[:, 1 + self.n_inputs :]  # (N,), (N, D)
        recorded = ~np.isnan(future).any(axis=1)
        teacher = FailureProbe(ProbeConfig()).fit(future[recorded], y[recorded])
        unseen = np.setdiff1d(self.labelled, episode)  # labelled episodes this fit must not learn from
        keep = ~np.isin(self.episodes, unseen)  # (M,)
        target = teacher.decision_function(self.futures[keep])  # (M',) the teacher's logit
        self.model = make_student(self.student).fit(self.inputs[keep], target)
        return self

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        logit = self.model.predict(x[:, 1 : 1 + self.n_inputs])  # (N,)
        return 1.0 / (1.0 + np.exp(-logit))
