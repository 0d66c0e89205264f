"""contactguard-attempts: list the grasp attempts of a LeRobot dataset, with labels, so a user can check them.

    contactguard-attempts --dataset.root=../shared/data/piper_pick_pen --trigger.preset=piper \
        --labels.source=weak --output=attempts.json
"""

import csv
import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path

import draccus
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_contactguard.attempts import (
    DatasetSource,
    GripperTrigger,
    LabelConfig,
    TriggerConfig,
    extract_attempts,
    label_attempts,
)
from lerobot_contactguard.scripts.cli import cli_main

logger = logging.getLogger("contactguard-attempts")


@dataclass
class AttemptsConfig:
    """Options of contactguard-attempts.

    Attributes:
        dataset: the dataset to scan.
        trigger: gripper trigger (preset and overrides).
        labels: label source (``weak`` by default; ``none`` to list unlabelled attempts).
        k_pre: frames between the anchor t and the closure T_g. Default 15.
        n_context: C, history frames up to the anchor. Default 3.
        horizon: K, actions from the anchor. Default 30.
        output: where to write the attempts (``.json`` or ``.csv``); None = terminal only.
    """

    dataset: DatasetSource = field(default_factory=DatasetSource)
    trigger: TriggerConfig = field(default_factory=TriggerConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)
    k_pre: int = 15
    n_context: int = 3
    horizon: int = 30
    output: Path | None = None

    def __post_init__(self) -> None:
        if self.output is not None and Path(self.output).suffix.lower() not in (".json", ".csv"):
            raise ValueError(f"--output must end in .json or .csv, got {self.output}.")


def find_attempts(cfg: AttemptsConfig) -> tuple[LeRobotDataset, GripperTrigger, list, list]:
    """Loads the dataset, extracts and labels its attempts; raises if there are none."""
    dataset = cfg.dataset.load()
    trigger = cfg.trigger.build(dataset.meta.names.get("action"))
    attempts, skipped = extract_attempts(dataset, trigger, cfg.k_pre, cfg.n_context, cfg.horizon)
    if not attempts:
        raise ValueError(
            f"No grasp attempts found in {dataset.root} with trigger {trigger.to_dict()} "
            f"(k_pre={cfg.k_pre}, C={cfg.n_context}, K={cfg.horizon}); {len(skipped)} closures skipped."
        )
    return dataset, trigger, label_attempts(attempts, dataset, cfg.labels, trigger), skipped


def format_table(attempts: list, skipped: list, fps: float) -> str:
    """A plain-text table of attempts, then the skipped closures."""
    lines = [
        f"{'episode':>7} {'attempt':>7} {'closure':>7} {'t (s)':>7} {'anchor':>6} {'label':>8} {'source':>13}"
    ]
    for a in attempts:
        label = {None: "-", 0: "success", 1: "failure"}[a.label]
        source = a.label_source or "-"
        lines.append(
            f"{a.episode_index:>7} {a.attempt_index:>7} {a.closure_frame:>7} {a.closure_frame / fps:>7.2f} "
            f"{a.anchor_frame:>6} {label:>8} {source:>13}"
        )
    lines += [f"skipped: episode {s.episode_index} closure {s.closure_frame}: {s.reason}" for s in skipped]
    return "\n".join(lines)


def write_output(
    path: Path, cfg: AttemptsConfig, trigger: GripperTrigger, attempts: list, skipped: list
) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".csv":
        with path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(attempts[0].to_dict()))
            writer.writeheader()
            writer.writerows(a.to_dict() for a in attempts)
        return
    report = {
        "dataset": str(cfg.dataset.root),
        "trigger": trigger.to_dict(),
        "k_pre": cfg.k_pre,
        "n_context": cfg.n_context,
        "horizon": cfg.horizon,
        "labels": json.loads(json.dumps(asdict(cfg.labels), default=str)),
        "attempts": [a.to_dict() for a in attempts],
        "skipped": [s._asdict() for s in skipped],
    }
    path.write_text(json.dumps(report, indent=2))


def run(cfg: AttemptsConfig) -> list:
    dataset, trigger, attempts, skipped = find_attempts(cfg)
    print(format_table(attempts, skipped, dataset.fps))
    n_fail = sum(a.label == 1 for a in attempts)
    n_ok = sum(a.label == 0 for a in attempts)
    logger.info(
        "%d attempts (%d failures, %d successes, %d unlabelled), %d skipped closures",
        len(attempts),
        n_fail,
        n_ok,
        len(attempts) - n_fail - n_ok,
        len(skipped),
    )
    if cfg.output is not None:
        write_output(Path(cfg.output), cfg, trigger, attempts, skipped)
        logger.info("wrote %s", cfg.output)
    return attempts


@cli_main("contactguard-attempts")
def main(argv: list[str] | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    run(draccus.parse(config_class=AttemptsConfig, args=argv))


if __name__ == "__main__":
    main()
