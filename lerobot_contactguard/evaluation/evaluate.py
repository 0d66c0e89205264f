"""One evaluation of a guard: held-out table, ablations, counterfactual swap and the cross-validation protocol.

Inputs are a world model, the guard's fitted probe and AttemptFeatures per split (see `data.py` to build them
from datasets); output is an `EvaluationResults` for `report.write_outputs`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from scipy.stats import mannwhitneyu
from tqdm.auto import tqdm

from lerobot_contactguard.evaluation.ablations import AblationConfig, counterfactual_swap, run_ablations
from lerobot_contactguard.evaluation.baselines import (
    GUARD,
    ORACLE,
    RND,
    SINGLE_VIEW,
    WITH_STATE,
    BaselineConfig,
    baseline_methods,
    guard_method,
    probe_family,
    refit_guard_method,
    row_probe_config,
    world_model_method,
)
from lerobot_contactguard.evaluation.cross_fit import CrossFitter
from lerobot_contactguard.evaluation.cross_validation import (
    CVConfig,
    out_of_fold_scores,
    paired_bootstrap_auc_difference,
    per_seed_auc,
)
from lerobot_contactguard.evaluation.held_out import (
    MethodResult,
    NotRun,
    Splits,
    ThresholdConfig,
    evaluate_method,
)
from lerobot_contactguard.evaluation.methods import Method, check_same_world_model
from lerobot_contactguard.evaluation.metrics import (
    auc_by_kind,
    auc_within_groups,
    check_binary_labels,
    roc_auc,
)
from lerobot_contactguard.evaluation.out_of_fold import TAU_FOLD_SEEDS, TAU_FOLDS, ForecastChosenCProbe
from lerobot_contactguard.evaluation.readout import readout_along_horizon
from lerobot_contactguard.evaluation.report import CVRow, EvaluationResults
from lerobot_contactguard.probe import FailureProbe, ProbeConfig
from lerobot_contactguard.world_model.latent_training import rollout_step_errors

logger = logging.getLogger(__name__)


@dataclass
class EvaluationConfig:
    """What to measure beyond the guard's own held-out metrics."""

    threshold: ThresholdConfig | None = None
    """How the fitted baselines choose tau on validation; None: the way the guard's probe chose its tau."""
    baselines: BaselineConfig = field(default_factory=BaselineConfig)
    """Comparison rows."""
    ablations: AblationConfig = field(default_factory=AblationConfig)
    """Corrupted-chunk ablations and the counterfactual swap."""
    cv: CVConfig = field(default_factory=CVConfig)
    """The seeds x folds protocol and the paired bootstrap."""
    cross_fit: Path | None = None
    """The contactguard-train-predictor output the guard's world model (with a forecaster) was written to: the
    guard's CV row then scores each pooled attempt on the forecast of a refit that left its episode out
    (``evaluation/cross_fit.py``); None scores the deployed forecaster's, which saw the non-test episodes."""


@dataclass(frozen=True)
class WorldModelVariant:
    """Another world model's encodings of the same attempts (single view, with state), or why it is absent."""

    name: str
    world_model: object | None = None
    splits: Splits | None = None
    reason: str = ""


def guard_threshold(probe: FailureProbe) -> ThresholdConfig:
    """The guard's own threshold rule, so baselines are thresholded like the guard."""
    method = probe.threshold_method or "youden"
    target_far = float(probe.val_metrics.get("target_far", probe.config.target_far))
    return ThresholdConfig(method, target_far, int(probe.val_metrics.get("tau_resamples", 0)))


def zero_action(world_model) -> np.ndarray:
    """(A,) the normalised image of the command 0 in robot units."""
    with torch.no_grad():
        return world_model.normalize_actions(torch.zeros(world_model.action_dim)).cpu().numpy()


def same_attempts(a: Splits, b: Splits, name: str) -> None:
    """Raise unless b encodes the same attempts as a (same episodes, attempts and labels per split)."""
    for split, feats in a.present().items():
        other = getattr(b, split)
        keys = ("episode_index", "attempt_index", "labels")
        if other is None or any(not np.array_equal(getattr(feats, k), getattr(other, k)) for k in keys):
            raise ValueError(
                f"{name}: its {split} attempts differ from the guard's; encode the same datasets"
            )


