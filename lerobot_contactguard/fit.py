"""Fitting a guard: the failure probe on one split's attempts, tau on another's (or on out-of-fold scores of
both), the guard directory written.

    guard = fit_guard(FitConfig(world_model=wm_dir, train=DatasetSource(root=...), val=..., output_dir=out))

``contactguard-fit`` parses a ``FitConfig`` and reports; this module does the work.
"""

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lerobot_contactguard.attempts import DatasetSource, LabelConfig, check_window
from lerobot_contactguard.attempts.dataset_files import name_episodes, shared_episodes
from lerobot_contactguard.evaluation.cross_fit import CrossFitter
from lerobot_contactguard.evaluation.cross_validation import CVConfig
from lerobot_contactguard.evaluation.held_out import pooled_episode_groups
from lerobot_contactguard.evaluation.out_of_fold import (
    C_ON_FORECASTS,
    TAU_FOLD_SEEDS,
    TAU_FOLDS,
    OutOfFoldInputs,
    forecast_chosen_C,
    out_of_fold_p_fail,
)
from lerobot_contactguard.features import AttemptFeatures, encode_labelled_attempts
from lerobot_contactguard.guard import ContactGuard, GuardMetadata
from lerobot_contactguard.guard.directory import load_checked_world_model
from lerobot_contactguard.probe import FailureProbe, ProbeConfig
from lerobot_contactguard.robots.trigger import TriggerConfig
from lerobot_contactguard.train_predictor import read_summary

logger = logging.getLogger(__name__)
FIT_ON = ("forecast", "future")
"""What contactguard-fit can fit the probe on (``FitConfig.fit_on``)."""
TAU_FROM = ("val", "out_of_fold")
"""Where contactguard-fit chooses tau (``FitConfig.tau_from``)."""


