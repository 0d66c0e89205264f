"""contactguard-compare: the results of several runs side by side, e.g. the demo on two benchmark seeds.

    contactguard-compare --runs='[outputs/demo,outputs/demo4242]' --output_dir=outputs/compare
    contactguard-compare --runs='[outputs/demo,outputs/closed_loop_80]' --output_dir=outputs/compare_80
    contactguard-compare --runs='[outputs/demo,outputs/demo_k5]' --output_dir=outputs/compare_k5  # two anchors

Writes ``compare.json`` and ``compare.md`` (CV and test AUC, the bootstrap difference against the reference and
whether it replicates, the closed loop with what any tau would have given on its first decisions against
``--targets.prevention`` / ``--targets.false_abort_rate``, what the benchmark's perturbations decide, and a SHA-256
of each benchmark split's and each stage's files, so two runs that hold the same contents read alike, per run).
Two closed loops of the same episodes whose guards decide at different ``k_pre`` are also read as one guard that
decides twice: what any pair of taus would have given it.
"""

import logging
from dataclasses import dataclass, field
from pathlib import Path

import draccus

from lerobot_contactguard.evaluation.closed_loop import OperatingTargets
from lerobot_contactguard.evaluation.compare import write_comparison
from lerobot_contactguard.scripts.cli import cli_main

logger = logging.getLogger("contactguard-compare")


@dataclass
class CompareConfig:
    """What contactguard-compare reads and where it writes.

    Attributes:
        runs: contactguard-demo output folders, contactguard-eval ones or contactguard-closed-loop ones (a
            closed loop alone, e.g. a longer one of a demo's guard), at least two.
        output_dir: where ``compare.json`` and ``compare.md`` go. Default ``outputs/compare``.
        targets: the operating point every closed loop's first decisions are read against (fractions).
            Default 0.6 prevented / 0.1 false aborts.
    """

    runs: list[Path] = field(default_factory=list)
    output_dir: Path = Path("outputs/compare")
    targets: OperatingTargets = field(default_factory=OperatingTargets)


@cli_main("contactguard-compare")
def main(argv: list[str] | None = None) -> None:
    """Console entry point: parse the flags, compare, write; bad input exits with its reason."""
    cfg = draccus.parse(config_class=CompareConfig, args=argv)
    write_comparison(cfg.runs, cfg.output_dir, cfg.targets)
    logger.info("wrote %s", Path(cfg.output_dir) / "compare.md")


if __name__ == "__main__":
    main()
