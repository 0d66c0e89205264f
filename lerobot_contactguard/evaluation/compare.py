"""Results of several runs side by side (e.g. ``contactguard-demo`` on several benchmark seeds): which numbers
replicate and which belong to one split.

A run is a folder with ``evaluate/metrics.json`` (a demo output) or ``metrics.json`` (a ``contactguard-eval``
output), or with ``closed_loop.json`` alone (a ``contactguard-closed-loop`` output, e.g. a longer closed loop of a
demo's guard); a demo's ``closed_loop/closed_loop.json`` and its benchmark's ``simulate/report/report.json`` are
read when present. A bootstrap difference *replicates* when its 95 % interval excludes 0 with the same sign in every
run. For a closed loop it also reads, from the episodes of its report, what any tau would have given on the
guard's first decisions against one set of ``OperatingTargets`` for every run (``mode_metrics`` on its episode
rows).
"""

from __future__ import annotations

import json
from pathlib import Path

from lerobot_contactguard.evaluation.closed_loop import EpisodeResult, OperatingTargets, mode_metrics
from lerobot_contactguard.sim.report import PLAN_KEYS

METRICS = ("evaluate/metrics.json", "metrics.json")
CLOSED_LOOPS = ("closed_loop/closed_loop.json", "closed_loop.json")
SIM_REPORT = "simulate/report/report.json"


def _first_file(run: Path, names: tuple[str, ...]) -> Path | None:
    return next((run / n for n in names if (run / n).is_file()), None)


def read_run(run: Path, targets: OperatingTargets | None = None) -> dict:
    """What one run measured: CV AUC, test AUC and bootstrap per method (a run with metrics), its closed loop
    (with its first decisions' trade-off against ``targets``, default ``OperatingTargets()``) and plan
    predictability, each where the run has it; a clear error naming the files looked for when it has none."""
    run = Path(run)
    metrics_file, closed_file = _first_file(run, METRICS), _first_file(run, CLOSED_LOOPS)
    if metrics_file is None and closed_file is None:
        raise FileNotFoundError(
            f"run {run} has no {' or '.join(METRICS + CLOSED_LOOPS)}: pass a contactguard-demo output_dir, a "
            "contactguard-eval one or a contactguard-closed-loop one."
        )
    summary: dict = {"run": str(run)}
    if metrics_file is not None:
        summary.update(_offline(json.loads(metrics_file.read_text())))
    if closed_file is not None:
        keys = ("prevention_rate", "false_abort_rate", "success_rate_unguarded", "success_rate_guarded")
        report = json.loads(closed_file.read_text())
        summary["closed_loop"] = {}
        # each abort mode scored again from its episode rows, so an older report gets every column too
        for mode in report["metrics"]:
            m = mode_metrics(*_paired_episodes(report, mode), report["guard"]["tau"], targets)
            summary["closed_loop"][mode] = {
                **{k: m[k] for k in keys},
                "first_decision_auc": m["first_decision_auc"]["auc"],
                "tradeoff": m["first_decision_tradeoff"],
                "by_perturbation_mode": m["by_perturbation_mode"],
            }
    sim = run / SIM_REPORT
    if sim.is_file():
        report = json.loads(sim.read_text())
        every = sum(entry["attempts"] for entry in report["splits"].values())
        summary["plan"] = {name: _plan_aucs(report.get(key), every) for name, key in PLAN_KEYS.items()}
    return summary


def _plan_aucs(plan: dict | None, every: int) -> dict | None:
    """A benchmark report's plan AUCs on the absolute and the signed deviation (None where an older report has
    no signed one) and the attempts they read (``every``, all of the report's, unless the entry says);
    None where the report has none."""
    if plan is None:
        return None
    return {"auc": plan["auc"], "auc_signed": plan.get("auc_signed"), "attempts": plan.get("attempts", every)}


def _offline(metrics: dict) -> dict:
    """CV AUC, test AUC, bootstrap per method and the bootstrap's reference, from a ``metrics.json``."""
    references = {b.get("reference") for b in metrics["bootstrap_vs_reference"].values()}
    return {
        "cv": {r["name"]: {"mean": r["mean"], "std": r["std"]} for r in metrics["cross_validation"]},
        "test_auc": {r["name"]: r.get("auc") for r in metrics["held_out"] if r.get("status") == "ok"},
        "bootstrap": {
            name: {k: b[k] for k in ("difference", "low", "high", "excludes_zero")}
            for name, b in metrics["bootstrap_vs_reference"].items()
        },
        "reference": next(iter(references), None),
    }


