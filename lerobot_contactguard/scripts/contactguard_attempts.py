"""contactguard-attempts: list the grasp attempts of a LeRobot dataset, with labels, so a user can check them.

    contactguard-attempts --dataset.root=../shared/data/piper_pick_pen --trigger.preset=piper \
        --labels.source=weak --output=attempts.json
"""

import csv
import json
import logging
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import draccus

from lerobot_contactguard.attempts import (
    DatasetSource,
    GraspAttempt,
    LabelConfig,
    check_window,
    find_attempts,
)
from lerobot_contactguard.robots.trigger import GripperTrigger, TriggerConfig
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
        output: where to write the attempts (``.json`` or ``.csv``); None = terminal only. An existing file
            is refused, and so are the label file and a path inside the dataset.
        overwrite: replace an existing ``output`` that contactguard-attempts wrote itself (never another
            file). Default False.
    """

    dataset: DatasetSource = field(default_factory=DatasetSource)
    trigger: TriggerConfig = field(default_factory=TriggerConfig)
    labels: LabelConfig = field(default_factory=LabelConfig)
    k_pre: int = 15
    n_context: int = 3
    horizon: int = 30
    output: Path | None = None
    overwrite: bool = False

    def __post_init__(self) -> None:
        check_window(self.k_pre, self.n_context, self.horizon)
        if self.output is not None:
            check_output(Path(self.output), self)


WRITTEN_BY = "contactguard-attempts"
CSV_COLUMNS = [f.name for f in fields(GraspAttempt)]


def check_output(path: Path, cfg: AttemptsConfig) -> None:
    """Refuses an output that would replace a file contactguard-attempts did not write (the label file
    above all), or write into the dataset."""
    if path.suffix.lower() not in (".json", ".csv"):
        raise ValueError(f"--output must end in .json or .csv, got {path}.")
    resolved = path.resolve()
    if cfg.labels.path is not None and resolved == Path(cfg.labels.path).resolve():
        raise ValueError(
            f"--output={path} is the label file --labels.path: writing it would replace the labels (and "
            "drop rows and columns of yours); choose another --output."
        )
    if cfg.dataset.root is not None and resolved.is_relative_to(Path(cfg.dataset.root).resolve()):
        raise ValueError(f"--output={path} is inside the dataset {cfg.dataset.root}; write it elsewhere.")
    if path.exists() and not cfg.overwrite:
        raise FileExistsError(
            f"--output={path} exists; choose a new file, or pass --overwrite=true to replace an output of "
            f"{WRITTEN_BY}."
        )
    if path.exists() and not written_by_us(path):
        raise FileExistsError(
            f"--output={path} exists and was not written by {WRITTEN_BY}; refusing to overwrite it even with "
            "--overwrite=true. Choose a new file."
        )


def written_by_us(path: Path) -> bool:
    """True for a JSON report with our ``written_by`` mark, or a CSV with exactly our columns."""
    if not path.is_file():
        return False
    try:
        if path.suffix.lower() == ".json":
            report = json.loads(path.read_text())
            return isinstance(report, dict) and report.get("written_by") == WRITTEN_BY
        with path.open(newline="") as f:
            return next(csv.reader(f), None) == CSV_COLUMNS
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, csv.Error):
        return False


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
    """Writes the attempts (atomically: a failure leaves the old file as it was)."""
    check_output(path, cfg)  # again: the file may have appeared while the dataset was read
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    if path.suffix.lower() == ".csv":
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
            writer.writeheader()
            writer.writerows(a.to_dict() for a in attempts)
        tmp.replace(path)
        return
    report = {
        "written_by": WRITTEN_BY,
        "dataset": str(cfg.dataset.root),
        "trigger": trigger.to_dict(),
        "k_pre": cfg.k_pre,
        "n_context": cfg.n_context,
        "horizon": cfg.horizon,
        "labels": json.loads(json.dumps(asdict(cfg.labels), default=str)),
        "attempts": [a.to_dict() for a in attempts],
        "skipped": [s._asdict() for s in skipped],
    }
    tmp.write_text(json.dumps(report, indent=2))
    tmp.replace(path)


def run(cfg: AttemptsConfig) -> list:
    found = find_attempts(cfg.dataset, cfg.trigger, cfg.labels, cfg.k_pre, cfg.n_context, cfg.horizon)
    attempts, skipped = found.attempts, found.skipped
    print(format_table(attempts, skipped, found.dataset.fps))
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
        write_output(Path(cfg.output), cfg, found.trigger, attempts, skipped)
        logger.info("wrote %s", cfg.output)
    return attempts


@cli_main("contactguard-attempts")
def main(argv: list[str] | None = None) -> None:
    run(draccus.parse(config_class=AttemptsConfig, args=argv))


if __name__ == "__main__":
    main()
