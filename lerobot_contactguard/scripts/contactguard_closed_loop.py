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

import draccus

from lerobot_contactguard.closed_loop import ClosedLoopConfig, run_closed_loop
from lerobot_contactguard.scripts.cli import USER_INTERRUPT, cli_main

logger = logging.getLogger("contactguard-closed-loop")


@cli_main("contactguard-closed-loop", errors=(RuntimeError,))  # RuntimeError: a lerobot-eval run failed
def main(argv: list[str] | None = None) -> None:
    """Console entry point: parse the flags, run the closed loop, print the report; an interrupt says that
    ``output_dir`` was left as it was."""
    cfg = draccus.parse(config_class=ClosedLoopConfig, args=argv)
    try:
        report = run_closed_loop(cfg)
    except KeyboardInterrupt as err:
        raise KeyboardInterrupt(
            f"{str(err) or USER_INTERRUPT}; nothing was written to {cfg.output_dir} "
            "(the results of an earlier run there are unchanged)"
        ) from err
    print(report.to_markdown())
    logger.info("wrote %s", cfg.output_dir / "closed_loop.md")


if __name__ == "__main__":
    main()