def held_out(
    world_model, probe: FailureProbe, splits: Splits, cfg: EvaluationConfig, variants: list[WorldModelVariant]
) -> tuple[list[MethodResult | NotRun], dict[str, Method]]:
    """The held-out table (guard first) and the methods that ran on the guard's encodings."""
    threshold = cfg.threshold or guard_threshold(probe)
    rows_config = row_probe_config(cfg.baselines, probe.config)
    methods = [guard_method(world_model, probe), *baseline_methods(cfg.baselines, world_model, rows_config)]
    missing_future = future_missing(splits)
    rows = [
        NotRun(m.name, missing_future)
        if m.name == ORACLE and missing_future
        else evaluate_method(m, splits, threshold)
        for m in tqdm(methods, desc="held-out methods")
    ]
    if missing_future:  # the oracle cannot be cross-validated or swapped either
        methods = [m for m in methods if m.name != ORACLE]
    for variant in variants:
        if variant.world_model is None:
            rows.append(NotRun(variant.name, variant.reason))
            continue
        same_attempts(splits, variant.splits, variant.name)
        rows.append(
            evaluate_method(
                world_model_method(variant.name, variant.world_model, rows_config), variant.splits, threshold
            )
        )
    ran = {m.name: m for m in methods}
    return rows, ran


def future_missing(splits: Splits) -> str:
    """Why the real future latents cannot be read for every attempt ("" when they can)."""
    for split, feats in splits.present().items():
        if feats.future is None:
            return f"the {split} attempts were encoded without their future frames"
        n = int(np.isnan(feats.future_latent()).any(axis=1).sum())
        if n:
            return f"{n} {split} attempts end less than K frames after their anchor"
    return ""


def rollout_error(world_model, attempts) -> dict[str, list[float]] | None:
    """Per step k = 1..K on ``attempts`` (with future latents): the rollout against the real latents and
    against "nothing changes" (``rollout_step_errors``); None without future latents."""
    if attempts.future is None:
        return None
    future = torch.from_numpy(np.nan_to_num(attempts.future))  # (N, K, D)
    mask = torch.from_numpy(~np.isnan(attempts.future).any(-1))  # (N, K)
    context, actions = torch.from_numpy(attempts.context), torch.from_numpy(attempts.actions)
    return rollout_step_errors(world_model, context, actions, future, mask)


MEMORISED_P = 0.01
"""A split reads as memorised when its attempts' rollout/z_t error ratios at step K are smaller than the test
split's with one-sided Mann-Whitney p below this: the world model predicts those episodes' futures better than
those of new ones."""


def errors_at_k(world_model, attempts) -> tuple[np.ndarray, np.ndarray]:
    """(N',), (N',) per attempt with a frame K steps ahead: the guard's z_hat_{t+K}'s and z_t's MSE to the real
    z_{t+K}."""
    future = attempts.future_latent().astype(np.float64)  # (N, D), NaN past an episode end
    keep = ~np.isnan(future).any(axis=1)
    future = future[keep]
    z_hat = attempts.predicted_latent(world_model)[keep]  # (N', D)
    persistence = attempts.current_latent()[keep]
    return ((z_hat - future) ** 2).mean(1), ((persistence - future) ** 2).mean(1)


def guard_latent_error_by_split(world_model, splits: Splits) -> dict[str, dict[str, float]]:
    """Per split whose attempts carry their future latents: the guard's z_hat_{t+K}'s (the forecaster's when the
    world model has one, else the rollout's) and z_t's MSE to the real z_{t+K},
    the median per-attempt ratio of the two, the attempts counted (those with a frame K steps ahead) and, for
    train and val, the one-sided Mann-Whitney p that their ratios are smaller than the test split's."""
    ratios, out = {}, {}
    for split, feats in splits.present().items():
        if feats.future is None:
            continue
        guard_mse, persistence_mse = errors_at_k(world_model, feats)  # (N',), (N',)
        if not len(guard_mse):
            continue
        ratios[split] = guard_mse / np.maximum(persistence_mse, 1e-12)
        out[split] = {
            "guard_latent_mse_at_k": float(guard_mse.mean()),
            "persistence_mse_at_k": float(persistence_mse.mean()),
            "median_ratio": float(np.median(ratios[split])),
            "attempts": len(guard_mse),
        }
    for split in (s for s in out if s != "test" and "test" in out):
        test = mannwhitneyu(ratios[split], ratios["test"], alternative="less")
        out[split]["p_smaller_than_test"] = float(test.pvalue)
    return out


def memorised_splits(by_split: dict[str, dict[str, float]]) -> list[str]:
    """The splits whose z_hat/z_t ratios are smaller than the test split's at p < ``MEMORISED_P``
    (``guard_latent_error_by_split``): their episodes were in the world model's training data and it has learned
    their futures, so a cross-validation that pools them overstates what it does on new ones."""
    return [s for s, e in by_split.items() if e.get("p_smaller_than_test", 1.0) < MEMORISED_P]


