"""PNG figures of an evaluation: ROC curves, P(fail) histograms by class with tau, ablation bars.

Uses matplotlib's object API (Figure + Agg canvas), so no GUI backend or global pyplot state is involved.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from sklearn.metrics import roc_curve

from lerobot_contactguard.evaluation.held_out import MethodResult
from lerobot_contactguard.evaluation.readout import ReadoutCurve


def plot_roc_curves(results: list[MethodResult], path: Path) -> Path:
    """One ROC curve per method on the test split, AUC in the legend, chance diagonal."""
    fig = Figure(figsize=(5.5, 5))
    ax = fig.subplots()
    for result in results:
        fpr, tpr, _ = roc_curve(result.labels, result.scores)
        ax.plot(fpr, tpr, label=f"{result.name} (AUC {result.metrics.auc:.3f})")
    ax.plot([0, 1], [0, 1], color="grey", linestyle=":", linewidth=1)
    ax.set(xlabel="false-abort rate (FPR)", ylabel="recall (TPR)", title="ROC on held-out attempts")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def plot_score_histograms(result: MethodResult, path: Path, bins: int = 20) -> Path:
    """Histogram of the method's test scores for successes and failures, with its threshold tau."""
    fig = Figure(figsize=(5.5, 3.5))
    ax = fig.subplots()
    edges = np.linspace(
        min(result.scores.min(), result.metrics.tau), max(result.scores.max(), result.metrics.tau), bins + 1
    )
    for label, name, color in ((0, "success", "tab:blue"), (1, "failure", "tab:red")):
        ax.hist(result.scores[result.labels == label], bins=edges, alpha=0.6, color=color, label=name)
    ax.axvline(result.metrics.tau, color="black", linestyle="--", label=f"tau = {result.metrics.tau:.3f}")
    ax.set(xlabel="P(fail)", ylabel="attempts", title=f"{result.name}: scores by outcome")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def plot_ablation_bars(aucs: dict[str, float], path: Path) -> Path:
    """Bars of test AUC per ablation row (Full, Current latent, corrupted chunks), chance at 0.5."""
    fig = Figure(figsize=(5.5, 3.5))
    ax = fig.subplots()
    names = list(aucs)
    ax.bar(range(len(names)), [aucs[n] for n in names], color="tab:green")
    ax.axhline(0.5, color="grey", linestyle=":", label="chance")
    ax.set_xticks(range(len(names)), names, rotation=20, ha="right", fontsize=8)
    ax.set(ylim=(0, 1), ylabel="test ROC AUC", title="Action-conditioning ablations")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def plot_rollout_error(error: dict[str, list[float]], path: Path) -> Path:
    """MSE to the real z_{t+k} per rollout step k: the world model's rollout and "nothing changes" (z_t)."""
    fig = Figure(figsize=(5.5, 3.5))
    ax = fig.subplots()
    steps = np.arange(1, len(error["rollout"]) + 1)
    ax.plot(steps, error["rollout"], marker=".", label="rollout z_hat_{t+k}")
    ax.plot(steps, error["persistence"], linestyle="--", label="nothing changes (z_t)")
    ax.set(
        xlabel="rollout step k (frames ahead)",
        ylabel="MSE to the real z_{t+k}",
        title="Rollout error, test attempts",
    )
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path


def plot_readout(curve: ReadoutCurve, path: Path, closure_step: int | None = None) -> Path:
    """Cross-validated AUC per step k: the probe on the real z_{t+k} and on the rollout's z_hat_{t+k}, with
    z_t's level, chance and (when known) the closure step."""
    fig = Figure(figsize=(5.5, 3.5))
    ax = fig.subplots()
    ax.plot(curve.steps, curve.real, marker=".", label="real z_{t+k} (reads the future)")
    ax.plot(curve.steps, curve.rollout, marker=".", label="rollout z_hat_{t+k}")
    ax.axhline(curve.current, color="tab:grey", linestyle="--", label="current latent z_t")
    ax.axhline(0.5, color="grey", linestyle=":", linewidth=1)
    if closure_step is not None:
        ax.axvline(closure_step, color="black", linewidth=1, alpha=0.4, label="gripper closes")
    ax.set(
        xlabel="step k (frames ahead of the anchor)",
        ylabel="cross-validated ROC AUC",
        ylim=(0.3, 1.02),
        title="Where the outcome becomes readable",
    )
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return path