def _paired_episodes(report: dict, mode: str) -> tuple[list[EpisodeResult], list[EpisodeResult]]:
    """The unguarded and ``mode``-guarded episodes of a closed-loop report's rows, paired by index."""
    rows = {(r["abort_mode"], r["index"]): r for r in report["episodes"]}
    indices = sorted(i for m, i in rows if m == mode)

    def episode(row: dict) -> EpisodeResult:
        return EpisodeResult(**{k: v for k, v in row.items() if k != "latency_ms"})  # a summary, not the list

    return [episode(rows[(None, i)]) for i in indices], [episode(rows[(mode, i)]) for i in indices]


def compare_runs(runs: list[Path], targets: OperatingTargets | None = None) -> dict:
    """Every run's summary and, per method, whether its bootstrap difference replicates across the runs."""
    if len(runs) < 2:
        raise ValueError(f"compare needs at least two runs, got {len(runs)}: {[str(r) for r in runs]}")
    summaries = [read_run(r, targets) for r in runs]
    offline = [s for s in summaries if "cv" in s]  # the runs with metrics; a closed-loop folder has none
    references = {s["reference"] for s in offline}
    if len(references) > 1:
        raise ValueError(
            f"the runs bootstrap against different reference methods: {sorted(map(str, references))}"
        )
    methods = [m for m in offline[0]["cv"] if all(m in s["cv"] for s in offline)] if offline else []
    replicates = {}
    for name in methods:
        boots = [s["bootstrap"].get(name) for s in offline]
        if any(b is None for b in boots):
            continue
        signs = {(b["difference"] > 0) for b in boots}
        replicates[name] = all(b["excludes_zero"] for b in boots) and len(signs) == 1
    reference = references.pop() if references else None
    return {"reference": reference, "methods": methods, "runs": summaries, "replicates": replicates}


def run_labels(runs: list[str]) -> list[str]:
    """Each run's column label: its folder's name, or as many of its last path parts as set it apart from every
    other run (two clones' ``outputs/demo`` read ``a/outputs/demo`` and ``b/outputs/demo``)."""
    parts = [Path(r).parts for r in runs]
    labels = []
    for mine in parts:
        n = 1
        while n < len(mine) and sum(p[-n:] == mine[-n:] for p in parts) > 1:
            n += 1
        labels.append("/".join(mine[-n:]))
    return labels