@dataclass
class FitConfig:
    """Options of contactguard-fit.

    Attributes:
        world_model: the contactguard_wm checkpoint (lerobot-train's checkpoints/last/pretrained_model, or the
            training output directory).
        train: dataset whose attempts fit the standardisation and the logistic regression.
        val: dataset whose attempts choose tau (never used to fit the probe); optional with
            ``tau_from=out_of_fold``.
        trigger: gripper trigger (preset and overrides), resolved against the world model's action names.
        labels: label source, applied to both splits.
        probe: probe hyper-parameters and the threshold rule. With ``fit_on=future``, a ``probe.C_grid`` is
            chosen on the out-of-fold forecasts that choose tau (``forecast_chosen_C``), so it needs
            ``tau_from=out_of_fold``.
        fit_on: what the probe is fit on: ``forecast``, the world model's z_hat_{t+K} of the training attempts
            (the paper), or ``future``, their real z_{t+K} (the latent of the recorded frame K steps after the
            anchor; attempts whose episode ends before it are left out of the fit). The guard reads the
            forecast either way, and tau is chosen on the validation attempts' forecasts. ``future`` is for a
            forecaster fit on the training episodes too, whose forecasts of them partly recall their futures
            (docs/results.md, "The probe fit on the real future latent"; ``contactguard-demo`` uses it).
            Default ``forecast``.
        tau_from: where tau is chosen: ``val``, by ``probe.threshold`` on the validation attempts' forecasts
            scored by the probe (the paper), or ``out_of_fold``, by the same rule on out-of-fold P(fail) of the
            training and validation attempts pooled: ``tau_folds`` folds (the attempts of one episode in one
            fold, stratified by outcome) under each of ``tau_fold_seeds``; each fold's probe is fit as the
            guard's (same settings, same ``fit_on``) on the other folds, and scores the held-out attempts'
            forecasts, cross-fitted with ``cross_fit``. Each fold's probe sees as many attempts as the guard's
            when val has a quarter of train's, and far more attempts choose tau than val alone holds. The
            guard's probe is fit on the training attempts either way. Default ``val``.
        cross_fit: with ``tau_from=out_of_fold``, the contactguard-train-predictor output folder whose
            second stage fit the world model's forecaster: attempts of the datasets it was fit on are scored
            on forecasts by a refit of it without their episode's fold (``evaluation/cross_fit.py``), as a
            new episode is forecast, not on forecasts that saw their future. None: the deployed forecasts.
            Default None.
        tau_folds: folds of ``tau_from=out_of_fold`` (>= 2). Default 5.
        tau_fold_seeds: one fold assignment per seed; the rule's resampled taus of every assignment are
            pooled. Default [0, 1, 2, 3, 4].
        k_pre: frames between the anchor and the closure. Default 15.
        horizon: K, rollout length (actions). Default 30.
        output_dir: the guard directory to write; must not exist or be empty.
        batch_size: attempts per encoder call. Default 16.
        device: torch device of the world model. Default ``cpu``.
        task: what the robot does, for the model card. Default None.
    """

    world_model: Path | None = None
    train: DatasetSource = field(default_factory=DatasetSource)
    val: DatasetSource = field(default_factory=DatasetSource)
    trigger: TriggerConfig = field(default_factory=TriggerConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)
    probe: ProbeConfig = field(default_factory=ProbeConfig)
    fit_on: str = "forecast"
    tau_from: str = "val"
    cross_fit: Path | None = None
    tau_folds: int = TAU_FOLDS
    tau_fold_seeds: list[int] = field(default_factory=lambda: list(TAU_FOLD_SEEDS))
    k_pre: int = 15
    horizon: int = 30
    output_dir: Path | None = None
    batch_size: int = 16
    device: str = "cpu"
    task: str | None = None

    def __post_init__(self) -> None:
        if self.world_model is None or self.output_dir is None:
            raise ValueError("contactguard-fit needs --world_model=DIR and --output_dir=DIR.")
        out = Path(self.output_dir)
        if out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise ValueError(f"--output_dir={out} exists and is not empty; choose a new directory.")
        if self.fit_on not in FIT_ON:
            raise ValueError(f"--fit_on must be one of {list(FIT_ON)}, got {self.fit_on!r}.")
        check_window(self.k_pre, 1, self.horizon)  # C is the world model's: checked again once it is loaded
        if self.batch_size < 1:
            raise ValueError(f"--batch_size must be >= 1, got {self.batch_size}.")
        if self.tau_from not in TAU_FROM:
            raise ValueError(f"--tau_from must be one of {list(TAU_FROM)}, got {self.tau_from!r}.")
        if self.tau_from == "val" and self.val.root is None:
            raise ValueError("--tau_from=val chooses tau on the validation attempts: pass --val.root=DIR.")
        if self.fit_on == "future" and self.probe.C_grid and self.tau_from != "out_of_fold":
            raise ValueError(
                f"--probe.C_grid={self.probe.C_grid} with --fit_on=future is chosen on out-of-fold forecasts of "
                "the training and validation attempts: pass --tau_from=out_of_fold (a CV on the real futures "
                "would choose the C that reads the future best, not the forecast the guard scores)."
            )
        self._check_disjoint_splits()
        if self.cross_fit is not None:
            if self.tau_from != "out_of_fold":
                raise ValueError("--cross_fit is read only by --tau_from=out_of_fold; pass both or neither.")
            read_summary(self.cross_fit, "--cross_fit")  # before any attempt is encoded
        if self.tau_folds < 2:
            raise ValueError(f"--tau_folds must be >= 2, got {self.tau_folds}.")
        if not self.tau_fold_seeds:
            raise ValueError("--tau_fold_seeds must name at least one seed.")

    @property
    def tau_cv(self) -> CVConfig:
        """The folds of ``tau_from=out_of_fold`` (and of a C chosen on the forecasts)."""
        return CVConfig(seeds=list(self.tau_fold_seeds), n_folds=self.tau_folds)

    def _check_disjoint_splits(self) -> None:
        """Refuse a validation split that reads episodes of the training split (one dataset, overlapping
        ``episodes``): tau and P(fail)'s calibration would be chosen on attempts the probe was fit on."""
        if self.train.root is None or self.val.root is None:
            return
        shared = shared_episodes((self.train.root, self.train.episodes), (self.val.root, self.val.episodes))
        if shared:
            raise ValueError(
                f"--train.root={self.train.root} and --val.root={self.val.root} both read episodes "
                f"{name_episodes(shared)}: tau and the calibration of P(fail) would be chosen on attempts the "
                "probe is fit on, and the validation numbers would overstate the guard. Give the two splits "
                "disjoint --train.episodes and --val.episodes of the dataset, or another --val.root."
            )


