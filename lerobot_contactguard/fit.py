"""Fitting a guard: the failure probe on one split's attempts, tau on another's, the guard directory written.

    guard = fit_guard(FitConfig(world_model=wm_dir, train=DatasetSource(root=...), val=..., output_dir=out))

``contactguard-fit`` parses a ``FitConfig`` and reports; this module does the work.
"""

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lerobot_contactguard.attempts import DatasetSource, LabelConfig, check_window
from lerobot_contactguard.features import AttemptFeatures, encode_labelled_attempts
from lerobot_contactguard.guard import ContactGuard, GuardMetadata
from lerobot_contactguard.guard.directory import load_checked_world_model
from lerobot_contactguard.probe import FailureProbe, ProbeConfig
from lerobot_contactguard.robots.trigger import TriggerConfig

logger = logging.getLogger(__name__)
FIT_ON = ("forecast", "future")
"""What contactguard-fit can fit the probe on (``FitConfig.fit_on``)."""


@dataclass
class FitConfig:
    """Options of contactguard-fit.

    Attributes:
        world_model: the contactguard_wm checkpoint (lerobot-train's checkpoints/last/pretrained_model, or the
            training output directory).
        train: dataset whose attempts fit the standardisation and the logistic regression.
        val: dataset whose attempts choose tau (never used for fitting).
        trigger: gripper trigger (preset and overrides), resolved against the world model's action names.
        labels: label source, applied to both splits.
        probe: probe hyper-parameters and the threshold rule.
        fit_on: what the probe is fit on: ``forecast``, the world model's z_hat_{t+K} of the training attempts
            (the paper), or ``future``, their real z_{t+K} (the latent of the recorded frame K steps after the
            anchor; attempts whose episode ends before it are left out of the fit). The guard reads the
            forecast either way, and tau is chosen on the validation attempts' forecasts. ``future`` is for a
            forecaster fit on the training episodes too, whose forecasts of them partly recall their futures
            (docs/results.md, "The probe fit on the real future latent"; ``contactguard-demo`` uses it).
            Default ``forecast``.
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


def split_counts(train: AttemptFeatures, val: AttemptFeatures) -> dict[str, int]:
    """``train_attempts``, ``train_failures``, ``train_weak`` and the same for val (guard.json's
    ``probe_training``)."""
    return {
        f"{name}_{k}": int(v)
        for name, f in (("train", train), ("val", val))
        for k, v in (("attempts", len(f)), ("failures", f.labels.sum()), ("weak", f.weak.sum()))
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
            train.future.shape[1],
            int(keep.sum()),
        )
    return future[keep], train.labels[keep]


def fit_guard(cfg: FitConfig) -> ContactGuard:
    """Fits the probe on train, tau on val, and writes the guard directory (with its model card) to
    ``cfg.output_dir``; returns the guard."""
    world_model = load_checked_world_model(cfg.world_model, cfg.device)
    trigger = cfg.trigger.build(world_model.config.action_feature_names)
    train, val = (
        encode_labelled_attempts(
            world_model,
            source,
            trigger,
            cfg.labels,
            cfg.k_pre,
            cfg.horizon,
            cfg.batch_size,
            cfg.device,
            future=future,
        )
        for source, future in ((cfg.train, cfg.fit_on == "future"), (cfg.val, False))
    )
    metadata = {
        "world_model_fingerprint": world_model.fingerprint(),
        "feature": "predicted_latent",
        "fit_on": cfg.fit_on,
        "k_pre": cfg.k_pre,
        "horizon": cfg.horizon,
    }
    action_range, frame_shapes = training_ranges(train, val)
    probe = FailureProbe(cfg.probe, metadata=metadata).fit(*training_latents(train, world_model, cfg.fit_on))
    probe.choose_threshold(val.predicted_latent(world_model), val.labels, interval=True)
    guard_meta = GuardMetadata(
        task=cfg.task,
        dataset_repo_id=cfg.train.repo_id,
        probe_training={
            **split_counts(train, val),
            "fit_on": cfg.fit_on,
            "threshold": probe.threshold_method,
            "tau_resamples": probe.val_metrics["tau_resamples"],
            "C": probe.C,
            "train_root": str(cfg.train.root),
            "val_root": str(cfg.val.root),
        },
        offline_metrics={f"val_{k}": float(v) for k, v in probe.val_metrics.items()},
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