def _f(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def render_markdown(comparison: dict) -> str:
    """The comparison as tables: CV AUC, test AUC and the bootstrap difference per method and run with
    metrics, then every run's closed loop."""
    runs = comparison["runs"]
    names = run_labels([r["run"] for r in runs])
    lines = ["# ContactGuard: runs side by side", "", f"Runs: {', '.join(f'`{r["run"]}`' for r in runs)}."]
    if comparison["methods"]:
        lines += _offline_markdown(comparison, names)
    closed = [(n, r["closed_loop"]) for n, r in zip(names, runs, strict=True) if "closed_loop" in r]
    if closed:
        targets = next(iter(closed[0][1].values()))["tradeoff"]["targets"]
        budget, floor = (f"{100 * targets[k]:.0f} %" for k in ("false_abort_rate", "prevention"))
        lines += [
            "",
            "Closed loop; the last three columns read every tau off the guard's first decisions (the run's own "
            "outcomes: what a threshold can reach, not a way to choose it).",
            "",
            "| run | abort mode | prevented | false aborts | success unguarded | success guarded | first-decision "
            f"AUC | most prevented, false aborts <= {budget} | fewest false aborts, prevented >= {floor} "
            "| a tau meets both |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for n, modes in closed:
            for mode, m in modes.items():
                vals = [m["prevention_rate"], m["false_abort_rate"]]
                vals += [m["success_rate_unguarded"], m["success_rate_guarded"], m["first_decision_auc"]]
                t = m["tradeoff"]
                picks = ["n/a", "n/a", "n/a"]
                if t["at_tau"] is not None:
                    best, fewest = t["best_within_false_aborts"], t["fewest_false_aborts"]
                    picks = [
                        f"{best['prevention_rate']:.3f} (tau {best['tau']:.3f})",
                        f"{fewest['false_abort_rate']:.3f} (tau {fewest['tau']:.3f})",
                        "yes" if t["meets_targets"] else "no",
                    ]
                lines.append(f"| {n} | `{mode}` | " + " | ".join([*map(_f, vals), *picks]) + " |")
        lines += _by_mode_markdown(closed)
    plans = [(n, r["plan"]) for n, r in zip(names, runs, strict=True) if "plan" in r]
    if plans:
        lines += _plan_markdown(plans)
    return "\n".join(lines) + "\n"


def _plan_markdown(plans: list[tuple[str, dict]]) -> list[str]:
    """The benchmark reports' plan AUCs, absolute / signed, of every attempt and of the labelled splits."""
    lines = [
        "",
        "What the drawn perturbation decides (each benchmark report's CV AUC of a monitor that knew the plan's "
        "deviation, on its absolute / signed values; labelled: the guard's training and validation attempts "
        "alone, as many as its probe and tau learn from).",
        "",
        "| run | every attempt: absolute / signed | labelled attempts: absolute / signed |",
        "|---|---|---|",
    ]
    for n, plan in plans:
        cells = []
        for name in PLAN_KEYS:
            p = plan[name]
            cells.append("n/a" if p is None else f"{_f(p['auc'])} / {_f(p['auc_signed'])} ({p['attempts']})")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return lines


def _by_mode_markdown(closed: list[tuple[str, dict]]) -> list[str]:
    """The first decisions' AUC within each perturbation mode, one row per run and abort mode."""
    modes = sorted({name for _, ms in closed for m in ms.values() for name in m["by_perturbation_mode"]})
    if not modes:
        return []
    lines = [
        "",
        "First-decision AUC within each perturbation mode (its episodes; n/a: one outcome only): a run rich in "
        "a mode its guard reads poorly reads lower as a whole.",
        "",
        "| run | abort mode | " + " | ".join(modes) + " |",
        "|---|---|" + "---|" * len(modes),
    ]
    for n, ms in closed:
        for mode, m in ms.items():
            rows = m["by_perturbation_mode"]
            cells = [
                f"{_f(rows[k]['first_decision_auc'])} ({rows[k]['episodes']})" if k in rows else ""
                for k in modes
            ]
            lines.append(f"| {n} | `{mode}` | " + " | ".join(cells) + " |")
    return lines


def _offline_markdown(comparison: dict, labels: list[str]) -> list[str]:
    """CV AUC, test AUC and the bootstrap difference per method, one column group per run with metrics
    (``labels``: every run's, in order)."""
    with_metrics = [(n, r) for n, r in zip(labels, comparison["runs"], strict=True) if "cv" in r]
    names, runs = [n for n, _ in with_metrics], [r for _, r in with_metrics]
    ref = comparison["reference"]
    lines = [
        f"CV: mean +- std over the CV seeds; bootstrap: the paired 95 % interval of the CV AUC difference against "
        f"{ref}; replicates: it excludes 0 with the same sign in every run with metrics.",
        "",
        "| method | " + " | ".join(f"CV {n}" for n in names) + " | " + " | ".join(f"test {n}" for n in names),
    ]
    lines[-1] += " | " + " | ".join(f"vs {ref} {n}" for n in names) + " | replicates |"
    lines.append("|---|" + "---|" * (3 * len(runs) + 1))
    for name in comparison["methods"]:
        cv = [f"{r['cv'][name]['mean']:.3f} +- {r['cv'][name]['std']:.3f}" for r in runs]
        test = [_f(r["test_auc"].get(name)) for r in runs]
        boot = []
        for r in runs:
            b = r["bootstrap"].get(name)
            boot.append("" if b is None else f"{b['difference']:+.3f} [{b['low']:+.3f}, {b['high']:+.3f}]")
        rep = comparison["replicates"].get(name)
        cells = [*cv, *test, *boot, "" if rep is None else ("yes" if rep else "no")]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def write_comparison(runs: list[Path], output_dir: Path, targets: OperatingTargets | None = None) -> dict:
    """``compare.json`` and ``compare.md`` in ``output_dir`` (which must not hold them yet)."""
    output_dir = Path(output_dir)
    files = [output_dir / "compare.json", output_dir / "compare.md"]
    existing = [str(t) for t in files if t.exists()]
    if existing:
        raise FileExistsError(f"{existing} exist already: choose another --output_dir (nothing was changed).")
    comparison = compare_runs(runs, targets)
    output_dir.mkdir(parents=True, exist_ok=True)
    files[0].write_text(json.dumps(comparison, indent=2))
    files[1].write_text(render_markdown(comparison))
    return comparison
