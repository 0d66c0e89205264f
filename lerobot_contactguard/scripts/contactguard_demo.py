"""``contactguard-demo``: the whole ContactGuard pipeline on the built-in simulated grasp benchmark.

    contactguard-demo --output_dir=outputs/demo

Generates the benchmark, trains the world model(s) with ``lerobot-train``, lists the attempts, fits the
probe, evaluates offline, runs the closed-loop comparison, packages the guard for the Hub and writes one
report, whose path it prints. Finished steps are skipped on a rerun; ``--redo='[fit,evaluate]'`` reruns some.
"""

import logging
import sys

import draccus

from lerobot_contactguard.demo import DemoConfig, run_demo


def main(argv: list[str] | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        cfg = draccus.parse(DemoConfig, args=argv)
        report = run_demo(cfg)
    except (ValueError, FileNotFoundError, RuntimeError) as err:
        logging.error("%s", err)
        sys.exit(2)
    print(f"\nReport: {report.resolve()}")


if __name__ == "__main__":
    main()
