"""Results of several runs side by side (e.g. ``contactguard-demo`` on several benchmark seeds): which numbers
replicate and which belong to one split.

A run is a folder with ``evaluate/metrics.json`` (a demo output) or ``metrics.json`` (a ``contactguard-eval``
output); a demo's ``closed_loop/closed_loop.json`` and its benchmark's ``simulate/report/report.json`` are read
when present. A bootstrap difference *replicates* when its 95 % interval excludes 0 with the same sign in every
run. For a closed loop it also reads, from the episodes of its report, what any tau would have given on the
guard's first decisions against one set of ``OperatingTargets`` for every run (``first_decision_tradeoff``).
"""

from __future__ import annotations

import json
from pathlib import Path

from lerobot_contactguard.evaluation.closed_loop import OperatingTargets, first_decision_tradeoff

METRICS = ("evaluate/metrics.json", "metrics.json")
CLOSED_LOOP = "closed_loop/closed_loop.json"
SIM_REPORT = "simulate/report/report.json"


def metrics_path(run: Path) -> Path:
    """The run's contactguard-eval ``metrics.json``; a clear error naming both places looked at."""
    for name in METRICS:
        if (Path(run) / name).is_file():
            return Path(run) / name
    raise FileNotFoundError(
        f"run {run} has no {' or '.join(METRICS)}: pass a contactguard-demo output_dir or a contactguard-eval one."
    )


def read_run(run: Path, targets: OperatingTargets | None = None) -> dict:
    """What one run measured: CV AUC, test AUC and bootstrap per method, closed loop (with its first
    decisions' trade-off against ``targets``, default ``OperatingTargets()``) and plan predictability."""
    run = Path(run)
    metrics = json.loads(metrics_path(run).read_text())
    summary: dict = {
        "run": str(run),
        "cv": {r["name"]: {"mean": r["mean"], "std": r["std"]} for r in metrics["cross_validation"]},
        "test_auc": {r["name"]: r.get("auc") for r in metrics["held_out"] if r.get("status") == "ok"},
        "bootstrap": {
            name: {k: b[k] for k in ("difference", "low", "high", "excludes_zero")}
            for name, b in metrics["bootstrap_vs_reference"].items()
        },
    }
    references = {b.get("reference") for b in metrics["bootstrap_vs_reference"].values()}
    summary["reference"] = next(iter(references), None)
    closed = run / CLOSED_LOOP
    if closed.is_file():
        keys = ("prevention_rate", "false_abort_rate", "success_rate_unguarded", "success_rate_guarded")
        report = json.loads(closed.read_text())
        summary["closed_loop"] = {
            mode: {
                **{k: m.get(k) for k in keys},
                "first_decision_auc": m["first_decision_auc"]["auc"],
                "tradeoff": _tradeoff(report, mode, targets or OperatingTargets()),
            }
            for mode, m in report["metrics"].items()
        }
    sim = run / SIM_REPORT
    if sim.is_file():
        plan = json.loads(sim.read_text()).get("plan_predictability")
        summary["plan_auc"] = None if plan is None else plan["auc"]
    return summary


def _tradeoff(report: dict, mode: str, targets: OperatingTargets) -> dict:
    """``first_decision_tradeoff`` of one abort mode from a closed-loop report's episode rows (paired by
    index with the unguarded run's) and its guard's tau."""
    rows = {(r["abort_mode"], r["index"]): r for r in report["episodes"]}
    indices = sorted(i for m, i in rows if m == mode)
    failed = [not rows[(None, i)]["success"] for i in indices]
    first = [rows[(mode, i)]["first_p_fail"] for i in indices]
    return first_decision_tradeoff(failed, first, report["guard"]["tau"], targets)


def compare_runs(runs: list[Path], targets: OperatingTargets | None = None) -> dict:
    """Every run's summary and, per method, whether its bootstrap difference replicates across the runs."""
    if len(runs) < 2:
        raise ValueError(f"compare needs at least two runs, got {len(runs)}: {[str(r) for r in runs]}")
    summaries = [read_run(r, targets) for r in runs]
    references = {s["reference"] for s in summaries}
    if len(references) > 1:
        raise ValueError(
            f"the runs bootstrap against different reference methods: {sorted(map(str, references))}"
        )
    methods = [m for m in summaries[0]["cv"] if all(m in s["cv"] for s in summaries)]
    replicates = {}
    for name in methods:
        boots = [s["bootstrap"].get(name) for s in summaries]
        if any(b is None for b in boots):
            continue
        signs = {(b["difference"] > 0) for b in boots}
        replicates[name] = all(b["excludes_zero"] for b in boots) and len(signs) == 1
    return {"reference": references.pop(), "methods": methods, "runs": summaries, "replicates": replicates}


def _f(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"


def render_markdown(comparison: dict) -> str:
    """The comparison as tables: CV AUC, test AUC and the bootstrap difference per method and run."""
    runs = comparison["runs"]
    names = [Path(r["run"]).name for r in runs]
    ref = comparison["reference"]
    lines = [
        "# ContactGuard: runs side by side",
        "",
        f"Runs: {', '.join(f'`{r["run"]}`' for r in runs)}. CV: mean +- std over the CV seeds; bootstrap: the "
        f"paired 95 % interval of the CV AUC difference against {ref}; replicates: it excludes 0 with the same "
        "sign in every run.",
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
    plans = [(n, r["plan_auc"]) for n, r in zip(names, runs, strict=True) if "plan_auc" in r]
    if plans:
        lines += ["", "What the drawn perturbation decides (benchmark report, CV AUC): "]
        lines[-1] += ", ".join(f"{n} {_f(v)}" for n, v in plans)
    return "\n".join(lines) + "\n"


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
