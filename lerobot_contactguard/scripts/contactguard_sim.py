"""``contactguard-sim``: generate the simulated grasp benchmark (LeRobot v3 datasets) and its report.

Example:
    contactguard-sim --output_dir=outputs/cg_sim --workers=2 --scene.image_height=96 --scene.image_width=96
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass

import datasets
import draccus

from lerobot_contactguard.scripts.cli import TIMED_LOG_FORMAT, cli_main
from lerobot_contactguard.sim.generate import SPLITS, EncoderFailed, GenerationConfig, generate
from lerobot_contactguard.sim.report import write_report

logger = logging.getLogger("contactguard-sim")


@dataclass
class SimCommandConfig(GenerationConfig):
    """``contactguard-sim`` flags: every ``GenerationConfig`` field, plus:

    Attributes:
        report: write ``<output_dir>/report`` (JSON, Markdown, PNG) after generation. Default True.
    """

    report: bool = True


def total_frames(roots) -> int:
    """Frames saved in the datasets at ``roots`` (those that exist)."""
    infos = [r / "meta" / "info.json" for r in roots]
    return sum(json.loads(p.read_text())["total_frames"] for p in infos if p.is_file())


def run(cfg: SimCommandConfig) -> dict:
    """Generate, then report; returns the report dict (or the split roots without a report).

    The speed counts only the frames this run wrote (a resumed run skips what was saved before)."""
    before = total_frames(cfg.output_dir / s for s in SPLITS)
    start = time.perf_counter()
    roots = generate(cfg)
    seconds = time.perf_counter() - start
    frames = total_frames(roots.values())
    new = frames - before
    logger.info(
        "generated %d new frames (%d in all) in %.1f s (%.1f frames/s)", new, frames, seconds, new / seconds
    )
    if not cfg.report:
        return {split: str(root) for split, root in roots.items()}
    extra = {
        "generation_seconds": round(seconds, 1),
        "frames": frames,
        "frames_generated": new,
        "frames_per_s": round(new / seconds, 1),
    }
    report = write_report(cfg.output_dir, [s for s in SPLITS if cfg.episodes_per_split()[s] > 0], extra)
    logger.info("report: %s", cfg.output_dir / "report" / "report.md")
    return report


@cli_main("contactguard-sim", errors=(EncoderFailed,), log_format=TIMED_LOG_FORMAT)
def main(argv: list[str] | None = None) -> None:
    """Console entry point; bad input and a failed video encoder end with a one-line error and exit code 2,
    interruptions with exit code 130."""
    datasets.disable_progress_bars()  # one tqdm bar (episodes) instead of one per saved episode
    run(draccus.parse(SimCommandConfig, args=argv))


if __name__ == "__main__":
    main()
