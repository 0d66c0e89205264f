"""FailureProbe: per-dimension standardisation + L2 logistic regression + a frozen threshold tau, and a Platt map
that makes its P(fail) a probability on attempts it did not see.

The probe knows latents, not images: ``X`` is (N, D) features (z_hat_{t+K} for the guard), ``y`` (N,) with
1 = failure. Saved as ``probe.safetensors`` (mean, scale, coef, intercept) + ``probe.json``.
"""

import inspect
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import roc_auc_score, roc_curve
from sklearn.model_selection import StratifiedKFold, cross_val_score
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

PROBE_WEIGHTS = "probe.safetensors"
PROBE_META = "probe.json"
THRESHOLD_METHODS = ("youden", "far")
META_KEYS = ("config", "C", "cv_auc", "tau", "threshold_method", "val_metrics", "calibration")
"""The keys of probe.json the probe reads back itself; every other key is its ``metadata``."""


@dataclass
class ProbeConfig:
    """Probe hyper-parameters (paper: C=1, class-balanced, tau by Youden's J on validation).

    Attributes:
        C: inverse L2 regularisation strength of the logistic regression (rho = 1 in the paper). Default 1.0.
        C_grid: when non-empty, C is chosen among these values (ignoring ``C``) by the mean ROC AUC of a
            stratified ``cv_folds``-fold cross-validation on the training split, the standardisation refit
            in each fold; the validation split stays for tau. Ties go to the smaller C (the stronger
            regularisation). Default empty: the paper's fixed C.
        cv_folds: folds of that cross-validation (fewer when a class has fewer attempts). Default 5.
        class_weight: ``balanced`` (N / (2 N_c)) or ``none``. Default ``balanced``.
        max_iter: solver iterations (lbfgs). Default 1000.
        threshold: ``youden`` (max TPR - FPR on validation) or ``far`` (largest recall with validation
            false-abort rate <= ``target_far``). Default ``youden``.
        target_far: target false-abort rate FP / (FP + TN) for ``far`` (fraction). Default 0.1.
        tau_resamples: tau is the median of the taus that ``threshold`` picks on this many class-stratified
            bootstrap resamples of the validation split (a bagged estimate of the same rule, steadier on a
            few dozen attempts); 0: the rule on the split itself, the paper's point estimate. Default 300.
    """

    C: float = 1.0
    C_grid: list[float] = field(default_factory=list)
    cv_folds: int = 5
    class_weight: str = "balanced"
    max_iter: int = 1000
    threshold: str = "youden"
    target_far: float = 0.1
    tau_resamples: int = 300

    def __post_init__(self) -> None:
        if not self.C > 0:
            raise ValueError(f"`C` must be > 0, got {self.C!r}.")
        if any(not c > 0 for c in self.C_grid):
            raise ValueError(f"`C_grid` values must all be > 0, got {self.C_grid!r}.")
        if self.cv_folds < 2:
            raise ValueError(f"`cv_folds` must be >= 2, got {self.cv_folds!r}.")
        if self.class_weight not in ("balanced", "none"):
            raise ValueError(f"`class_weight` must be 'balanced' or 'none', got {self.class_weight!r}.")
        if self.max_iter < 1:
            raise ValueError(f"`max_iter` must be >= 1, got {self.max_iter!r}.")
        if self.threshold not in THRESHOLD_METHODS:
            raise ValueError(f"`threshold` must be one of {THRESHOLD_METHODS}, got {self.threshold!r}.")
        if not 0 <= self.target_far <= 1:
            raise ValueError(f"`target_far` must be in [0, 1], got {self.target_far!r}.")
        if not isinstance(self.tau_resamples, int) or self.tau_resamples < 0:
            raise ValueError(f"`tau_resamples` must be an integer >= 0, got {self.tau_resamples!r}.")


