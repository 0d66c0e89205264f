"""contactguard-fit: fit the failure probe and tau on a world model's latents and write a guard directory.

    contactguard-fit --world_model=outputs/wm/checkpoints/last/pretrained_model \
        --train.root=data/sim_train --val.root=data/sim_val --labels.source=sim \
        --trigger.preset=aloha_sim --output_dir=outputs/guard

``--tau_from=out_of_fold`` chooses tau on out-of-fold scores of the training and validation attempts instead
(``--val.root`` then optional; ``--cross_fit=<train_predictor dir>`` when the forecaster saw those episodes).
The scores that choose tau also calibrate P(fail) (a Platt map; tau is mapped with it, so every decision stays).
"""

import draccus

from lerobot_contactguard.fit import FitConfig, fit_guard
from lerobot_contactguard.probe import FailureProbe
from lerobot_contactguard.scripts.cli import cli_main


def format_summary(probe: FailureProbe, counts: dict) -> str:
    """The split sizes, tau and the metrics of the scores that chose it, one aligned row each."""
    m = probe.val_metrics
    chose = "val" if counts.get("tau_from", "val") == "val" else "out-of-fold"
    rows = [
        ("train attempts (failures)", f"{counts['train_attempts']} ({counts['train_failures']})"),
        ("val attempts (failures)", f"{counts['val_attempts']} ({counts['val_failures']})"),
        (
            "probe C",
            f"{probe.C:g} (" + ("fixed" if not probe.cv_auc else f"chosen by {probe.C_chosen_by}") + ")",
        ),
        (f"tau ({tau_rule(probe)})", f"{probe.tau:.4f}"),
        (f"tau on resampled {chose} (90 %)", f"{m['tau_low']:.4f} .. {m['tau_high']:.4f}"),
        (f"{chose} AUC", f"{m['auc']:.3f}"),
        (f"{chose} recall (TPR)", f"{m['tpr']:.3f}"),
        (f"{chose} false-abort rate", f"{m['far']:.3f}"),
        (f"{chose} TP / FP / TN / FN", f"{m['tp']} / {m['fp']} / {m['tn']} / {m['fn']}"),
    ]
    calibration = probe.calibration
    rows.append(
        (
            f"P(fail) calibrated on {chose}",
            "no (the scores rank backwards)"
            if calibration is None
            else f"sigmoid({calibration['slope']:.3g} x logit {calibration['offset']:+.3g})",
        )
    )
    if "fold_assignments" in m:
        rows.append(
            ("out-of-fold scores", f"{m['attempts']} attempts x {m['fold_assignments']} fold assignments")
        )
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)


def tau_rule(probe: FailureProbe) -> str:
    """How tau was chosen, e.g. ``youden, median of 300 resamples``."""
    resamples = probe.val_metrics.get("tau_resamples", 0)
    return probe.threshold_method + (f", median of {resamples} resamples" if resamples else "")


@cli_main("contactguard-fit")
def main(argv: list[str] | None = None) -> None:
    guard = fit_guard(draccus.parse(config_class=FitConfig, args=argv))
    print(format_summary(guard.probe, guard.metadata.probe_training))


if __name__ == "__main__":
    main()
