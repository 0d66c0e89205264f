"""Which forecaster the guard should read: each form fit on a finished demo's unlabelled windows, as its
second stage fits one, and judged by the probe on the labelled training and validation attempts only (never
the test split). ``contactguard-bench --only='[forecaster]' --forecaster_runs='[outputs/demo]'`` runs it.

The second stage fits the forecaster on every non-test episode, so the training and validation attempts'
futures are among its fitting windows: their forecasts are *seen* ones, which a flexible forecaster can
reproduce from memory. Each form is therefore scored twice: on the seen forecasts (what the guard's probe is
fit and thresholded on) and on *cross-fitted* ones (``evaluation/cross_fit.py``), each attempt forecast by the
same form refit without the windows of its episode's fold: what a forecast of an episode it never saw reads,
as on the test split; the probe is fit on the seen forecasts of the training attempts either way, as
contactguard-fit fits it. For each form a row gives the ridge strength the K-step error chose and that error,
and for both kinds of forecast the validation AUC of the probe fit on the training attempts and the
cross-validated AUC over both splits pooled (seeds x folds, attempts of one episode in one fold). The linear
forecaster is also fit with the plan residual (``--forecaster.plan_residual``, ``world_model/forecaster.py``;
``plan_r2``: the held-out R^2 of its plan map). The ``*_future_fit`` columns fit the probe on the training
attempts' real z_{t+K} instead (``contactguard-fit --fit_on=future``) and score the same cross-fitted
forecasts; the ``*_future_fit_concat_z_t`` columns fit one probe on [z_t, z_{t+K}] and score [z_t,
forecast], the ``*_future_fit_mean_z_t`` ones average the logits of the probe on z_t and the future-fit probe
on the forecast: two readouts of the current latent next to the forecast, which alone loses some of what z_t
reads (docs/results.md, "What the plan's deviation decides, and a readout of z_t next to the forecast"). The
``*_crossfit_fit`` columns fit the probe on the training attempts' cross-fitted forecasts, the kind of forecast
it scores, and the ``*_stacked_fit`` ones on their real futures and cross-fitted forecasts together (each
attempt twice, with its label). The first row is the probe on z_t itself, for reference. With ``segments`` (S, ...) the linear forecaster is
also fit reading the mean action of each of the chunk's S parts (``--forecaster.segments``), without and
with the plan residual. With ``world_model_episodes`` (n, ...) the linear
forecaster is also fit on the windows of only the first n episodes of the unlabelled world-model split (and
every labelled episode's, as the second stage fits it): how the guard's reading grows with the
unlabelled episodes, judged as every other row. With ``distilled``, the last rows are students distilled from
the future-fit probe over every fitting window (``evaluation/distilled.py``): how much of the outcome the
forecaster's inputs [z_t, s, m] carry for a linear and for a boosted-tree reader.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
import torch
from sklearn.metrics import roc_auc_score
from torch import Tensor

from lerobot_contactguard.attempts.extract import DatasetSource
from lerobot_contactguard.attempts.labels import LabelConfig
from lerobot_contactguard.evaluation.cross_fit import CrossFitter
from lerobot_contactguard.evaluation.cross_validation import CVConfig, out_of_fold_scores, per_seed_auc
from lerobot_contactguard.evaluation.distilled import STUDENTS, DistilledStudent
from lerobot_contactguard.evaluation.held_out import pooled_episode_groups
from lerobot_contactguard.evaluation.methods import RecordedRowsScorer, Scorer
from lerobot_contactguard.features import AttemptFeatures, encode_labelled_attempts
from lerobot_contactguard.probe import FailureProbe, ProbeConfig
from lerobot_contactguard.robots.trigger import TriggerConfig
from lerobot_contactguard.sim.constants import LABELLED_SPLITS, SPLITS
from lerobot_contactguard.train_predictor import read_summary, with_forecaster
from lerobot_contactguard.world_model import load_world_model
from lerobot_contactguard.world_model.forecaster import (
    ForecasterConfig,
    chunk_summary,
    fit_forecaster,
    window_inputs,
)

logger = logging.getLogger(__name__)
CONCAT, MEAN = "_future_fit_concat_z_t", "_future_fit_mean_z_t"
"""Suffixes of the columns of the two readouts of z_t beside the forecast."""
CROSSFIT_FIT, STACKED_FIT = "_crossfit_fit", "_stacked_fit"
"""Suffixes of the columns of the probe fit on the cross-fitted forecasts, and on them and the real futures."""
WORLD_MODEL_SPLIT = SPLITS[0]
"""The unlabelled split whose episodes ``world_model_episodes`` counts."""


def study_forecasters(
    run: Path,
    gamma_scales: list[float],
    landmarks: int,
    cv: CVConfig,
    world_model_episodes: list[int] = (),
    segments: list[int] = (),
    distilled: bool = False,
) -> list[dict]:
    """Rows for the contactguard-demo output folder ``run``: z_t, the linear forecaster without and with the
    plan residual, the kernel one with ``landmarks`` landmarks at each of ``gamma_scales``, each fit as
    ``run``'s second stage fit its own, then the linear one reading S chunk parts, without and with the plan
    residual, for each S of ``segments``, and the linear one fit with only the first n world-model episodes
    for each n of ``world_model_episodes`` (``world_model_episodes`` of a row: None = all); with
    ``distilled``, a row per student of ``evaluation/distilled.py``."""
    stage2 = Path(run) / "train_predictor"
    needed_by = "the forecaster study (a contactguard-demo output folder)"
    summary = read_summary(stage2, needed_by)
    world_model = load_world_model(stage2)  # its frozen encoder wrote the caches
    roots = [Path(run) / "simulate" / Path(d).name for d in summary["datasets"]]
    deployed = CrossFitter.from_stage2(world_model, stage2, roots, needed_by=needed_by)  # its fitting windows
    trigger = TriggerConfig(**summary["trigger"]).build(world_model.config.action_feature_names or [])
    fit_cfg = ForecasterConfig(**summary["forecaster"])
    horizon = deployed.horizon
    splits = [
        encode_labelled_attempts(
            world_model,
            DatasetSource(root=Path(run) / "simulate" / s),
            trigger,
            LabelConfig(source="sim"),
            fit_cfg.k_pre,
            horizon,
            future=True,
        )
        for s in LABELLED_SPLITS
    ]
    current = [a.context[:, -1] for a in splits]
    future = [a.future_latent() for a in splits]  # real z_{t+K}, for the future-fit columns
    results = [
        {**_scores("z_t", None, None, {}, current, splits, cv), **_scores_of(current, current, splits, cv)}
    ]
    forms = [  # (landmarks, gamma scale, world-model episodes, plan residual, segments)
        (0, None, None, False, 1),
        (0, None, None, True, 1),
        *((landmarks, s, None, False, 1) for s in gamma_scales),
    ]
    forms += [(0, None, None, residual, n) for n in segments for residual in (False, True)]
    forms += [(0, None, n, False, 1) for n in world_model_episodes]
    future_beside = _beside(current, future)  # (N, 2D) per split: what the readouts of z_t beside it fit on
    for form, scale, n_world, residual, parts in forms:
        cfg = ForecasterConfig(
            **{
                **summary["forecaster"],
                "landmarks": form,
                "gamma_scale": scale or fit_cfg.gamma_scale,
                "plan_residual": residual,
                "segments": parts,
            }
        )
        rows = deployed.rows if n_world is None else _first_world_model_episodes(deployed, roots, n_world)
        model = with_forecaster(world_model, horizon, form, residual, parts)
        record = fit_forecaster(model.forecaster, deployed.cache, rows, cfg)
        seen = [a.predicted_latent(model) for a in splits]
        refit_cfg = dataclasses.replace(cfg, alphas=[record["alpha"]])
        fitter = CrossFitter(model, deployed.cache, rows, deployed.shift, refit_cfg)
        crossfit = [fitter.forecasts(a) for a in splits]
        crossfit_beside = _beside(current, crossfit)
        results.append(
            {
                **_scores("kernel" if form else "linear", form, scale, record, seen, splits, cv),
                "plan_residual": residual,
                "segments": parts,
                "world_model_episodes": n_world,
                **_scores_of(seen, crossfit, splits, cv),
                **_scores_of(future, crossfit, splits, cv, "_future_fit"),
                **_scores_of(future_beside, crossfit_beside, splits, cv, CONCAT),
                **_scores_of(future_beside, crossfit_beside, splits, cv, MEAN, _mean_logit),
                **_scores_of(crossfit, crossfit, splits, cv, CROSSFIT_FIT),
                **_scores_of(
                    _beside(future, crossfit),
                    _beside(crossfit, crossfit),
                    splits,
                    cv,
                    STACKED_FIT,
                    StackedProbe,
                ),
            }
        )
        logger.info("forecaster study %s: %s", run, results[-1])
    if distilled:
        results += _distilled_rows(deployed, splits, cv)
        logger.info("forecaster study %s, distilled students: %s", run, results[-len(STUDENTS) :])
    return results


def _distilled_rows(deployed: CrossFitter, splits: list[AttemptFeatures], cv: CVConfig) -> list[dict]:
    """A row per student form: validation AUC (fit on the training attempts) and CV AUC over both splits, each
    student fit on the fitting windows of ``deployed`` less the labelled episodes it does not fit on."""
    inputs, futures = window_inputs(deployed.cache, deployed.rows, deployed.horizon)  # (M, D + 2A), (M, D)
    episodes = deployed.cache.episode[deployed.rows].numpy()  # (M,)
    rows = []  # per split (N, 1 + D + 2A + D): [cache episode, z_t, s, m, real z_{t+K}]
    for a in splits:
        summary = chunk_summary(torch.as_tensor(a.actions)).numpy()  # (N, 2A)
        episode = deployed.cache_episodes(a)[:, None]  # (N, 1)
        rows.append(np.concatenate([episode, a.current_latent(), summary, a.future_latent()], axis=1))
    labelled = np.concatenate([r[:, 0] for r in rows])
    out = []
    for student in STUDENTS:
        make = partial(DistilledStudent, student, inputs, futures, episodes, labelled)
        val_auc, aucs = _aucs(rows, rows, splits, cv, f"cv distilled {student}", make)
        out.append(
            {
                "form": "distilled",
                "student": student,
                "val_auc": val_auc,
                "cv_auc": float(aucs.mean()),
                "cv_auc_std": float(aucs.std()),
                "attempts": {"train": len(splits[0]), "val": len(splits[1])},
            }
        )
    return out


def _first_world_model_episodes(deployed: CrossFitter, roots: list[Path], n: int) -> Tensor:
    """The fitting windows (rows) of ``deployed`` less those of the world-model split's episodes from its n-th
    on; the split's cache episode ids run from its offset to the next dataset's. Names a split that is
    missing or has fewer than n episodes with windows."""
    world = [r for r in roots if r.name == WORLD_MODEL_SPLIT]
    if not world:
        raise ValueError(
            "forecaster_world_model_episodes: the second stage was fit on no "
            f"{WORLD_MODEL_SPLIT!r} split (its datasets: {[str(r) for r in roots]})."
        )
    start = deployed.shift[world[0].resolve()]
    episode = deployed.cache.episode[deployed.rows]  # (M,) cache episode ids of the windows
    stop = min((s for s in deployed.shift.values() if s > start), default=int(episode.max()) + 1)
    mine = (episode >= start) & (episode < stop)
    have = int(episode[mine].unique().numel())
    if n > have:
        raise ValueError(
            f"forecaster_world_model_episodes={n}: {world[0]} has windows in only {have} episodes."
        )
    return deployed.rows[~mine | (episode < start + n)]


def _aucs(
    fit: list[np.ndarray],
    scored: list[np.ndarray],
    splits: list[AttemptFeatures],
    cv: CVConfig,
    desc: str,
    make_probe: Callable[[], Scorer] | None = None,
) -> tuple[float, np.ndarray]:
    """The validation AUC of the probe (``make_probe``, default ``_probe``) fit on ``fit``'s training latents
    and scored on ``scored``'s validation ones, and the per-seed CV AUCs over both splits pooled (fit on
    ``fit``, held-out attempts scored on ``scored``; episode ids kept apart per split)."""
    make_probe = make_probe or _probe
    (train, val), y = splits, np.concatenate([splits[0].labels, splits[1].labels])
    probe = make_probe().fit(fit[0], train.labels)
    val_auc = float(roc_auc_score(val.labels, probe.predict_proba(scored[1])))
    groups = pooled_episode_groups(splits)  # (N,)
    x, x_score = np.concatenate(fit), np.concatenate(scored)
    oof = out_of_fold_scores(make_probe, x, y, groups, cv, desc=desc, x_score=x_score)
    return val_auc, per_seed_auc(y, oof)


def _probe() -> RecordedRowsScorer:
    """A fresh probe at the paper's settings, fit on the attempts whose features are recorded (a real z_{t+K}
    past its episode's end reads NaN and is left out, as contactguard-fit leaves it out)."""
    return RecordedRowsScorer(FailureProbe(ProbeConfig()))


