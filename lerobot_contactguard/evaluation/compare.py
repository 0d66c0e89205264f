"""Results of several runs side by side (e.g. ``contactguard-demo`` on several benchmark seeds): which numbers
replicate and which belong to one split.

A run is a folder with ``evaluate/metrics.json`` (a demo output) or ``metrics.json`` (a ``contactguard-eval``
output), or with ``closed_loop.json`` alone (a ``contactguard-closed-loop`` output, e.g. a longer closed loop of a
demo's guard); a demo's ``closed_loop/closed_loop.json`` and its benchmark's ``simulate/report/report.json`` are
read when present, and a digest of its benchmark's and its two stages' files tells which runs hold the same
contents. For a run with metrics it also reads the guard's own test rows: its operating point at tau, its AUC with
every chunk shuffled or replaced by a constant one, and the counterfactual swap. A bootstrap difference
*replicates* when its 95 % interval excludes 0 with the same sign in every run. For a closed loop it also reads,
from the episodes of its report, what any tau would have given on the guard's first decisions against one set of
``OperatingTargets`` for every run (``mode_metrics`` on its episode rows), and, for two closed loops of the same
episodes whose guards decide at different anchors (``k_pre``), what a guard that decided at both would have given
(``two_anchor_tradeoff``).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from itertools import combinations
from pathlib import Path

import numpy as np

from lerobot_contactguard.evaluation.closed_loop import (
    EpisodeResult,
    OperatingTargets,
    first_decision_tradeoff,
    mode_metrics,
    operating_picks,
    operating_point,
)
from lerobot_contactguard.sim.constants import SPLITS
from lerobot_contactguard.sim.report import PLAN_KEYS

METRICS = ("evaluate/metrics.json", "metrics.json")
CLOSED_LOOPS = ("closed_loop/closed_loop.json", "closed_loop.json")
SIM_REPORT = "simulate/report/report.json"

CONTENT = {
    **{split: f"simulate/{split}" for split in SPLITS},
    "first stage": "train_world_model/checkpoints/last/pretrained_model/model.safetensors",
    "second stage": "train_predictor/model.safetensors",
}
"""The parts of a demo run whose contents ``content_digests`` reads: each benchmark split, then each stage's
weights."""
CONTENT_SUFFIXES = (".parquet", ".mp4", ".png", ".jsonl")
"""The files of a benchmark split that hold what it recorded: data, frames and attempt rows (not ``info.json`` and
``stats.json``, which lerobot writes with their keys in no fixed order)."""


def content_digests(run: Path) -> dict[str, str | None]:
    """SHA-256 of each part of ``CONTENT`` under a demo run (a split: the relative paths and contents of its
    ``CONTENT_SUFFIXES`` files; a stage: its weights file), None where the run has no such part. Two runs with
    one digest hold the same contents there."""
    digests = {}
    for part, relative in CONTENT.items():
        path = Path(run) / relative
        files = sorted(f for f in path.rglob("*") if f.suffix in CONTENT_SUFFIXES) if path.is_dir() else []
        files = [path] if path.is_file() else files
        digest = hashlib.sha256()
        for f in files:
            digest.update(str(f.relative_to(path.parent)).encode() + b"\0" + _file_content(f))
        digests[part] = digest.hexdigest() if files else None
    return digests


def _file_content(path: Path) -> bytes:
    """A file's bytes; a parquet file's table as Arrow IPC, without its schema metadata: the same rows written by
    another pyarrow (whose version the file and its pandas metadata record) or in other row groups read alike."""
    if path.suffix != ".parquet":
        return path.read_bytes()
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(path).replace_schema_metadata(None).combine_chunks()
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, table.schema) as writer:
        writer.write_table(table)
    return sink.getvalue().to_pybytes()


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
        paired = {mode: _paired_episodes(report, mode) for mode in report["metrics"]}
        for mode, (unguarded, guarded) in paired.items():
            m = mode_metrics(unguarded, guarded, report["guard"]["tau"], targets)
            summary["closed_loop"][mode] = {
                **{k: m[k] for k in keys},
                "first_decision_auc": m["first_decision_auc"]["auc"],
                "first_decision_brier": m["first_decision_auc"]["brier"],
                "tradeoff": m["first_decision_tradeoff"],
                "by_perturbation_mode": m["by_perturbation_mode"],
            }
        # any mode's first decisions: until its first decision every mode's episode is the unguarded one
        if paired:
            unguarded, guarded = next(iter(paired.values()))
            summary["first_decisions"] = {
                "k_pre": report["guard"]["k_pre"],
                "tau": report["guard"]["tau"],
                "episodes": [
                    {"episode_seed": u.episode_seed, "failed": not u.success, "first_p_fail": g.first_p_fail}
                    for u, g in zip(unguarded, guarded, strict=True)
                ],
            }
    content = content_digests(run)
    if any(content.values()):
        summary["content"] = content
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
    """CV AUC, test AUC, bootstrap per method and the bootstrap's reference, from a ``metrics.json``; and the
    guard's own test rows (``_guard_test``)."""
    references = {b.get("reference") for b in metrics["bootstrap_vs_reference"].values()}
    return {
        "cv": {r["name"]: {"mean": r["mean"], "std": r["std"]} for r in metrics["cross_validation"]},
        "test_auc": {r["name"]: r.get("auc") for r in metrics["held_out"] if r.get("status") == "ok"},
        "bootstrap": {
            name: {k: b[k] for k in ("difference", "low", "high", "excludes_zero")}
            for name, b in metrics["bootstrap_vs_reference"].items()
        },
        "reference": next(iter(references), None),
        "guard_test": _guard_test(metrics),
    }


