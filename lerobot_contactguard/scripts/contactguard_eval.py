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
from itertools import combinations, product
from pathlib import Path

import draccus

from lerobot_contactguard.attempts import DatasetSource
from lerobot_contactguard.attempts.dataset_files import (
    EpisodeSelection,
    check_episode_selection,
    episodes_per_root,
    missing_datasets,
    name_episodes,
    shared_episodes,
)
from lerobot_contactguard.attempts.labels import LabelConfig
from lerobot_contactguard.evaluation.ablations import AblationConfig
from lerobot_contactguard.evaluation.baselines import SINGLE_VIEW, WITH_STATE, BaselineConfig
from lerobot_contactguard.evaluation.cross_validation import CVConfig
from lerobot_contactguard.evaluation.data import check_held_out, load_splits, load_variants
from lerobot_contactguard.evaluation.evaluate import EvaluationConfig, evaluate_guard
from lerobot_contactguard.evaluation.held_out import SPLIT_NAMES, ThresholdConfig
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
    test_episodes: EpisodeSelection = None
    """Episode indices of the one --test root, or one entry per --test root (a list, or null for all of it);
    None: all. With a single dataset, the episodes the guard was neither fit nor thresholded on (its
    contactguard-fit --train.episodes and --val.episodes)."""
    train_episodes: EpisodeSelection = None
    """Episodes of the --train roots, as --test_episodes (None: all): the guard's --train.episodes."""
    val_episodes: EpisodeSelection = None
    """Episodes of the --val roots, as --test_episodes (None: all): the guard's --val.episodes."""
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
        self._check_disjoint_splits()
        if self.cross_fit is not None:  # before any attempt is encoded
            self._check_test_unseen(read_summary(self.cross_fit, "--cross_fit"))
        out = Path(self.output_dir)
        if out.is_dir() and any(out.iterdir()):
            raise FileExistsError(
                f"output_dir {out} is not empty: a report written there would mix with what it holds; choose a "
                "new folder (nothing was changed)."
            )

    def sources(self) -> dict[str, list[DatasetSource]]:
        """Each split's datasets: its roots, each with its ``--<split>_episodes`` where given."""
        sources = {}
        for split in SPLIT_NAMES:
            roots, flag = getattr(self, split), f"--{split}_episodes"
            episodes = episodes_per_root(len(roots), getattr(self, f"{split}_episodes"), flag, f"--{split}")
            sources[split] = [DatasetSource(root=r, episodes=e) for r, e in zip(roots, episodes, strict=True)]
        return sources

    def _check_disjoint_splits(self) -> None:
        """Each ``--<split>_episodes`` selects episodes its split's roots have, and no two splits read
        an episode of one dataset: the baselines would be fit or thresholded on the attempts they are scored
        on, and the CV, which pools the splits, would count them twice."""
        for split in SPLIT_NAMES:
            episodes = getattr(self, f"{split}_episodes")
            check_episode_selection(getattr(self, split), episodes, f"--{split}_episodes", f"--{split}")
        sources = self.sources()
        for a, b in combinations(SPLIT_NAMES, 2):
            for x, y in product(sources[a], sources[b]):
                shared = shared_episodes((x.root, x.episodes), (y.root, y.episodes))
                if shared:
                    raise ValueError(
                        f"--{a}={x.root} and --{b}={y.root} both read episodes {name_episodes(shared)}: "
                        "the baselines would be scored on attempts they were fit or thresholded on, and the "
                        f"CV would count them twice. Give disjoint --{a}_episodes and --{b}_episodes of the "
                        "dataset, or other roots."
                    )

    def _check_test_unseen(self, stage2: dict) -> None:
        """Refuse test episodes that the --cross_fit second stage fit its forecaster on (its
        ``train_predictor.json`` datasets and episodes): their forecasts could recall their real futures."""
        roots = [Path(root) for root in stage2["datasets"]]
        episodes = episodes_per_root(len(roots), stage2.get("dataset_episodes"), "--episodes", "--datasets")
        fitted = list(zip(roots, episodes, strict=True))
        for test in self.sources()["test"]:
            for root, episodes in fitted:
                shared = shared_episodes((test.root, test.episodes), (root, episodes))
                if shared:
                    raise ValueError(
                        f"--test={test.root} reads episodes {name_episodes(shared)} that the second stage in "
                        f"--cross_fit={self.cross_fit} was fit on (train_predictor.json datasets {root}): their "
                        "forecasts can recall their real futures, so the test table would overstate the guard. "
                        "Fit the second stage without the test episodes (contactguard-train-predictor "
                        "--episodes, one list per --datasets root)."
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
    sources = cfg.sources()
    check_held_out(guard, sources["test"])
    if guard.probe.metadata.get("fit_on") == "future" and not cfg.future_frames and cfg.cv.enabled:
        raise ValueError(
            f"{cfg.guard}: its probe was fit on the real z_{{t+K}} (contactguard-fit --fit_on=future), and "
            "the CV refits it so: --future_frames=false leaves those latents out; drop it or pass "
            "--cv.enabled=false."
        )
    logger.info(
        "guard %s: tau=%.3f, k_pre=%d, K=%d", cfg.guard, guard.tau, guard.config.k_pre, guard.config.horizon
    )
    splits = load_splits(sources, guard.world_model, guard, cfg.labels, cfg.future_frames)
    checkpoints = {
        SINGLE_VIEW: cfg.baselines.single_view_world_model,
        WITH_STATE: cfg.baselines.state_world_model,
    }
    variants = load_variants(checkpoints, sources, guard, cfg.labels, cfg.future_frames, cfg.device)
    provenance = {
        "package_version": __version__,
        "guard": str(cfg.guard),
        "world_model_fingerprint": guard.fingerprint,
        "k_pre": guard.config.k_pre,
        "horizon": guard.config.horizon,
        "datasets": {split: [str(p) for p in getattr(cfg, split)] for split in SPLIT_NAMES},
        "episodes": {split: getattr(cfg, f"{split}_episodes") for split in SPLIT_NAMES},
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