def outcome_direction_on_rollout(world_model, probe: FailureProbe, splits: Splits) -> dict[str, float] | None:
    """Does the rollout move along the direction that separates the real outcomes? A probe with the guard's
    settings, fit on the train attempts' real z_{t+K} (the oracle's feature), scores the test attempts'
    z_hat_{t+K} and their real z_{t+K}. Near 0.5 on the rollout while high on the real future: the predicted
    latent does not carry what the real one shows. None without train attempts or their future latents."""
    if splits.train is None or future_missing(splits):
        return None
    future_probe = FailureProbe(probe.config).fit(splits.train.future_latent(), splits.train.labels)
    labels = splits.labels("test")
    score = future_probe.predict_proba
    return {
        "auc_on_rollout": roc_auc(labels, score(splits.test.predicted_latent(world_model))),
        "auc_on_real_future": roc_auc(labels, score(splits.test.future_latent())),
    }


def cross_validate(
    methods: dict[str, Method],
    splits: Splits,
    cfg: CVConfig,
    score_features: dict[str, np.ndarray] | None = None,
) -> tuple[list[CVRow], dict[str, object], dict[str, dict[str, dict]]]:
    """Seeds x folds over the pool of every present split; bootstrap of each method minus the reference;
    the AUC within each cause when every split records causes. ``score_features``: method -> pooled (N, F)
    features its held-out attempts are scored on instead of those it is fit on."""
    present = splits.present()
    y, groups = splits.pooled_labels(), splits.pooled_groups()  # (N,), (N,)
    oof, score_features = {}, score_features or {}
    for name in [n for n in cfg.methods if n in methods]:
        x = np.concatenate([methods[name].features(f, None) for f in present.values()])
        oof[name] = out_of_fold_scores(
            methods[name].make_scorer, x, y, groups, cfg, desc=f"cv {name}", x_score=score_features.get(name)
        )
    rows = [CVRow(name, per_seed_auc(y, scores).tolist()) for name, scores in oof.items()]
    per_cause = {}
    if all(f.cause is not None for f in present.values()):
        causes = np.concatenate([f.cause for f in present.values()])
        per_cause = {name: auc_within_groups(y, scores, causes) for name, scores in oof.items()}
    boot = {}
    if cfg.reference in oof:
        for name in (n for n in oof if n != cfg.reference):
            boot[name] = paired_bootstrap_auc_difference(
                y, oof[name], oof[cfg.reference], cfg, desc=f"bootstrap {name}"
            )
    return rows, boot, per_cause


OUT_OF_FOLD_TAU_NOTE = (
    "The guard's tau was chosen on out-of-fold scores of its {n} training and validation attempts "
    "(contactguard-fit --tau_from=out_of_fold), the fitted baselines' on the validation split: their recall and "
    "false-abort rates follow different threshold rules; every AUC is independent of tau."
)
"""The report's note for a guard whose tau came from ``contactguard-fit --tau_from=out_of_fold``."""


def protocol_notes(cfg: EvaluationConfig, threshold: ThresholdConfig, probe: FailureProbe) -> list[str]:
    """How the numbers were made, for the report."""
    rows = row_probe_config(cfg.baselines, probe.config)
    own_c = (
        [
            f"Every fitted probe row but the guard's chooses its C by {rows.cv_folds}-fold CV AUC of "
            f"{sorted(rows.C_grid)} on its own training attempts (in the CV, on each fold's); the guard's "
            f"probe is as contactguard-fit fit it (C = {probe.C:g}, {probe.C_chosen_by})."
        ]
        if rows.C_grid
        else []
    )
    scoring = (
        "a fresh probe fit on corrupted train rollouts"
        if cfg.ablations.refit_probe
        else "the guard's frozen probe and tau"
    )
    mlp = cfg.baselines.mlp
    grid = len(mlp.hidden_sizes) * len(mlp.dropouts) * len(mlp.weight_decays)
    return [
        f"Fitted baselines choose tau on validation by {threshold.method}"
        + (f" (target FAR {threshold.target_far})" if threshold.method == "far" else "")
        + (
            f", the median of its taus on {threshold.resamples} resamples of the validation split"
            if threshold.resamples
            else ""
        )
        + ".",
        f"Ablations re-roll the world model under the corrupted test chunks, scored with {scoring}.",
        f"Direct-MLP sweep: {grid} configuration{'s' if grid != 1 else ''}, early stopping patience {mlp.patience} on internal validation AUC.",
        f"Cross-validation pools every given split (train, val, test); "
        f"{'episodes are kept within one fold' if cfg.cv.group_by_episode else 'attempts are folded independently'}.",
        *own_c,
    ]