def _guard_test(metrics: dict) -> dict:
    """The guard (``name``; its test AUC is ``test_auc[name]``) on the test split: at its ``tau``, ``recall`` and
    ``false_abort_rate`` (None where its row has no score); its AUC with each chunk ablation (``ablations``:
    name -> AUC, e.g. ``shuffled``, ``zero``, ``mean``); the share of successes whose P(fail) a failure's chunk
    raises (``swap_raised``). Each is None (``ablations`` empty) where an older ``metrics.json`` lacks it."""
    guard = metrics.get("guard")
    row = next((r for r in metrics["held_out"] if r["name"] == guard and r.get("status") == "ok"), None)
    swap = metrics.get("counterfactual_swap", {}).get(guard)
    return {
        "name": guard,
        **{k: None if row is None else row.get(k) for k in ("tau", "recall", "false_abort_rate")},
        "ablations": {name: a.get("auc") for name, a in metrics.get("ablations", {}).items()},
        "swap_raised": None if swap is None else swap.get("fraction_raised"),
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
    return {
        "reference": reference,
        "methods": methods,
        "runs": summaries,
        "replicates": replicates,
        "two_anchors": two_anchor_pairs(summaries, targets),
    }


def two_anchor_tradeoff(
    failed: list[bool],
    early: list[float | None],
    late: list[float | None],
    taus: tuple[float, float],
    targets: OperatingTargets,
) -> dict:
    """What a guard that decides twice on each grasp would have given: vetoed when its earlier first P(fail)
    (``early[i]``, e.g. 15 frames before the closure) exceeds tau_early or its later one (``late[i]``, e.g. 5
    frames before) exceeds tau_late, against the unguarded outcomes ``failed[i]`` of the same episodes.

    A pass changes nothing, so until its later decision a guarded episode is the unguarded one, and each pair of
    thresholds follows from the two runs' first decisions alone; episodes without both are left out. Every pair
    is read off the outcomes: what two thresholds *can* reach, never which to choose. Returns ``episodes``,
    ``failures``; ``early`` and ``late`` (``first_decision_tradeoff`` of each anchor alone on the same episodes,
    its ``points`` dropped); ``both``: ``at_taus`` (the two runs' own taus, ``taus``), ``points`` (every pair:
    tau_early, tau_late and ``operating_point``) and ``operating_picks`` of them; all None with one outcome only.
    """
    kept = [
        (f, e, lt) for f, e, lt in zip(failed, early, late, strict=True) if e is not None and lt is not None
    ]
    y = np.array([f for f, _, _ in kept], dtype=bool)  # (N,)
    p_early, p_late = (np.array([k[i] for k in kept], dtype=np.float64) for i in (1, 2))  # (N,) each
    result = {"episodes": len(y), "failures": int(y.sum()), "targets": asdict(targets)}
    if y.all() or not y.any():
        return {**result, "early": None, "late": None, "both": None}
    alone = {
        name: {k: v for k, v in first_decision_tradeoff(y, p, tau, targets).items() if k != "points"}
        for name, p, tau in (("early", p_early, taus[0]), ("late", p_late, taus[1]))
    }

    def point(tau_early: float, tau_late: float) -> dict:
        veto = (p_early > tau_early) | (p_late > tau_late)
        return {"tau_early": float(tau_early), "tau_late": float(tau_late), **operating_point(veto, y)}

    # ascending in both; the highest of each vetoes nothing there, so each anchor alone is among the pairs
    points = [point(a, b) for a in [0.0, *np.unique(p_early)] for b in [0.0, *np.unique(p_late)]]
    both = {"at_taus": point(*taus), "points": points, **operating_picks(points, targets)}
    return {**result, **alone, "both": both}


def two_anchor_pairs(summaries: list[dict], targets: OperatingTargets | None = None) -> list[dict]:
    """``two_anchor_tradeoff`` for every two runs whose closed loops ran the same episodes (episode seeds and
    unguarded outcomes) with guards that decide at different anchors, the earlier anchor (larger ``k_pre``)
    first; ``runs``: their indices in ``summaries``."""
    pairs = []
    for i, j in combinations(range(len(summaries)), 2):
        a, b = (summaries[k].get("first_decisions") for k in (i, j))
        if a is None or b is None or a["k_pre"] == b["k_pre"]:
            continue
        same = [(e["episode_seed"], e["failed"]) for e in a["episodes"]]
        if same != [(e["episode_seed"], e["failed"]) for e in b["episodes"]]:
            continue
        (ie, early), (il, late) = sorted(((i, a), (j, b)), key=lambda x: -x[1]["k_pre"])
        tradeoff = two_anchor_tradeoff(
            [e["failed"] for e in early["episodes"]],
            [e["first_p_fail"] for e in early["episodes"]],
            [e["first_p_fail"] for e in late["episodes"]],
            (early["tau"], late["tau"]),
            targets or OperatingTargets(),
        )
        pairs.append({"runs": [ie, il], "k_pre": [early["k_pre"], late["k_pre"]], **tradeoff})
    return pairs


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


def _table(caption: str, columns: list[str]) -> list[str]:
    """A markdown table's caption paragraph, header row and rule, after a blank line."""
    return ["", caption, "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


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
            f"AUC | first-decision Brier | most prevented, false aborts <= {budget} | fewest false aborts, "
            f"prevented >= {floor} | a tau meets both |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for n, modes in closed:
            for mode, m in modes.items():
                vals = [m["prevention_rate"], m["false_abort_rate"]]
                vals += [m["success_rate_unguarded"], m["success_rate_guarded"], m["first_decision_auc"]]
                vals.append(m["first_decision_brier"])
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
    if comparison.get("two_anchors"):
        lines += _two_anchor_markdown(comparison["two_anchors"], names)
    plans = [(n, r["plan"]) for n, r in zip(names, runs, strict=True) if "plan" in r]
    if plans:
        lines += _plan_markdown(plans)
    contents = [(n, r["content"]) for n, r in zip(names, runs, strict=True) if "content" in r]
    if contents:
        lines += _content_markdown(contents)
    return "\n".join(lines) + "\n"


def _content_markdown(contents: list[tuple[str, dict]]) -> list[str]:
    """Each run's ``content_digests``, 12 hex digits each, with the parts that every run holds alike marked."""
    lines = _table(
        "Content: SHA-256 of each benchmark split's data (its parquet tables' rows), frames and attempt rows and of "
        "each stage's weights (12 hex digits; the same digits, the same contents; = marks a part that every run "
        "holds alike).",
        ["run", *CONTENT],
    )
    alike = {p for p in CONTENT if len({c[p] for _, c in contents}) == 1 and contents[0][1][p] is not None}
    for n, content in contents:
        cells = [
            "n/a" if content[p] is None else content[p][:12] + (" =" if p in alike else "") for p in CONTENT
        ]
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    return lines


def _two_anchor_markdown(pairs: list[dict], names: list[str]) -> list[str]:
    """One row per pair of closed loops of the same episodes at two anchors: the fewest false aborts at the
    prevention floor and the most prevention within the false-abort budget, of each anchor alone and of both."""
    targets = pairs[0]["targets"]
    budget, floor = (f"{100 * targets[k]:.0f} %" for k in ("false_abort_rate", "prevention"))
    lines = [
        "",
        "Deciding twice: two closed loops of the same episodes whose guards decide at different anchors (frames "
        "before the closure), read as one guard that vetoes when either first decision exceeds its own tau; every "
        "pair of taus read off the outcomes (what two thresholds can reach, not a way to choose them). Counts of "
        "episodes; at the runs' taus: both guards as they were fit.",
        "",
        f"| runs (earlier / later) | k_pre | failures / episodes | fewest false aborts, prevented >= {floor}: "
        f"earlier / later / both | most prevented, false aborts <= {budget}: earlier / later / both | both at "
        "the runs' taus: prevented / false aborts | two taus meet both |",
        "|---|---|---|---|---|---|---|",
    ]
    for pair in pairs:
        label = " / ".join(names[i] for i in pair["runs"])
        head = (
            f"| {label} | {pair['k_pre'][0]} / {pair['k_pre'][1]} | {pair['failures']} / {pair['episodes']} |"
        )
        if pair["both"] is None:
            lines.append(head + " n/a | n/a | n/a | n/a |")
            continue
        picks = [pair["early"], pair["late"], pair["both"]]
        fewest = " / ".join(f"{q['fewest_false_aborts']['false_aborts']}" for q in picks)
        best = " / ".join(f"{q['best_within_false_aborts']['prevented']}" for q in picks)
        at = pair["both"]["at_taus"]
        meets = "yes" if pair["both"]["meets_targets"] else "no"
        lines.append(f"{head} {fewest} | {best} | {at['prevented']} / {at['false_aborts']} | {meets} |")
    return lines


def _plan_markdown(plans: list[tuple[str, dict]]) -> list[str]:
    """The benchmark reports' plan AUCs, absolute / signed, of every attempt and of the labelled splits."""
    lines = _table(
        "What the drawn perturbation decides (each benchmark report's CV AUC of a monitor that knew the plan's "
        "deviation, on its absolute / signed values; labelled: the guard's training and validation attempts "
        "alone, as many as its probe and tau learn from).",
        ["run", "every attempt: absolute / signed", "labelled attempts: absolute / signed"],
    )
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
    lines = _table(
        "First-decision AUC within each perturbation mode (its episodes; n/a: one outcome only): a run rich in "
        "a mode its guard reads poorly reads lower as a whole.",
        ["run", "abort mode", *modes],
    )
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
    return lines + _guard_test_markdown(names, runs)


def _guard_test_markdown(names: list[str], runs: list[dict]) -> list[str]:
    """One row per run with metrics: the guard on the test split at its tau, with its chunk ablated, and the
    counterfactual swap."""
    ablations = list(dict.fromkeys(a for r in runs for a in r["guard_test"]["ablations"]))  # first-seen order
    lines = _table(
        "The guard on the test split: at its tau; its AUC with every attempt's chunk replaced (shuffled: another "
        "attempt's; zero, mean: a constant chunk, so the forecast reads z_t alone); swap: the share of successes "
        "whose P(fail) rises when given a failure's chunk.",
        [
            "run",
            "test AUC",
            "tau",
            "recall",
            "false-abort rate",
            *(f"AUC, {a} chunks" for a in ablations),
            "swap",
        ],
    )
    for n, r in zip(names, runs, strict=True):
        g = r["guard_test"]
        cells = [r["test_auc"].get(g["name"]), g["tau"], g["recall"], g["false_abort_rate"]]
        cells += [g["ablations"].get(a) for a in ablations]
        swap = "n/a" if g["swap_raised"] is None else f"{100 * g['swap_raised']:.0f} %"
        lines.append(f"| {n} | " + " | ".join([*map(_f, cells), swap]) + " |")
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
