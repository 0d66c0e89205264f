"""contactguard-closed-loop: the perturbed scripted pick policy with and without ContactGuard, in simulation.

    contactguard-closed-loop --guard_dir=outputs/guard --n_episodes=50 \
        --abort_modes='[pause_resume,hold,replan]' --pause_s=5 --output_dir=outputs/closed_loop

Use the scene settings of the guard's training data (``--scene.image_height``, ``--scene.action_repeat``).
Writes closed_loop.json, closed_loop.md, closed_loop.png and decisions.jsonl in ``--output_dir``.
"""

import logging

import draccus
from draccus.utils import ParsingError

from lerobot_contactguard.evaluation.closed_loop import ClosedLoopConfig, run_closed_loop

logger = logging.getLogger("contactguard-closed-loop")


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    try:
        cfg = draccus.parse(config_class=ClosedLoopConfig)
        report = run_closed_loop(cfg)
    except ParsingError as err:  # draccus wraps the config's own ValueError
        raise SystemExit(f"contactguard-closed-loop: error: {err.__cause__ or err}") from err
    except (ValueError, KeyError, FileNotFoundError) as err:
        raise SystemExit(f"contactguard-closed-loop: error: {err}") from err
    print(report.to_markdown())
    logger.info("wrote %s", cfg.output_dir / "closed_loop.md")


if __name__ == "__main__":
    main()
