"""contactguard-fit: fit the failure probe and tau on a world model's latents and write a guard directory.

    contactguard-fit --world_model=outputs/wm/checkpoints/last/pretrained_model \
        --train.root=data/sim_train --val.root=data/sim_val --labels.source=sim \
        --trigger.preset=aloha_sim --output_dir=outputs/guard
"""

import logging
from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np

from lerobot_contactguard.attempts import (
    DatasetSource,
    LabelConfig,
    check_window,
    extract_attempts,
    label_attempts,
)
from lerobot_contactguard.features import AttemptFeatures
from lerobot_contactguard.guard import ContactGuard, GuardMetadata
from lerobot_contactguard.guard.directory import load_checked_world_model
from lerobot_contactguard.probe import FailureProbe, ProbeConfig
from lerobot_contactguard.robots.trigger import TriggerConfig
from lerobot_contactguard.scripts.cli import cli_main

logger = logging.getLogger("contactguard-fit")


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
        check_window(self.k_pre, 1, self.horizon)  # C is the world model's: checked again once it is loaded
        if self.batch_size < 1:
            raise ValueError(f"--batch_size must be >= 1, got {self.batch_size}.")


def split_features(
    world_model, source: DatasetSource, cfg: FitConfig, trigger, split: str
) -> AttemptFeatures:
    """Labelled attempts of one split, encoded: AttemptFeatures with labels in {0, 1}."""
    dataset = source.load()
    names = list(dataset.meta.names.get("action") or [])
    if names != list(world_model.config.action_feature_names):
        raise ValueError(
            f"{split} dataset {dataset.root} has actions {names}; the world model was trained on "
            f"{world_model.config.action_feature_names}."
        )
    attempts, skipped = extract_attempts(
        dataset, trigger, cfg.k_pre, world_model.config.n_context, cfg.horizon
    )
    labelled = [a for a in label_attempts(attempts, dataset, cfg.labels, trigger) if a.label is not None]
    logger.info(
        "%s: %d attempts, %d labelled, %d closures skipped", split, len(attempts), len(labelled), len(skipped)
    )
    if not labelled:
        raise ValueError(
            f"No labelled grasp attempts in the {split} dataset {dataset.root} (source {cfg.labels.source})."
        )
    feats = AttemptFeatures.from_dataset(
        world_model, dataset, labelled, cfg.batch_size, cfg.device, cfg.horizon
    )
    feats.metadata["fps"] = int(dataset.fps)
    feats.metadata["action_range"] = {
        k: np.asarray(dataset.meta.stats["action"][k]).tolist() for k in ("min", "max")
    }
    feats.metadata["frame_shapes"] = {
        key: list(dataset.meta.features[key]["shape"][:2]) for key in world_model.camera_keys
    }
    return feats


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


def fit(cfg: FitConfig) -> ContactGuard:
    """Fits the probe on train, tau on val, and writes the guard directory."""
    world_model = load_checked_world_model(cfg.world_model, cfg.device)
    trigger = cfg.trigger.build(world_model.config.action_feature_names)
    train = split_features(world_model, cfg.train, cfg, trigger, "train")
    val = split_features(world_model, cfg.val, cfg, trigger, "val")
    metadata = {
        "world_model_fingerprint": world_model.fingerprint(),
        "feature": "predicted_latent",
        "k_pre": cfg.k_pre,
        "horizon": cfg.horizon,
    }
    action_range, frame_shapes = training_ranges(train, val)
    probe = FailureProbe(cfg.probe, metadata=metadata).fit(train.predicted_latent(world_model), train.labels)
    probe.choose_threshold(val.predicted_latent(world_model), val.labels)
    counts = {
        f"{name}_{k}": int(v)
        for name, f in (("train", train), ("val", val))
        for k, v in (("attempts", len(f)), ("failures", f.labels.sum()), ("weak", f.weak.sum()))
    }
    guard_meta = GuardMetadata(
        task=cfg.task,
        dataset_repo_id=cfg.train.repo_id,
        probe_training={
            **counts,
            "threshold": probe.threshold_method,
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
    print(format_summary(probe, counts))
    return guard


def format_summary(probe: FailureProbe, counts: dict) -> str:
    m = probe.val_metrics
    rows = [
        ("train attempts (failures)", f"{counts['train_attempts']} ({counts['train_failures']})"),
        ("val attempts (failures)", f"{counts['val_attempts']} ({counts['val_failures']})"),
        (f"tau ({probe.threshold_method})", f"{probe.tau:.4f}"),
        ("val AUC", f"{m['auc']:.3f}"),
        ("val recall (TPR)", f"{m['tpr']:.3f}"),
        ("val false-abort rate", f"{m['far']:.3f}"),
        ("val TP / FP / TN / FN", f"{m['tp']} / {m['fp']} / {m['tn']} / {m['fn']}"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


@cli_main("contactguard-fit")
def main(argv: list[str] | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    cfg = draccus.parse(config_class=FitConfig, args=argv)
    guard = fit(cfg)
    logger.info("wrote guard directory %s (tau=%.4f)", cfg.output_dir, guard.tau)


if __name__ == "__main__":
    main()
