"""contactguard-eval: evaluate a guard on held-out attempts against the paper's baselines and ablations.

    contactguard-eval --guard=outputs/guard --test='[data/sim_test]' --train='[data/sim_train]' \
        --val='[data/sim_val]' --labels.source=sim --output_dir=outputs/eval

Writes metrics.json, report.md, roc.png, p_fail_hist.png and ablations.png into --output_dir. Without
--train/--val only the guard (frozen probe and tau) and its frozen-probe ablations run; the fitted baselines
are reported as not run.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import draccus

from lerobot_contactguard.attempts.dataset_files import missing_datasets
from lerobot_contactguard.attempts.labels import LabelConfig
from lerobot_contactguard.evaluation.ablations import AblationConfig
from lerobot_contactguard.evaluation.baselines import SINGLE_VIEW, WITH_STATE, BaselineConfig
from lerobot_contactguard.evaluation.cross_validation import CVConfig
from lerobot_contactguard.evaluation.data import check_held_out, load_splits, load_variants
from lerobot_contactguard.evaluation.evaluate import EvaluationConfig, evaluate_guard
from lerobot_contactguard.evaluation.held_out import ThresholdConfig
from lerobot_contactguard.evaluation.report import EvaluationResults, write_outputs
from lerobot_contactguard.guard import ContactGuard
from lerobot_contactguard.scripts.cli import cli_main
from lerobot_contactguard.train_predictor import read_summary
from lerobot_contactguard.version import __version__

logger = logging.getLogger("contactguard-eval")


@dataclass
class EvalConfig:
    """Options of contactguard-eval."""

    guard: Path
    """Guard directory written by contactguard-fit (guard.json, probe.safetensors, world_model/)."""
    test: list[Path]
    """Held-out test dataset root(s): never seen by the world model, the probe or its threshold."""
    train: list[Path] = field(default_factory=list)
    """Dataset root(s) the baselines are fit on (the guard's training split); empty: baselines not run."""
    val: list[Path] = field(default_factory=list)
    """Dataset root(s) the baselines choose tau on (the guard's validation split)."""
    labels: LabelConfig = field(default_factory=LabelConfig)
    """Where attempt labels come from (`--labels.source=sim` for contactguard-sim datasets)."""
    output_dir: Path = Path("outputs/contactguard_eval")
    """Folder for metrics.json, report.md and the PNG plots (created)."""
    device: str = "cpu"
    """Torch device of the world models."""
    future_frames: bool = True
    """Also encode the K frames after each anchor: the oracle row (probe on the real z_{t+K}) and the
    rollout-error section need them; false skips both (encoding takes about K / C times longer with them)."""
    threshold: str | None = None
    """tau rule of the fitted baselines: "youden" or "far"; None: the rule the guard's probe used."""
    target_far: float = 0.1
    """Target validation false-abort rate for threshold="far"."""
    tau_resamples: int = 300
    """With --threshold: tau is the median of the rule's taus on this many resamples of the validation split
    (0: the rule on the split itself)."""
    baselines: BaselineConfig = field(default_factory=BaselineConfig)
    ablations: AblationConfig = field(default_factory=AblationConfig)
    cv: CVConfig = field(default_factory=CVConfig)
    cross_fit: Path | None = None
    """The contactguard-train-predictor output folder the guard's world model was written to (with
    --forecaster.fit=true): the guard's CV row then scores every pooled attempt of an episode the forecaster
    was fit on by a refit that left the episode out; None scores the deployed forecaster's forecasts."""

    def __post_init__(self) -> None:
        if not self.test:
            raise ValueError("--test must name at least one held-out dataset root")
        if bool(self.train) != bool(self.val):
            raise ValueError(
                f"pass both --train and --val or neither; got train={self.train}, val={self.val}"
            )
        flags = {"--test": self.test, "--train": self.train, "--val": self.val}
        missing = {flag: missing_datasets(roots) for flag, roots in flags.items()}
        if any(missing.values()):
            named = "; ".join(f"{flag} {roots}" for flag, roots in missing.items() if roots)
            raise FileNotFoundError(f"not a LeRobot dataset (no meta/info.json): {named}")
        if self.cross_fit is not None:
            read_summary(self.cross_fit, "--cross_fit")  # before any attempt is encoded
        out = Path(self.output_dir)
        if out.is_dir() and any(out.iterdir()):
            raise FileExistsError(
                f"output_dir {out} is not empty: a report written there would mix with what it holds; choose a "
                "new folder (nothing was changed)."
            )

    def evaluation(self) -> EvaluationConfig:
        threshold = (
            None
            if self.threshold is None
            else ThresholdConfig(self.threshold, self.target_far, self.tau_resamples)
        )
        return EvaluationConfig(threshold, self.baselines, self.ablations, self.cv, self.cross_fit)


def run(cfg: EvalConfig) -> EvaluationResults:
    guard = ContactGuard.from_pretrained(cfg.guard, device=cfg.device)
    check_held_out(guard, cfg.test)
    if guard.probe.metadata.get("fit_on") == "future" and not cfg.future_frames and cfg.cv.enabled:
        raise ValueError(
            f"{cfg.guard}: its probe was fit on the real z_{{t+K}} (contactguard-fit --fit_on=future), and "
            "the CV refits it so: --future_frames=false leaves those latents out; drop it or pass "
            "--cv.enabled=false."
        )
    logger.info(
        "guard %s: tau=%.3f, k_pre=%d, K=%d", cfg.guard, guard.tau, guard.config.k_pre, guard.config.horizon
    )
    roots = {"test": cfg.test, "train": cfg.train, "val": cfg.val}
    splits = load_splits(roots, guard.world_model, guard, cfg.labels, cfg.future_frames)
    checkpoints = {
        SINGLE_VIEW: cfg.baselines.single_view_world_model,
        WITH_STATE: cfg.baselines.state_world_model,
    }
    variants = load_variants(checkpoints, roots, guard, cfg.labels, cfg.future_frames, cfg.device)
    provenance = {
        "package_version": __version__,
        "guard": str(cfg.guard),
        "world_model_fingerprint": guard.fingerprint,
        "k_pre": guard.config.k_pre,
        "horizon": guard.config.horizon,
        "datasets": {
            "test": [str(p) for p in cfg.test],
            "train": [str(p) for p in cfg.train],
            "val": [str(p) for p in cfg.val],
        },
        "labels": cfg.labels.source,
    }
    results = evaluate_guard(guard.world_model, guard.probe, splits, cfg.evaluation(), variants, provenance)
    paths = write_outputs(results, Path(cfg.output_dir))
    for name, path in paths.items():
        logger.info("wrote %s: %s", name, path)
    return results


@cli_main("contactguard-eval")
def main(argv: list[str] | None = None) -> None:
    """Console entry point: parse the flags, evaluate, write the outputs; bad input exits with its reason."""
    run(draccus.parse(config_class=EvalConfig, args=argv))


if __name__ == "__main__":
    main()
