"""contactguard-closed-loop: the perturbed scripted pick policy with and without ContactGuard, in simulation.

    contactguard-closed-loop --guard_dir=outputs/guard --n_episodes=50 \
        --abort_modes='[pause_resume,hold,replan]' --pause_s=5 --output_dir=outputs/closed_loop

A thin driver of lerobot-eval: the scripted policy (``contactguard_scripted``) unguarded and composed with the
guard (``contactguard_guarded``) once per abort mode, each run by ``lerobot-eval --env.type=contactguard_aloha``
on the same seeds. Use the scene settings of the guard's training data (``--scene.image_height``,
``--scene.action_repeat``). Writes closed_loop.json, closed_loop.md, closed_loop.png, timeline_<episode>.png,
``policies/`` and ``runs/`` (each run's eval_info.json, outcomes.jsonl, decisions.jsonl, videos) in
``--output_dir`` (a new or empty folder, or one an earlier run wrote), all at once when the run is complete.
Ctrl-C ends it with exit status 130 and leaves the folder as it was.
"""

import logging
import sys

import draccus
from draccus.utils import ParsingError

from lerobot_contactguard.closed_loop import ClosedLoopConfig, run_closed_loop

logger = logging.getLogger("contactguard-closed-loop")


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", force=True)  # imports set WARNING
    cfg = None
    try:
        cfg = draccus.parse(config_class=ClosedLoopConfig)
        report = run_closed_loop(cfg)
    except ParsingError as err:  # draccus wraps the config's own ValueError
        raise SystemExit(f"contactguard-closed-loop: error: {err.__cause__ or err}") from err
    except (ValueError, KeyError, FileNotFoundError, FileExistsError, RuntimeError) as err:
        raise SystemExit(f"contactguard-closed-loop: error: {err}") from err
    except KeyboardInterrupt:
        where = "" if cfg is None else f" to {cfg.output_dir}"
        print(
            f"contactguard-closed-loop: interrupted; nothing was written{where} "
            "(the results of an earlier run there are unchanged).",
            file=sys.stderr,
        )
        raise SystemExit(130) from None
    print(report.to_markdown())
    logger.info("wrote %s", cfg.output_dir / "closed_loop.md")


if __name__ == "__main__":
    main()
