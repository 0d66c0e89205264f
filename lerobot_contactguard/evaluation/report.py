"""Collects an evaluation's results and writes them: metrics.json, report.md and the PNG plots."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lerobot_contactguard.attempts.dataset_files import episodes_per_root, name_episodes
from lerobot_contactguard.evaluation.ablations import SwapResult
from lerobot_contactguard.evaluation.baselines import CURRENT
from lerobot_contactguard.evaluation.cross_validation import BootstrapCI
from lerobot_contactguard.evaluation.held_out import MethodResult, NotRun
from lerobot_contactguard.evaluation.plots import (
    plot_ablation_bars,
    plot_readout,
    plot_roc_curves,
    plot_rollout_error,
    plot_score_histograms,
)
from lerobot_contactguard.evaluation.readout import ReadoutCurve


@dataclass(frozen=True)
class CVRow:
    """Per-seed AUCs of one method's pooled out-of-fold scores."""

    name: str
    seed_aucs: list[float]

    @property
    def mean(self) -> float:
        return float(np.mean(self.seed_aucs))

    @property
    def std(self) -> float:
        return float(np.std(self.seed_aucs))


@dataclass
class EvaluationResults:
    """Everything contactguard-eval measured; `guard` is the name of the guard's row in `held_out`."""

    guard: str
    provenance: dict
    counts: dict[str, dict[str, int]]
    held_out: list[MethodResult | NotRun]
    ablations: dict[str, MethodResult | NotRun] = field(default_factory=dict)
    swap: dict[str, SwapResult] = field(default_factory=dict)
    cv: list[CVRow] = field(default_factory=list)
    bootstrap: dict[str, BootstrapCI] = field(default_factory=dict)
    cv_reference: str = CURRENT
    descriptions: dict[str, str] = field(default_factory=dict)
    """Method name -> what it reads and how it scores, listed under the held-out table."""
    notes: list[str] = field(default_factory=list)
    """Protocol facts a reader needs (how ablations were scored, what the CV pool was, what did not run)."""
    per_kind: dict[str, dict[str, tuple[float, int]]] = field(default_factory=dict)
    """Method name -> failure kind -> (test AUC of that kind's failures against every success, their count)."""
    cv_per_cause: dict[str, dict[str, dict]] = field(default_factory=dict)
    """Method name -> cause -> {auc, attempts, failures}: the cross-validated AUC within each cause the labels
    record (``metrics.auc_within_groups`` of the out-of-fold scores); empty without causes."""
    cv_cross_fitted: int | None = None
    """Pooled attempts whose guard CV score is a cross-fitted forecast (``evaluation/cross_fit.py``); None:
    the CV scored the deployed forecaster's (or rollout's) z_hat_{t+K}."""
    rollout_error: dict[str, list[float]] | None = None
    """Per rollout step on the test attempts: MSE of the rollout and of z_t to the real latents, the cosine of
    the predicted to the real change (``rollout_step_errors``); None without the future frames."""
    guard_latent_by_split: dict[str, dict[str, float]] = field(default_factory=dict)
    """Split -> the guard's z_hat_{t+K}'s (forecast or rollout) and z_t's MSE at step K on its attempts, the median per-attempt ratio, the attempts
    counted, and (train, val) the one-sided Mann-Whitney p that its ratios are below the test split's."""
    memorised: list[str] = field(default_factory=list)
    """Splits whose futures the world model predicts far better than the test split's (it trained on them)."""
    outcome_direction: dict[str, float] | None = None
    """Test AUC of a probe fit on the train attempts' real z_{t+K}, on the rollout's z_hat_{t+K}
    (``auc_on_rollout``) and on the real z_{t+K} (``auc_on_real_future``); None without future latents."""
    guard_feature: str = "rollout"
    """What the guard's z_hat_{t+K} is: ``rollout`` (the world model's K-step rollout, the paper) or
    ``forecast`` (its forecaster, ``world_model/forecaster.py``)."""
    readout: ReadoutCurve | None = None
    """Cross-validated AUC of the guard's probe on the real z_{t+k} and on the rollout's z_hat_{t+k} per step
    (``readout.readout_along_horizon``); None without future latents or cross-validation."""

    def run(self) -> list[MethodResult]:
        return [r for r in self.held_out if isinstance(r, MethodResult)]

    def find(self, name: str) -> MethodResult | None:
        return next((r for r in self.run() if r.name == name), None)

    def ablation_aucs(self) -> dict[str, float]:
        """The ablation table row: Full, Current latent, then each corrupted-chunk variant that ran."""
        rows = {"Full": self.find(self.guard), "Current": self.find(CURRENT)}
        rows |= {variant.capitalize(): r for variant, r in self.ablations.items()}
        return {k: r.metrics.auc for k, r in rows.items() if isinstance(r, MethodResult)}


