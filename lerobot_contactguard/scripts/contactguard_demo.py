"""``contactguard-demo``: the whole ContactGuard pipeline on the built-in simulated grasp benchmark.

    contactguard-demo --output_dir=outputs/demo

Generates the benchmark, trains the world model(s) with ``lerobot-train``, lists the attempts, fits the
probe, evaluates offline, runs the closed-loop comparison, packages the guard for the Hub and writes one
report, whose path it prints. Finished steps are skipped on a rerun; ``--redo='[fit,evaluate]'`` reruns some.
"""

import draccus

from lerobot_contactguard.demo import DemoConfig, run_demo
from lerobot_contactguard.scripts.cli import TIMED_LOG_FORMAT, cli_main


@cli_main(
    "contactguard-demo", errors=(RuntimeError,), log_format=TIMED_LOG_FORMAT
)  # RuntimeError: a pipeline step failed (its log is named)
def main(argv: list[str] | None = None) -> None:
    report = run_demo(draccus.parse(DemoConfig, args=argv))
    print(f"\nReport: {report.resolve()}")


if __name__ == "__main__":
    main()