@dataclass
class FailureProbe:
    """Standardise -> logistic regression -> P(fail); abort when P(fail) > tau.

    Attributes:
        config: hyper-parameters.
        tau: decision threshold on P(fail) (set by :meth:`choose_threshold`; 0.5 until then).
        threshold_method: how tau was chosen (``youden``, ``far``, or None while unset).
        val_metrics: validation metrics at tau (auc, tpr, far, tp, fp, tn, fn, n).
        metadata: free JSON (world_model_fingerprint, feature, k_pre, horizon, ...), saved in probe.json.
    """

    config: ProbeConfig = field(default_factory=ProbeConfig)
    tau: float = 0.5
    threshold_method: str | None = None
    val_metrics: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    mean: np.ndarray | None = None  # (D,) standardisation mean, training split only
    scale: np.ndarray | None = None  # (D,) standardisation scale
    coef: np.ndarray | None = None  # (D,) logistic weights on standardised features
    intercept: float = 0.0
    C: float | None = None
    """The C the fit used: ``config.C``, or the one ``config.C_grid``'s cross-validation chose."""
    cv_auc: dict[float, float] = field(default_factory=dict)
    """That cross-validation's mean ROC AUC per C of the grid (empty without a grid)."""
    calibration: dict[str, float] | None = None
    """The Platt map on the logit, ``slope`` and ``offset`` (P(fail) = sigmoid(slope * logit + offset)), fit by
    :meth:`calibrate` on held-out scores; None: the logistic regression's own P(fail) (probes saved before it)."""

    # ----- fitting -----------------------------------------------------------------------------------
    def fit(
        self, X: np.ndarray, y: np.ndarray, chosen_C: tuple[float, dict[float, float]] | None = None
    ) -> "FailureProbe":
        """Fits the standardisation and the logistic regression on the training split (N, D), (N,).

        ``chosen_C``: (C, each grid C's AUC) chosen elsewhere (``evaluation.out_of_fold.forecast_chosen_C``,
        with the criterion in ``metadata["C_chosen_by"]``), used instead of ``config.C`` or ``config.C_grid``'s
        CV on X."""
        X, y = _check_xy(X, y, "training")
        self.C, self.cv_auc = self.config.C, {}
        if chosen_C is not None:
            self.C, self.cv_auc = float(chosen_C[0]), dict(chosen_C[1])
        elif self.config.C_grid:
            self.C, self.cv_auc = choose_C(X, y, self.config)
        scaler = StandardScaler().fit(X)
        model = _logistic(self.config, self.C).fit(scaler.transform(X), y)
        self.mean, self.scale = scaler.mean_.copy(), scaler.scale_.copy()
        self.coef, self.intercept = model.coef_[0].copy(), float(model.intercept_[0])
        return self

    @property
    def C_chosen_by(self) -> str:
        """How C was set: ``fixed`` (``config.C``), ``CV on train`` (``config.C_grid``) or the criterion of a C
        chosen elsewhere (``metadata["C_chosen_by"]``)."""
        return self.metadata.get("C_chosen_by", "CV on train") if self.cv_auc else "fixed"

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        """Logits (N,) of P(fail) for features (N, D), through the calibration when there is one."""
        if self.coef is None:
            raise RuntimeError("FailureProbe is not fitted: call fit(X, y) or load(dir) first.")
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != len(self.coef):
            raise ValueError(f"Probe expects features of shape (N, {len(self.coef)}), got {X.shape}.")
        return self._through_calibration((X - self.mean) / self.scale @ self.coef + self.intercept)  # (N,)

    def _through_calibration(self, logit: np.ndarray) -> np.ndarray:
        """The logistic regression's logits (N,) through the Platt map; unchanged without one."""
        if self.calibration is None:
            return logit
        return self.calibration["slope"] * logit + self.calibration["offset"]

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        """P(fail) (N,) for features (N, D)."""
        return _sigmoid(self.decision_function(X))

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Abort decisions (N,) int: 1 where P(fail) > tau."""
        return (self.predict_proba(X) > self.tau).astype(np.int64)

    def choose_threshold(
        self,
        X_val: np.ndarray,
        y_val: np.ndarray,
        method: str | None = None,
        target_far: float | None = None,
        resamples: int | None = None,
        interval: bool = False,
    ) -> float:
        """Sets and returns tau from the validation split; records the validation metrics at tau.

        ``youden``: tau maximising TPR - FPR. ``far``: the lowest tau whose validation false-abort rate
        FP / (FP + TN) is <= ``target_far`` (the most failures caught within that budget). ``resamples``
        (default ``config.tau_resamples``) > 0: the median of the rule's taus on that many resamples.
        ``interval``: also records how firmly the split fixes tau, ``tau_low`` and ``tau_high``: the central
        ``TAU_COVERAGE`` of those resampled taus (of ``TAU_BOOTSTRAP`` of them under the point rule).
        """
        X_val, y_val = _check_xy(X_val, y_val, "validation")
        p_fail = self.predict_proba(X_val)[None]  # (1, N)
        return self.threshold_on_scores(y_val, p_fail, method, target_far, resamples, interval)

    def threshold_on_scores(
        self,
        y: np.ndarray,
        p_fail: np.ndarray,
        method: str | None = None,
        target_far: float | None = None,
        resamples: int | None = None,
        interval: bool = False,
        out_of_fold: bool = False,
    ) -> float:
        """``choose_threshold`` on given P(fail) (S, N) of N labelled attempts (y (N,)): a validation split
        scored by this probe (S = 1), or with ``out_of_fold`` the out-of-fold scores of the same attempts under
        S fold assignments (``evaluation.out_of_fold.out_of_fold_p_fail``), whose resamples are drawn for each
        row and pooled, and whose metrics at tau pool the S rows (``n`` = S x N scores; recorded with ``attempts`` = N and
        ``fold_assignments`` = S)."""
        method = method or self.config.threshold
        target_far = self.config.target_far if target_far is None else target_far
        resamples = self.config.tau_resamples if resamples is None else resamples
        check_threshold_method(method)
        y, p_fail = _check_scores(y, p_fail, "out-of-fold" if out_of_fold else "validation")
        draws = resamples or (TAU_BOOTSTRAP if interval else 0)
        taus = (
            np.concatenate([resampled_taus(y, p, method, target_far, draws) for p in p_fail])
            if draws
            else None
        )  # (S * draws,)
        pooled_y, pooled_p = np.tile(y, len(p_fail)), p_fail.ravel()  # (S * N,)
        self.tau = _threshold(pooled_y, pooled_p, method, target_far, taus if resamples else None)
        self.threshold_method = method
        self.val_metrics = {**metrics_at(pooled_y, pooled_p, self.tau), "tau_resamples": resamples}
        if out_of_fold:
            self.val_metrics.update(attempts=len(y), fold_assignments=len(p_fail))
        if method == "far":
            self.val_metrics["target_far"] = float(target_far)
        if interval:
            low, high = central_interval(taus)
            self.val_metrics.update(tau_low=low, tau_high=high)
        return self.tau

    def calibrate(self, y: np.ndarray, p_fail: np.ndarray) -> dict[str, float] | None:
        """Fits the Platt map on held-out P(fail) (S, N) of N labelled attempts (y (N,)) that this probe's own
        logistic regression, uncalibrated, gave (a validation split, or
        ``evaluation.out_of_fold.out_of_fold_p_fail``'s rows, pooled), and maps tau and its interval through it; returns the map.

        A probe fit class-balanced on near-separable latents (the real z_{t+K}) and applied to forecasts is
        overconfident; the map, an unregularised logistic regression on the logits, makes P(fail) the failure
        rate of held-out attempts scored alike. It is increasing, so every
        decision ``P(fail) > tau`` and every AUC stays as it was. A map that would not increase (scores that
        rank the held-out attempts backwards) is not applied: the probe stays uncalibrated and None is
        returned."""
        if self.calibration is not None:
            raise RuntimeError("The probe is calibrated already: calibrate a freshly fit probe.")
        y, p_fail = _check_scores(y, p_fail, "held-out")
        logit = _logit(p_fail.ravel())[:, None]  # (S * N, 1)
        platt = LogisticRegression(**_l2_strength(1e6), max_iter=1000).fit(logit, np.tile(y, len(p_fail)))
        slope, offset = float(platt.coef_[0, 0]), float(platt.intercept_[0])
        if not slope > 0:
            return None
        self.calibration = {"slope": slope, "offset": offset}
        self.tau = self._calibrated(self.tau)
        for key in ("tau_low", "tau_high"):
            if key in self.val_metrics:
                self.val_metrics[key] = self._calibrated(self.val_metrics[key])
        return self.calibration

    def _calibrated(self, p_fail: float) -> float:
        """An uncalibrated P(fail) through the calibration; 0 and 1 stay (a tau of 1 vetoes nothing either way)."""
        if p_fail <= 0 or p_fail >= 1:
            return float(p_fail)
        return float(_sigmoid(self._through_calibration(_logit(np.array([p_fail]))))[0])

    # ----- I/O ---------------------------------------------------------------------------------------
    def save(self, directory: str | Path) -> Path:
        """Writes probe.safetensors + probe.json into ``directory`` (created if needed)."""
        if self.coef is None:
            raise RuntimeError("Cannot save an unfitted FailureProbe.")
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        tensors = {
            "mean": torch.from_numpy(self.mean.astype(np.float32)),
            "scale": torch.from_numpy(self.scale.astype(np.float32)),
            "coef": torch.from_numpy(self.coef.astype(np.float32)),
            "intercept": torch.tensor([self.intercept], dtype=torch.float32),
        }
        save_file(tensors, str(directory / PROBE_WEIGHTS))
        (directory / PROBE_META).write_text(json.dumps(self.meta_dict(), indent=2))
        return directory

    def meta_dict(self) -> dict:
        """The JSON part: config, tau, method, validation metrics and metadata."""
        return {
            "config": asdict(self.config),
            "C": self.C,
            "cv_auc": {str(c): auc for c, auc in self.cv_auc.items()},
            "tau": self.tau,
            "threshold_method": self.threshold_method,
            "val_metrics": self.val_metrics,
            "calibration": self.calibration,
            **self.metadata,
        }

    @classmethod
    def load(cls, directory: str | Path, expected_fingerprint: str | None = None) -> "FailureProbe":
        """Reads a probe; refuses one fit on another world model when ``expected_fingerprint`` is given."""
        directory = Path(directory)
        for name in (PROBE_WEIGHTS, PROBE_META):
            if not (directory / name).is_file():
                raise FileNotFoundError(f"{directory} has no {name}: not a probe directory.")
        meta = json.loads((directory / PROBE_META).read_text())
        stored = meta.get("world_model_fingerprint")
        if expected_fingerprint is not None and stored != expected_fingerprint:
            raise ValueError(
                f"Probe in {directory} was fit on world model {stored!r}, not on the given one "
                f"{expected_fingerprint!r}; refit it with contactguard-fit."
            )
        tensors = {k: v.double().numpy() for k, v in load_file(str(directory / PROBE_WEIGHTS)).items()}
        extra = {k: v for k, v in meta.items() if k not in META_KEYS}
        return cls(
            config=ProbeConfig(**{"tau_resamples": 0, **meta["config"]}),  # older probes: the point rule
            tau=float(meta["tau"]),
            threshold_method=meta["threshold_method"],
            val_metrics=meta["val_metrics"],
            metadata=extra,
            mean=tensors["mean"],
            scale=tensors["scale"],
            coef=tensors["coef"],
            intercept=float(tensors["intercept"][0]),
            C=meta.get("C"),
            cv_auc={float(c): auc for c, auc in meta.get("cv_auc", {}).items()},
            calibration=meta.get("calibration"),
        )


def choose_C(X: np.ndarray, y: np.ndarray, config: ProbeConfig) -> tuple[float, dict[float, float]]:
    """The C of ``config.C_grid`` with the highest mean cross-validated ROC AUC on (N, D), (N,), and every
    C's mean AUC. Folds: stratified, shuffled with a fixed seed, at most as many as the rarer class has
    attempts; the standardisation is refit inside each fold."""
    folds = min(config.cv_folds, int(np.bincount(y).min()))
    if folds < 2:
        raise ValueError(
            f"probe.C_grid needs at least 2 attempts of each class in the training split to cross-validate "
            f"C, got {np.bincount(y).tolist()} (successes, failures); pass a fixed --probe.C instead."
        )
    split = StratifiedKFold(folds, shuffle=True, random_state=0)
    cv_auc = {
        float(c): float(
            cross_val_score(
                make_pipeline(StandardScaler(), _logistic(config, c)), X, y, cv=split, scoring="roc_auc"
            ).mean()
        )
        for c in sorted(config.C_grid)
    }
    return best_C(cv_auc), cv_auc


def best_C(auc: dict[float, float]) -> float:
    """The C with the highest AUC of ``auc`` (C -> AUC); a tie goes to the smaller C (the stronger
    regularisation)."""
    best = max(auc.values())
    return min(c for c, a in auc.items() if a == best)


# ----- thresholds and metrics --------------------------------------------------------------------------
def check_threshold_method(method: str) -> None:
    """Raise on a tau rule other than ``THRESHOLD_METHODS``, naming it."""
    if method not in THRESHOLD_METHODS:
        raise ValueError(f"Unknown threshold method {method!r}; choose one of {THRESHOLD_METHODS}.")


def select_threshold(
    y: np.ndarray, p_fail: np.ndarray, method: str, target_far: float = 0.1, resamples: int = 0
) -> float:
    """tau on P(fail) for labels (N,) 1 = failure, scores (N,); decisions are ``p_fail > tau``. ``resamples``
    > 0: the median of the taus the rule picks on that many class-stratified resamples (``resampled_taus``)."""
    check_threshold_method(method)
    taus = resampled_taus(y, p_fail, method, target_far, resamples) if resamples else None
    return _threshold(y, p_fail, method, target_far, taus)


def _threshold(
    y: np.ndarray, p_fail: np.ndarray, method: str, target_far: float, taus: np.ndarray | None
) -> float:
    """The bagged tau (the median of the resampled ``taus``) or, with None, the point rule on the split."""
    return float(np.median(taus)) if taus is not None else _point_threshold(y, p_fail, method, target_far)


def _point_threshold(y: np.ndarray, p_fail: np.ndarray, method: str, target_far: float) -> float:
    """The rule ``method`` on the split itself: the tau of its best point of the ROC curve."""
    # roc_curve flags score >= threshold; tau sits just below it since the guard aborts on p_fail > tau
    fpr, tpr, thresholds = roc_curve(y, p_fail, drop_intermediate=False)
    best = int(np.argmax(tpr - fpr)) if method == "youden" else int(np.flatnonzero(fpr <= target_far)[-1])
    return _tau_below(thresholds[best], p_fail)


TAU_BOOTSTRAP = 300
"""Resamples behind the tau interval of a point-rule tau (a bagged tau's interval uses its own resamples)."""
TAU_COVERAGE = 0.9
"""Central fraction of the resampled taus that the tau interval spans."""


def resampled_taus(
    y: np.ndarray, p_fail: np.ndarray, method: str, target_far: float, resamples: int, seed: int = 0
) -> np.ndarray:
    """(resamples,) the tau that ``method`` picks on each of that many bootstrap resamples of the validation
    split (labels (N,), scores (N,); each class resampled within itself, so every resample keeps the split's
    class counts). The same ``seed`` draws the same resamples."""
    y, p_fail = np.asarray(y), np.asarray(p_fail)
    rng = np.random.default_rng(seed)
    classes = [np.flatnonzero(y == c) for c in (0, 1)]
    taus = np.empty(resamples)
    for i in range(resamples):
        rows = np.concatenate([rng.choice(idx, size=len(idx)) for idx in classes])
        taus[i] = _point_threshold(y[rows], p_fail[rows], method, target_far)
    return taus


def central_interval(taus: np.ndarray) -> tuple[float, float]:
    """The central ``TAU_COVERAGE`` interval (low, high) of resampled taus (R,)."""
    tail = 100 * (1 - TAU_COVERAGE) / 2
    low, high = np.percentile(taus, [tail, 100 - tail])
    return float(low), float(high)


def _tau_below(threshold: float, p_fail: np.ndarray) -> float:
    """A tau with ``p > tau`` exactly for ``p >= threshold``: the midpoint to the next lower score."""
    if not np.isfinite(threshold):  # roc_curve's first point: nothing flagged
        return float(np.max(p_fail))
    lower = p_fail[p_fail < threshold]
    return float((threshold + lower.max()) / 2) if len(lower) else float(np.nextafter(threshold, -np.inf))


def metrics_at(y: np.ndarray, p_fail: np.ndarray, tau: float) -> dict:
    """AUC and the confusion counts at ``p_fail > tau``, with recall (TPR) and false-abort rate."""
    y = np.asarray(y).astype(int)
    pred = (np.asarray(p_fail) > tau).astype(int)
    tp, fp = int(((pred == 1) & (y == 1)).sum()), int(((pred == 1) & (y == 0)).sum())
    tn, fn = int(((pred == 0) & (y == 0)).sum()), int(((pred == 0) & (y == 1)).sum())
    return {
        "auc": float(roc_auc_score(y, p_fail)),
        "tpr": tp / max(tp + fn, 1),
        "far": fp / max(fp + tn, 1),
        "tp": tp,
        "fp": fp,
        "tn": tn,
        "fn": fn,
        "n": len(y),
    }


def _sigmoid(logit: np.ndarray) -> np.ndarray:
    """P(fail) (N,) of logits (N,)."""
    return 1.0 / (1.0 + np.exp(-logit))


def _logit(p_fail: np.ndarray) -> np.ndarray:
    """log(p / (1 - p)) of probabilities (N,), clipped 1e-12 from 0 and 1 (a saturated score stays finite)."""
    p = np.clip(p_fail, 1e-12, 1 - 1e-12)
    return np.log(p) - np.log1p(-p)


def _logistic(config: ProbeConfig, C: float) -> LogisticRegression:
    """The probe's unfitted logistic regression with L2 strength ``C`` and ``config``'s class weights."""
    weight = "balanced" if config.class_weight == "balanced" else None
    return LogisticRegression(**_l2_strength(C), class_weight=weight, max_iter=config.max_iter)


def _l2_strength(C: float) -> dict:
    """scikit-learn >= 1.10 names the L2 strength ``alpha = 1 / C``; older releases take ``C``."""
    return {"alpha": 1.0 / C} if "alpha" in inspect.signature(LogisticRegression).parameters else {"C": C}


def _check_scores(y: np.ndarray, p_fail: np.ndarray, split: str) -> tuple[np.ndarray, np.ndarray]:
    """Labels (N,) of both classes and P(fail) (S, N) of the same N attempts as arrays; else an error."""
    p_fail = np.asarray(p_fail, dtype=np.float64)
    y = np.asarray(y)
    if y.ndim != 1 or p_fail.ndim != 2 or p_fail.shape[1] != len(y):
        raise ValueError(f"P(fail) must be (S, N) for labels (N,) = {y.shape}, got {p_fail.shape}.")
    return _check_labels(y, split), p_fail


def _check_xy(X: np.ndarray, y: np.ndarray, split: str) -> tuple[np.ndarray, np.ndarray]:
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y)
    if X.ndim != 2 or y.shape != (len(X),):
        raise ValueError(f"{split} features must be (N, D) with labels (N,); got {X.shape} and {y.shape}.")
    return X, _check_labels(y, split)


def _check_labels(y: np.ndarray, split: str) -> np.ndarray:
    """Labels (N,) as int64: 0 (success) or 1 (failure), both present; else an error naming ``split``."""
    if len(y) == 0:
        raise ValueError(f"The {split} split has no labelled attempts.")
    classes = set(np.unique(y).tolist())
    if not classes <= {0, 1}:
        raise ValueError(f"{split} labels must be 0 (success) or 1 (failure), got values {sorted(classes)}.")
    if len(classes) < 2:
        name = "failure" if 1 in classes else "success"
        raise ValueError(
            f"The {split} split has a single class ({len(y)} attempts, all {name}); the probe needs both."
        )
    return y.astype(np.int64)