def _method_dict(result: MethodResult | NotRun) -> dict:
    if isinstance(result, NotRun):
        return {"name": result.name, "status": "not run", "reason": result.reason}
    return {"name": result.name, "status": "ok", **result.metrics.to_dict(), **result.details}


def results_to_dict(res: EvaluationResults) -> dict:
    """JSON-ready view of the results (NaN written as null)."""
    out = {
        "guard": res.guard,
        "guard_feature": res.guard_feature,
        "provenance": res.provenance,
        "notes": res.notes,
        "descriptions": res.descriptions,
        "counts": res.counts,
        "held_out": [_method_dict(r) for r in res.held_out],
        "ablations": {k: _method_dict(r) for k, r in res.ablations.items()},
        "ablation_aucs": res.ablation_aucs(),
        "counterfactual_swap": {k: asdict(v) for k, v in res.swap.items()},
        "cross_validation": [
            {"name": r.name, "seed_aucs": r.seed_aucs, "mean": r.mean, "std": r.std} for r in res.cv
        ],
        "auc_by_failure_kind": {
            name: {kind: {"auc": auc, "n_failures": n} for kind, (auc, n) in kinds.items()}
            for name, kinds in res.per_kind.items()
        },
        "cv_auc_within_cause": res.cv_per_cause,
        "cv_cross_fitted_attempts": res.cv_cross_fitted,
        "rollout_error": res.rollout_error,
        "guard_latent_error_by_split": res.guard_latent_by_split,
        "memorised_splits": res.memorised,
        "outcome_direction_on_rollout": res.outcome_direction,
        "readout_along_horizon": asdict(res.readout) if res.readout else None,
        "bootstrap_vs_reference": {
            k: {**asdict(v), "excludes_zero": v.excludes_zero, "reference": res.cv_reference}
            for k, v in res.bootstrap.items()
        },
    }
    return _nan_to_none(out)


def _nan_to_none(obj):
    if isinstance(obj, dict):
        return {k: _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_nan_to_none(v) for v in obj]
    if isinstance(obj, float) and math.isnan(obj):
        return None
    return obj


def _f(value: float) -> str:
    return "n/a" if value is None or math.isnan(value) else f"{value:.3f}"