def check_splits(world_model, splits: Splits) -> None:
    """Every split was encoded by `world_model` and holds both classes."""
    fingerprint = world_model.fingerprint()
    for split, feats in splits.present().items():
        check_same_world_model(feats, fingerprint, f"the {split} attempts")
        check_binary_labels(feats.labels, f"the {split} split")


def ablate(
    res: EvaluationResults,
    ran: dict[str, Method],
    world_model,
    splits: Splits,
    cfg: EvaluationConfig,
    threshold: ThresholdConfig,
    probe_config: ProbeConfig,
) -> None:
    """Fill res.ablations (corrupted chunks, re-fit probes with ``probe_config``) and res.swap (counterfactual
    swap)."""
    if cfg.ablations.enabled:
        res.ablations = run_ablations(
            ran[GUARD], probe_family(probe_config), splits, cfg.ablations, threshold, zero_action(world_model)
        )
    if cfg.ablations.counterfactual:
        # RND's score is a novelty, not a probability: its change would not read as a change in P(fail); the
        # oracle reads the recorded future, which no swapped chunk changes.
        fitted = {
            r.name: (ran[r.name], r.scorer)
            for r in res.run()
            if r.name in ran and r.name not in (RND, ORACLE)
        }
        res.swap = counterfactual_swap(fitted, splits.test, seed=cfg.ablations.seed)


FIT_ON_TEXT = {
    "forecast": "the deployed forecaster's forecasts",
    "future": "the training attempts' real z_{t+K}",
}
"""What the guard's probe was fit on (``contactguard-fit --fit_on``), in the report's words."""


def cross_validate_pool(
    res: EvaluationResults,
    ran: dict[str, Method],
    world_model,
    splits: Splits,
    cfg: CVConfig,
    probe: FailureProbe,
    cross_fit: Path | None = None,
) -> None:
    """Fill res.cv and res.bootstrap, or note why the pool is too small for the folds. The guard's row refits
    ``probe``'s recipe (its settings, on what contactguard-fit fit it on: ``fit_on`` in its metadata); with
    ``cross_fit`` it scores cross-fitted forecasts (``EvaluationConfig.cross_fit``)."""
    counts = np.bincount(splits.pooled_labels(), minlength=2)
    if counts.min() < cfg.n_folds:
        res.notes.append(
            f"cross-validation not run: {cfg.n_folds} folds need at least as many attempts of each class, "
            f"the pool has {counts[0]} successes and {counts[1]} failures"
        )
        return
    present = list(splits.present().values())
    fit_on = probe.metadata.get("fit_on", "forecast")  # guards fit before the option: on the forecast
    if fit_on == "future" and any(f.future is None for f in present):
        raise ValueError(
            "the guard's probe was fit on the real z_{t+K} (contactguard-fit --fit_on=future): its CV refits "
            "need the attempts' future frames; run contactguard-eval with --future_frames=true."
        )
    # C chosen on out-of-fold forecasts: each CV fold chooses its own, so that the held-out fold takes no part
    # in it (with the fit's recorded folds; older guards: the fit's defaults); the readout refits at the fit's C
    nested = "C_chosen_by" in probe.metadata
    refit = replace(probe.config, C=probe.C, C_grid=[]) if nested else probe.config
    guard_row = refit_guard_method(world_model, refit, fit_on)
    readout_scorer = guard_row.make_scorer
    chosen: list[float] = []  # each fold's C, when it is chosen on that fold's forecasts
    folds = CVConfig(
        seeds=list(probe.metadata.get("tau_fold_seeds", TAU_FOLD_SEEDS)),
        n_folds=probe.metadata.get("tau_folds", TAU_FOLDS),
    )
    if nested:
        guard_row = replace(guard_row, make_scorer=lambda: ForecastChosenCProbe(probe.config, folds, chosen))
    trainable = {**ran, GUARD: guard_row}
    score_features = None
    if cross_fit is not None:
        fitter = CrossFitter.from_stage2(world_model, cross_fit)
        score_features = {GUARD: np.concatenate([fitter.forecasts(f) for f in present])}
        res.cv_cross_fitted = sum(fitter.attempts_cross_fitted(f) for f in present)
        res.notes.append(
            f"The guard's CV row scores each of the {res.cv_cross_fitted} pooled attempts whose episodes the "
            f"forecaster was fit on by a refit of it without its episode's fold ({fitter.folds} folds; its "
            f"probe is fit, as contactguard-fit fit the guard's, on {FIT_ON_TEXT[fit_on]}): what it forecasts "
            "for an episode it never saw."
        )
    elif fit_on == "future":  # fit on the real futures, scored on the deployed forecasts
        score_features = {GUARD: np.concatenate([ran[GUARD].features(f, None) for f in present])}
        res.notes.append(
            f"The guard's CV row fits each fold's probe on {FIT_ON_TEXT[fit_on]}, as contactguard-fit fit the "
            "guard's, and scores the held-out attempts' forecasts."
        )
    res.cv, res.bootstrap, res.cv_per_cause = cross_validate(trainable, splits, cfg, score_features)
    if chosen:
        res.notes.append(nested_C_note(probe, folds, chosen, readout=bool(cfg.readout_every)))
    if cfg.readout_every:
        res.readout = readout_along_horizon(world_model, readout_scorer, splits, cfg, cfg.readout_every)