def training_ranges(*splits: AttemptFeatures) -> tuple[dict, dict]:
    """The action range (robot units) and frame sizes the guard will check its inputs against: the union of
    the splits' action min/max; the frame sizes, which must agree between the splits."""
    ranges = [f.metadata["action_range"] for f in splits]
    action_range = {
        "min": np.min([r["min"] for r in ranges], axis=0).tolist(),
        "max": np.max([r["max"] for r in ranges], axis=0).tolist(),
    }
    shapes = [f.metadata["frame_shapes"] for f in splits]
    if any(s != shapes[0] for s in shapes):
        raise ValueError(f"The train and val datasets have frames of different sizes: {shapes}.")
    return action_range, shapes[0]


def split_counts(train: AttemptFeatures, val: AttemptFeatures | None) -> dict[str, int]:
    """``train_attempts``, ``train_failures``, ``train_weak`` and the same for val (guard.json's
    ``probe_training``; 0 without a validation split)."""
    return {
        f"{name}_{k}": int(v)
        for name, f in (("train", train), ("val", val))
        for k, v in (
            ("attempts", 0 if f is None else len(f)),
            ("failures", 0 if f is None else f.labels.sum()),
            ("weak", 0 if f is None else f.weak.sum()),
        )
    }


def training_latents(train: AttemptFeatures, world_model, fit_on: str) -> tuple[np.ndarray, np.ndarray]:
    """The probe's training features (N', D) and labels (N',): the training attempts' z_hat_{t+K}
    (``fit_on`` = ``forecast``) or their real z_{t+K} (``future``; attempts whose episode ends before frame
    t+K are left out, and the log says how many)."""
    if fit_on == "forecast":
        return train.predicted_latent(world_model), train.labels
    future = train.future_latent()  # (N, D), NaN past an episode's end
    keep = ~np.isnan(future).any(axis=1)
    if not keep.all():
        logger.warning(
            "--fit_on=future: %d of %d training attempts end before frame t+K (K=%d); the probe is fit on "
            "the other %d",
            int((~keep).sum()),
            len(keep),
            train.metadata["horizon"],
            int(keep.sum()),
        )
    return future[keep], train.labels[keep]


def out_of_fold_inputs(splits: list[AttemptFeatures], world_model, cfg: FitConfig) -> OutOfFoldInputs:
    """The pooled attempts of ``splits`` as ``out_of_fold_p_fail`` scores them: fit on ``cfg.fit_on``'s
    features, scored on the deployed forecasts or, with ``cfg.cross_fit``, on cross-fitted ones."""
    fitter = None
    if cfg.cross_fit is not None:
        fitter = CrossFitter.from_stage2(world_model, cfg.cross_fit, needed_by="--cross_fit")
        crossed = sum(fitter.attempts_cross_fitted(a) for a in splits)
        if crossed == 0:
            raise ValueError(
                f"--cross_fit={cfg.cross_fit}: its forecaster was fit on none of the datasets of these attempts "
                f"({sorted(str(a.metadata['dataset_root']) for a in splits)}; it was fit on "
                f"{sorted(str(r) for r in fitter.shift)}): pass the datasets at the paths it was fit on, or "
                "leave --cross_fit out."
            )
        logger.info(
            "--tau_from=out_of_fold: %d of %d attempts scored on cross-fitted forecasts",
            crossed,
            sum(map(len, splits)),
        )
    elif world_model.forecaster is not None:
        logger.warning(
            "--tau_from=out_of_fold scores the deployed forecaster's forecasts; if its second stage was fit on "
            "these episodes, pass --cross_fit=<its contactguard-train-predictor folder> so that tau is chosen "
            "on forecasts of episodes it did not see"
        )
    fit_x = [a.future_latent() if cfg.fit_on == "future" else a.predicted_latent(world_model) for a in splits]
    score_x = [a.predicted_latent(world_model) if fitter is None else fitter.forecasts(a) for a in splits]
    return OutOfFoldInputs(
        np.concatenate(fit_x),
        np.concatenate(score_x),
        np.concatenate([a.labels for a in splits]),
        pooled_episode_groups(splits),
    )