def held_out_table(res: EvaluationResults) -> list[str]:
    lines = [
        "| Method | N+/N- | tau | TP/FP/TN/FN | Recall | FAR | bal-acc | Precision | AUC | Brier |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res.held_out:
        if isinstance(r, NotRun):
            lines.append(f"| {r.name} | not run: {r.reason} |  |  |  |  |  |  |  |  |")
            continue
        m = r.metrics
        lines.append(
            f"| {r.name} | {m.n_failures}/{m.n_successes} | {m.tau:.3f} | {m.tp}/{m.fp}/{m.tn}/{m.fn} | "
            f"{_f(m.recall)} | {_f(m.false_abort_rate)} | {_f(m.balanced_accuracy)} | {_f(m.precision)} | "
            f"{_f(m.auc)} | {_f(m.brier)} |"
        )
    return lines


def ablation_section(res: EvaluationResults) -> list[str]:
    aucs = res.ablation_aucs()
    lines = ["## Action-conditioning ablations (test AUC)", ""]
    lines += [
        "| " + " | ".join(aucs) + " |",
        "|" + "---|" * len(aucs),
        "| " + " | ".join(_f(v) for v in aucs.values()) + " |",
    ]
    lines += [f"- {r.name}: not run ({r.reason})" for r in res.ablations.values() if isinstance(r, NotRun)]
    if res.swap:
        lines += [
            "",
            "Counterfactual swap (each test success gets a failed attempt's chunk; mean change in P(fail)):",
            "",
        ]
        lines += ["| Method | mean dP(fail) | std | raised | successes |", "|---|---|---|---|---|"]
        lines += [
            f"| {s.name} | {s.mean_delta:+.3f} | {s.std_delta:.3f} | {s.fraction_raised:.0%} | {s.n_successes} |"
            for s in res.swap.values()
        ]
    return lines


def per_kind_section(res: EvaluationResults) -> list[str]:
    """Test AUC per failure kind (that kind's failures against every success), one row per method."""
    kinds = sorted({k for per in res.per_kind.values() for k in per})
    if not kinds:
        return []
    counts = {k: next(per[k][1] for per in res.per_kind.values() if k in per) for k in kinds}
    lines = [
        "## Which failures each method catches (test AUC per failure kind)",
        "",
        "Each column: the failures of one kind against every test success.",
        "",
        "| Method | " + " | ".join(f"{k} ({counts[k]})" for k in kinds) + " |",
        "|---|" + "---|" * len(kinds),
    ]
    for name, per in res.per_kind.items():
        lines.append(f"| {name} | " + " | ".join(_f(per[k][0]) if k in per else "n/a" for k in kinds) + " |")
    return lines


def per_cause_section(res: EvaluationResults) -> list[str]:
    """CV AUC within each cause (its failures against its own successes), one row per method."""
    causes = sorted({c for per in res.cv_per_cause.values() for c in per})
    if not causes:
        return []
    first = next(iter(res.cv_per_cause.values()))
    head = [f"{c} ({first[c]['failures']}/{first[c]['attempts']})" for c in causes]
    lines = [
        "## Which causes each method reads (cross-validated AUC within each cause)",
        "",
        "Each column: the attempts set up to test one cause (the simulated benchmark's perturbation mode; "
        "failures/attempts in the CV pool), their failures against their own successes, out-of-fold scores "
        "averaged over the CV seeds. Near 0.5: the method cannot tell that cause's outcomes apart; '-': one "
        "outcome only.",
        "",
        "| Method | " + " | ".join(head) + " |",
        "|---|" + "---|" * len(causes),
    ]
    for name, per in res.cv_per_cause.items():
        cells = [_f(per[c]["auc"]) if c in per and per[c]["auc"] is not None else "-" for c in causes]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def rollout_error_section(res: EvaluationResults) -> list[str]:
    """The rollout against the real future latents of the test attempts, per step."""
    err = res.rollout_error
    if not err:
        return []
    horizon = len(err["rollout"])
    shown = sorted({1, 5, 10, 15, 20, 25, horizon} & set(range(1, horizon + 1)))
    lines = [
        "## How the rollout tracks the real future (test attempts)",
        "",
        'MSE per latent feature between the predicted and the real z_{t+k}, next to the "nothing changes" '
        "prediction z_t; cosine between the predicted and the real change z_{t+k} - z_t.",
        "",
        "| k | rollout MSE | z_t MSE | rollout / z_t | cosine of the change |",
        "|---|---|---|---|---|",
    ]
    for k in shown:
        r, p = err["rollout"][k - 1], err["persistence"][k - 1]
        lines.append(
            f"| {k} | {r:.4f} | {p:.4f} | {r / p if p else float('nan'):.2f} | {err['cosine'][k - 1]:.3f} |"
        )
    if res.guard_feature == "forecast" and "test" in res.guard_latent_by_split:
        test = res.guard_latent_by_split["test"]
        lines += [
            "",
            f"The guard does not read this rollout: its z_hat_{{t+{horizon}}} is the world model's forecaster's, "
            f"whose MSE at k = {horizon} on the same attempts is **{test['guard_latent_mse_at_k']:.4f}** (rollout "
            f"{err['rollout'][-1]:.4f}, z_t {test['persistence_mse_at_k']:.4f}). The rows below are about the "
            "guard's z_hat_{t+K}.",
        ]
    return [*lines, "", *outcome_direction_section(res), *memorisation_section(res)]


def _guard_latent(res: EvaluationResults) -> str:
    """How the report names the guard's z_hat_{t+K}."""
    return "the forecaster's" if res.guard_feature == "forecast" else "the rollout's"


def outcome_direction_section(res: EvaluationResults) -> list[str]:
    """The real futures' outcome direction, read off the rollout."""
    d = res.outcome_direction
    if d is None:
        return []
    return [
        f"Does {_guard_latent(res)} z_hat_{{t+K}} carry the outcome? A probe fit on the train attempts' *real* "
        f"z_{{t+K}}, applied to the test attempts: AUC {d['auc_on_real_future']:.3f} on their real z_{{t+K}}, "
        f"**{d['auc_on_rollout']:.3f} on {_guard_latent(res)} z_hat_{{t+K}}** (near 0.5 would mean that it does not move "
        "along the direction that separates the real outcomes).",
        "",
    ]


def readout_section(res: EvaluationResults) -> list[str]:
    """The readout curve: from which step the real frames show the outcome, and whether the rollout does."""
    curve, closure_step = res.readout, res.provenance.get("k_pre")
    if curve is None:
        return []
    lines = [
        "## Where along the horizon the outcome becomes readable (cross-validated)",
        "",
        "The guard's probe, cross-validated as in the cross-validation table (the pool of every split), on the real latent "
        "z_{t+k} (reads the future: a diagnostic, not a monitor) and on the rollout's z_hat_{t+k}. Where the real "
        "column rises and the rollout's stays at z_t's level, the world model misses that stretch of the future"
        + (f" (the gripper closes at k = {closure_step})" if closure_step is not None else "")
        + "."
        + (
            " The guard reads its forecaster's z_hat_{t+K}, not the rollout: its cross-validated AUC is the "
            "ContactGuard row of the cross-validation table."
            if res.guard_feature == "forecast"
            else ""
        ),
        "",
        "| k | attempts | real z_{t+k} | rollout z_hat_{t+k} |",
        "|---|---|---|---|",
        f"| 0 (z_t) | {curve.pool} | {_f(curve.current)} | {_f(curve.current)} |",
    ]
    for k, n, real, rollout in zip(curve.steps, curve.attempts, curve.real, curve.rollout, strict=True):
        mark = " (closure)" if k == closure_step else ""
        lines.append(f"| {k}{mark} | {n} | {_f(real)} | {_f(rollout)} |")
    return [*lines, *memorisation_warning(res), ""]


def memorisation_section(res: EvaluationResults) -> list[str]:
    """The guard's z_hat_{t+K} error at step K per split: a world model that trained on a split's episodes and learned
    their futures predicts them far better than the test split's."""
    if len(res.guard_latent_by_split) < 2:
        return []
    lines = [
        f"Does the world model remember the episodes it trained on? {_guard_latent(res).capitalize()} MSE to the "
        "real z_{t+K}, per "
        "split (the probe's train and val episodes may be in its unlabelled training data, the test ones are not):",
        "",
        "| split | attempts | z_hat_{t+K} MSE | z_t MSE at K | median z_hat / z_t | p (ratios below the test split's) |",
        "|---|---|---|---|---|---|",
    ]
    for split, e in res.guard_latent_by_split.items():
        p = e.get("p_smaller_than_test")
        lines.append(
            f"| {split} | {e['attempts']} | {e['guard_latent_mse_at_k']:.4f} | {e['persistence_mse_at_k']:.4f} | "
            f"{e['median_ratio']:.2f} | {'' if p is None else f'{p:.3g}'} |"
        )
    return [*lines, *memorisation_warning(res)]


def memorisation_warning(res: EvaluationResults) -> list[str]:
    """A blank line and a warning when some split reads as memorised (for the rollout and the CV sections)."""
    if not res.memorised:
        return []
    test = res.guard_latent_by_split["test"]["median_ratio"]
    named = ", ".join(
        f"{s} {res.guard_latent_by_split[s]['median_ratio']:.2f}, p = {res.guard_latent_by_split[s]['p_smaller_than_test']:.2g}"
        for s in res.memorised
    )
    return [
        "",
        f"**Memorised:** the rollout/z_t ratios of the {' and '.join(res.memorised)} attempts (median {named}) are "
        f"below the test attempts' ({test:.2f}): the world model learned the futures of those episodes, so "
        "the cross-validation, which pools them, overstates what the guard does on new episodes. Read the "
        "held-out test split, or train the world model without those episodes.",
    ]


def cv_section(res: EvaluationResults) -> list[str]:
    if not res.cv:
        return []
    n_seeds = len(res.cv[0].seed_aucs)
    lines = [
        "## Cross-validation (paper protocol)",
        "",
        f"ROC AUC, mean +- std over {n_seeds} seeded stratified k-fold runs.",
        "",
    ]
    lines += [
        "| Method | AUC | paired bootstrap CI of the difference vs " + res.cv_reference + " |",
        "|---|---|---|",
    ]
    for row in res.cv:
        ci = res.bootstrap.get(row.name)
        ci_text = (
            f"{ci.difference:+.3f} [{ci.low:+.3f}, {ci.high:+.3f}] ({ci.confidence:.0%}{', excludes 0' if ci.excludes_zero else ''})"
            if ci
            else ""
        )
        lines.append(f"| {row.name} | {row.mean:.3f} +- {row.std:.3f} | {ci_text} |")
    return [*lines, *memorisation_warning(res)]


def datasets_lines(provenance: dict) -> list[str]:
    """Which dataset roots, and which of their episodes, each split read (contactguard-eval's provenance)."""
    datasets, episodes = provenance.get("datasets") or {}, provenance.get("episodes") or {}
    parts = []
    for split, roots in datasets.items():
        if not roots:
            continue
        chosen = episodes_per_root(len(roots), episodes.get(split), f"--{split}_episodes", f"--{split}")
        named = [
            f"`{root}`" + ("" if e is None else f" (episodes {name_episodes(e)})")
            for root, e in zip(roots, chosen, strict=True)
        ]
        parts.append(f"{split}: " + ", ".join(named))
    return [f"Datasets ({'; '.join(parts)}).", ""] if parts else []


def render_markdown(res: EvaluationResults, figures: dict[str, str]) -> str:
    counts = ", ".join(
        f"{s}: {c['failures']} failures / {c['successes']} successes" for s, c in res.counts.items()
    )
    lines = [
        "# ContactGuard evaluation",
        "",
        f"Attempts ({counts}). Label 1 = failure; abort = P(fail) > tau.",
        "",
        *datasets_lines(res.provenance),
    ]
    lines += ["## Held-out test split", "", "Trained methods: fit on train, tau on validation.", ""]
    lines += held_out_table(res)
    lines += ["", *(f"- {name}: {text}" for name, text in res.descriptions.items())]
    lines += ["", *per_kind_section(res), "", *rollout_error_section(res), ""]
    lines += ["", *ablation_section(res), "", *cv_section(res), "", *per_cause_section(res), ""]
    lines += ["", *readout_section(res)]
    if res.notes:
        lines += ["## Notes", "", *(f"- {note}" for note in res.notes), ""]
    lines += [f"![{name}]({file})" for name, file in figures.items()]
    return "\n".join(lines) + "\n"


def write_outputs(res: EvaluationResults, out_dir: Path) -> dict[str, Path]:
    """Write metrics.json, report.md, roc.png, p_fail_hist.png, ablations.png, rollout_error.png and
    readout.png into out_dir."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"roc": plot_roc_curves(res.run(), out_dir / "roc.png")}
    guard = res.find(res.guard)
    if guard is not None:
        paths["p_fail_hist"] = plot_score_histograms(guard, out_dir / "p_fail_hist.png")
    if len(res.ablation_aucs()) > 1:
        paths["ablations"] = plot_ablation_bars(res.ablation_aucs(), out_dir / "ablations.png")
    if res.rollout_error:
        paths["rollout_error"] = plot_rollout_error(res.rollout_error, out_dir / "rollout_error.png")
    if res.readout:
        paths["readout"] = plot_readout(res.readout, out_dir / "readout.png", res.provenance.get("k_pre"))
    paths["metrics"] = out_dir / "metrics.json"
    paths["metrics"].write_text(json.dumps(results_to_dict(res), indent=2))
    figures = {k: p.name for k, p in paths.items() if p.suffix == ".png"}
    paths["report"] = out_dir / "report.md"
    paths["report"].write_text(render_markdown(res, figures))
    return paths
