"""contactguard-train-predictor: the world model's second stage, the predictor on cached latents.

    contactguard-train-predictor --world_model=outputs/wm --datasets='[data/sim_wm,data/sim_train]' \
        --output_dir=outputs/wm_predictor --training.steps=3000

Freezes the encoder of a ``contactguard_wm`` trained by ``lerobot-train``, encodes every frame of the datasets
once, trains the action embedder and predictor on K-step open-loop windows and writes an ordinary
``contactguard_wm`` checkpoint into --output_dir (``contactguard-fit --world_model=<output_dir>`` loads it), with
``report.md``. ``--resume=true`` continues an interrupted run (Ctrl-C keeps the last checkpoint).
"""

import logging

import draccus

from lerobot_contactguard.scripts.cli import cli_main
from lerobot_contactguard.train_predictor import TrainPredictorConfig, run

logger = logging.getLogger("contactguard-train-predictor")


@cli_main("contactguard-train-predictor")
def main(argv: list[str] | None = None) -> None:
    cfg = draccus.parse(config_class=TrainPredictorConfig, args=argv)
    summary = run(cfg)
    before = summary["open_loop_error_before"]["rollout"][-1]
    after = summary["open_loop_error_after"]["rollout"][-1]
    logger.info(
        "wrote %s (kept step %d): held-out MSE at K %.4f -> %.4f",
        cfg.output_dir,
        summary["best_step"],
        before,
        after,
    )


if __name__ == "__main__":
    main()