def fit_guard(cfg: FitConfig) -> ContactGuard:
    """Fits the probe on train, tau on val (or on out-of-fold scores, ``cfg.tau_from``), and writes the guard
    directory (with its model card) to ``cfg.output_dir``; returns the guard."""
    world_model = load_checked_world_model(cfg.world_model, cfg.device)
    trigger = cfg.trigger.build(world_model.config.action_feature_names)
    out_of_fold_future = cfg.tau_from == "out_of_fold" and cfg.fit_on == "future"
    train, val = (
        None
        if source.root is None
        else encode_labelled_attempts(
            world_model,
            source,
            trigger,
            cfg.labels,
            cfg.k_pre,
            cfg.horizon,
            cfg.batch_size,
            cfg.device,
            future="last" if future else False,  # z_{t+K} is all a probe fit on the future reads
        )
        for source, future in ((cfg.train, cfg.fit_on == "future"), (cfg.val, out_of_fold_future))
    )
    labelled = [train] if val is None else [train, val]
    metadata = {
        "world_model_fingerprint": world_model.fingerprint(),
        "feature": "predicted_latent",
        "fit_on": cfg.fit_on,
        "tau_from": cfg.tau_from,
        "k_pre": cfg.k_pre,
        "horizon": cfg.horizon,
    }
    action_range, frame_shapes = training_ranges(*labelled)
    chosen_C = None
    if cfg.tau_from == "out_of_fold":
        inputs = out_of_fold_inputs(labelled, world_model, cfg)
        if cfg.fit_on == "future" and cfg.probe.C_grid:
            C, cv_auc, oof = forecast_chosen_C(inputs, cfg.probe, cfg.tau_cv)
            logger.info("probe C %g of %s, by the %s: %s", C, sorted(cv_auc), C_ON_FORECASTS, cv_auc)
            chosen_C = (C, cv_auc)
            metadata["C_chosen_by"] = C_ON_FORECASTS
        else:
            oof = out_of_fold_p_fail(inputs, cfg.probe, cfg.tau_cv)
        metadata.update(tau_folds=cfg.tau_folds, tau_fold_seeds=list(cfg.tau_fold_seeds))
        held_out = (inputs.labels, oof)  # (N,), (S, N)
    probe = FailureProbe(cfg.probe, metadata=metadata)
    probe.fit(*training_latents(train, world_model, cfg.fit_on), chosen_C=chosen_C)
    if cfg.tau_from == "val":
        held_out = (val.labels, probe.predict_proba(val.predicted_latent(world_model))[None])  # (1, N_val)
    probe.threshold_on_scores(*held_out, interval=True, out_of_fold=cfg.tau_from != "val")
    if probe.calibrate(*held_out) is None:
        logger.warning(
            "P(fail) left uncalibrated: on the %s scores a higher P(fail) does not mean more failures",
            cfg.tau_from,
        )
    guard_meta = GuardMetadata(
        task=cfg.task,
        dataset_repo_id=cfg.train.repo_id,
        probe_training={
            **split_counts(train, val),
            "fit_on": cfg.fit_on,
            "tau_from": cfg.tau_from,
            **({"cross_fit": str(cfg.cross_fit)} if cfg.cross_fit is not None else {}),
            "threshold": probe.threshold_method,
            "tau_resamples": probe.val_metrics["tau_resamples"],
            "calibration": probe.calibration,
            "C": probe.C,
            **({"C_chosen_by": probe.C_chosen_by} if probe.cv_auc else {}),
            "train_root": str(cfg.train.root),
            "train_episodes": cfg.train.episodes,  # None: every episode of train_root
            "val_root": None if cfg.val.root is None else str(cfg.val.root),
            "val_episodes": cfg.val.episodes,
        },
        offline_metrics={f"{cfg.tau_from}_{k}": float(v) for k, v in probe.val_metrics.items()},
    )
    guard = ContactGuard(
        world_model,
        probe,
        trigger,
        k_pre=cfg.k_pre,
        horizon=cfg.horizon,
        fps=train.metadata["fps"],
        metadata=guard_meta,
        action_range=action_range,
        frame_shapes=frame_shapes,
    )
    guard.save_pretrained(cfg.output_dir)
    logger.info("wrote guard directory %s (tau=%.4f)", cfg.output_dir, guard.tau)
    return guard