def nested_C_note(probe: FailureProbe, folds: CVConfig, chosen: list[float], readout: bool) -> str:
    """The report's note on a guard's CV row whose C each fold chose on its own training attempts' forecasts."""
    counts = {c: chosen.count(c) for c in sorted(set(chosen))}
    return (
        f"The guard's CV row chooses its C in each of its {len(chosen)} folds as contactguard-fit chose it (C = "
        f"{probe.C:g}, by the {probe.metadata['C_chosen_by']}), on that fold's training attempts alone: the "
        f"out-of-fold AUC of their forecasts ({folds.n_folds} folds x {len(folds.seeds)} assignments) over "
        f"{sorted(probe.config.C_grid)}; chosen "
        + ", ".join(f"C = {c:g} in {n}" for c, n in counts.items())
        + "."
        + (f" Its readout curve refits at C = {probe.C:g}." if readout else "")
    )


def evaluate_guard(
    world_model,
    probe: FailureProbe,
    splits: Splits,
    cfg: EvaluationConfig,
    variants: list[WorldModelVariant] | None = None,
    provenance: dict | None = None,
) -> EvaluationResults:
    """Every table of the paper's offline evaluation for one guard (world model + fitted probe)."""
    check_splits(world_model, splits)
    if variants is None:
        variants = [
            WorldModelVariant(SINGLE_VIEW, reason="no single-view checkpoint given"),
            WorldModelVariant(WITH_STATE, reason="no with-state checkpoint given"),
        ]
    rows, ran = held_out(world_model, probe, splits, cfg, variants)
    threshold = cfg.threshold or guard_threshold(probe)
    notes = protocol_notes(cfg, threshold, probe)
    if probe.metadata.get("tau_from") == "out_of_fold":
        notes.insert(0, OUT_OF_FOLD_TAU_NOTE.format(n=probe.val_metrics.get("attempts")))
    res = EvaluationResults(
        guard=GUARD,
        provenance=provenance or {},
        counts={
            s: {"failures": int(f.labels.sum()), "successes": int((f.labels == 0).sum())}
            for s, f in splits.present().items()
        },
        held_out=rows,
        guard_feature="rollout" if world_model.forecaster is None else "forecast",
        cv_reference=cfg.cv.reference,
        descriptions={m.name: m.description for m in ran.values()},
        notes=notes,
    )
    ablate(res, ran, world_model, splits, cfg, threshold, probe.config)
    res.per_kind = {r.name: auc_by_kind(r.labels, r.scores, splits.test.failure_kind) for r in res.run()}
    res.rollout_error = rollout_error(world_model, splits.test)
    res.guard_latent_by_split = guard_latent_error_by_split(world_model, splits)
    res.outcome_direction = outcome_direction_on_rollout(world_model, probe, splits)
    res.memorised = memorised_splits(res.guard_latent_by_split)
    if res.memorised:
        logger.warning(
            "the world model's rollouts of the %s attempts are much closer to their real futures than those of "
            "the test attempts: it trained on those episodes; read the test split, not the pooled CV",
            " and ".join(res.memorised),
        )
    if cfg.cv.enabled:
        cross_validate_pool(res, ran, world_model, splits, cfg.cv, probe, cfg.cross_fit)
    logger.info("guard test AUC %.3f", res.find(GUARD).metrics.auc)
    return res
