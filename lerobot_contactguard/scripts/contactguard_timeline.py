"""contactguard-timeline: one picture per guarded episode from a decision log.

    contactguard-timeline --log=outputs/eval/contactguard_decisions.jsonl --output_dir=outputs/eval/timelines \
        --eval_info=outputs/eval/eval_info.json

``--log`` is a ``contactguard_guarded`` policy's ``--policy.decision_log`` (lerobot-rollout, lerobot-eval) or
contactguard-closed-loop's ``decisions.jsonl``. Writes ``timeline_<episode>.png`` per episode (all, or
``--episodes='[0,3]'``) into ``--output_dir``; ``--eval_info`` (lerobot-eval's ``eval_info.json``) adds each
episode's success to its title.
"""

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import draccus

from lerobot_contactguard.evaluation.timeline import (
    apply_eval_info,
    read_timelines,
    run_summary,
    write_timelines,
)
from lerobot_contactguard.scripts.cli import cli_main

logger = logging.getLogger("contactguard-timeline")


@dataclass
class TimelineConfig:
    """What contactguard-timeline draws.

    Attributes:
        log: the decision log (JSON lines).
        output_dir: where the pictures go. Default: the log's folder.
        episodes: episode indices to draw; None: every episode in the log. Default None.
        eval_info: lerobot-eval's eval_info.json, for the outcome of each episode. Default None.
        fps: control rate, shown on the tick axis (Hz). Default None.
    """

    log: Path | None = None
    output_dir: Path | None = None
    episodes: list[int] | None = None
    eval_info: Path | None = None
    fps: float | None = None


def run(cfg: TimelineConfig) -> list[Path]:
    """Draws the log's episodes; returns the picture paths."""
    if cfg.log is None:
        raise ValueError("--log is required: a decision log (--policy.decision_log, or decisions.jsonl).")
    if not Path(cfg.log).is_file():
        raise FileNotFoundError(f"--log={cfg.log} is not a file.")
    timelines = read_timelines(cfg.log)
    if cfg.episodes is not None:
        missing = sorted(set(cfg.episodes) - {t.episode for t in timelines})
        if missing:
            raise ValueError(
                f"episodes {missing} are not in {cfg.log}; it has {sorted({t.episode for t in timelines})}."
            )
        timelines = [t for t in timelines if t.episode in cfg.episodes]
    if cfg.eval_info is not None:
        apply_eval_info(timelines, json.loads(Path(cfg.eval_info).read_text()))
    summary = run_summary(cfg.log)
    if summary is not None and summary.get("decisions") == 0:
        logger.warning("%s: 0 decisions in %s ticks.", cfg.log, summary.get("ticks", "?"))
    return write_timelines(timelines, cfg.output_dir or Path(cfg.log).parent, fps=cfg.fps)


@cli_main("contactguard-timeline")
def main(argv: list[str] | None = None) -> None:
    """Console entry point: parse the flags, draw the episodes, print the picture paths."""
    paths = run(draccus.parse(config_class=TimelineConfig, args=argv))
    for path in paths:
        print(path)
    if not paths:
        logger.warning("no episode in the log.")


if __name__ == "__main__":
    main()