def _beside(current: list[np.ndarray], latents: list[np.ndarray]) -> list[np.ndarray]:
    """Each split's [z_t, latent] (N, 2D)."""
    return [np.concatenate([z, x], axis=1) for z, x in zip(current, latents, strict=True)]


class MeanLogitProbes:
    """Two probes at the paper's settings on the halves of [z_t, latent] (N, 2D), one on z_t, one on the
    latent; P(fail) is the sigmoid of the mean of their logits."""

    def fit(self, x: np.ndarray, y: np.ndarray) -> MeanLogitProbes:
        d = x.shape[1] // 2
        self.probes = [
            FailureProbe(ProbeConfig()).fit(x[:, :d], y),
            FailureProbe(ProbeConfig()).fit(x[:, d:], y),
        ]
        return self

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        d = x.shape[1] // 2
        logit = (self.probes[0].decision_function(x[:, :d]) + self.probes[1].decision_function(x[:, d:])) / 2
        return 1.0 / (1.0 + np.exp(-logit))


class StackedProbe:
    """A probe at the paper's settings fit on both halves of [u, v] (N, 2D) stacked as 2N rows (each label
    twice; a row whose u has NaN, a real future past its episode's end, is left out), scoring v."""

    def fit(self, x: np.ndarray, y: np.ndarray) -> StackedProbe:
        d = x.shape[1] // 2
        rows, labels = np.concatenate([x[:, :d], x[:, d:]]), np.concatenate([y, y])  # (2N, D), (2N,)
        keep = ~np.isnan(rows).any(axis=1)
        self.probe = FailureProbe(ProbeConfig()).fit(rows[keep], labels[keep])
        return self

    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        return self.probe.predict_proba(x[:, x.shape[1] // 2 :])


def _mean_logit() -> RecordedRowsScorer:
    """``MeanLogitProbes`` fit on the attempts whose [z_t, z_{t+K}] is recorded."""
    return RecordedRowsScorer(MeanLogitProbes())


def _scores_of(
    fit: list[np.ndarray],
    crossfit: list[np.ndarray],
    splits: list[AttemptFeatures],
    cv: CVConfig,
    suffix: str = "",
    make_probe: Callable[[], Scorer] | None = None,
) -> dict:
    """Cross-fitted columns (named ``*_crossfit`` + ``suffix``): the probe (``make_probe``, default the
    paper's) fit on ``fit`` (the seen forecasts, as contactguard-fit fits it by default, or the real futures)
    and scored on the ``crossfit`` forecasts."""
    val_auc, aucs = _aucs(fit, crossfit, splits, cv, f"cv cross-fitted{suffix}", make_probe)
    return {
        f"val_auc_crossfit{suffix}": val_auc,
        f"cv_auc_crossfit{suffix}": float(aucs.mean()),
        f"cv_auc_std_crossfit{suffix}": float(aucs.std()),
    }


def _scores(
    form: str,
    landmarks: int | None,
    gamma_scale: float | None,
    record: dict,
    latents: list[np.ndarray],
    splits: list[AttemptFeatures],
    cv: CVConfig,
) -> dict:
    """One row: the probe on ``latents`` (train, val) fit on train and scored on val, and cross-validated on
    both pooled."""
    val_auc, aucs = _aucs(latents, latents, splits, cv, f"cv {form}")
    kernel = record.get("kernel") or {}
    return {
        "form": form,
        "landmarks": kernel.get("landmarks", landmarks),
        "gamma_scale": gamma_scale,
        "gamma": kernel.get("gamma"),
        "alpha": record.get("alpha"),
        "plan_r2": (record.get("plan") or {}).get("r2"),
        "cv_mse_at_k": min(record["cv_mse"].values()) if record else None,
        "persistence_mse_at_k": record.get("persistence_mse"),
        "val_auc": val_auc,
        "cv_auc": float(aucs.mean()),
        "cv_auc_std": float(aucs.std()),
        "attempts": {"train": len(splits[0]), "val": len(splits[1])},
    }
