"""Report of a generated benchmark: outcome counts per split and pictures around closure."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import numpy as np

from lerobot_contactguard.sim.constants import ATTEMPTS_FILE, FAILURE_KINDS, LABELLED_SPLITS
from lerobot_contactguard.sim.output import record_entry

PREVENTION_TARGET = 0.6
"""Fraction of the failures a monitor worth deploying vetoes: the closed loop's default target
(``evaluation.closed_loop.OperatingTargets``, which the simulator does not import)."""
FALSE_ABORT_TARGET = 0.1
"""Fraction of the successes it may abort at most: the closed loop's other default target."""

PLAN_KEYS = {"all": "plan_predictability", "labelled": "plan_predictability_labelled"}
"""Keys of ``report.json`` with the plan predictability of every attempt and of the labelled splits alone
(``evaluation.compare`` reads them)."""

PICTURE_OFFSETS = (-8, 0, 8, 16)
"""Frames relative to closure shown in the pictures."""


def read_attempts(root: Path) -> list[dict]:
    """Rows of a dataset's ``meta/contactguard_attempts.jsonl``."""
    path = Path(root) / ATTEMPTS_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: {root} is not a contactguard-sim dataset.")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def split_summary(rows: list[dict]) -> dict:
    """Counts of one split: episodes, successes, failures, per failure kind and per perturbation mode,
    and the range of closure frames."""
    kinds = Counter(row["failure_kind"] for row in rows if row["label"] == 1)
    modes = Counter(row["perturbation_mode"] for row in rows)
    failures = sum(row["label"] for row in rows)
    return {
        "attempts": len(rows),
        "successes": len(rows) - failures,
        "failures": failures,
        "failure_rate": round(failures / len(rows), 3) if rows else None,
        "failure_kinds": {kind: kinds.get(kind, 0) for kind in FAILURE_KINDS},
        "perturbation_modes": dict(sorted(modes.items())),
        "closure_frame": _min_median_max([row["closure_frame"] for row in rows]),
    }


def plan_predictability(rows: list[dict], folds: int = 5, repeats: int = 5) -> dict | None:
    """How much of the outcome the drawn perturbation decides: per perturbation mode the attempts and their
    failure rate, and the cross-validated ROC AUC of a logistic regression on the perturbation's absolute
    field values (``folds``-fold stratified, ``repeats`` shuffles; overall and within each mode that has
    both outcomes). A reference for what a monitor that knew the plan's deviation exactly could reach; a
    mode near 0.5 fails for reasons the plan does not fix (e.g. shaking after the read-out). Its
    ``operating_point``: what one threshold on those scores reaches against the closed loop's targets
    (``PREVENTION_TARGET``, ``FALSE_ABORT_TARGET``): the most failures vetoed with at most 10 % of the
    successes aborted, the fewest successes aborted to veto 60 %, and whether one threshold does both, i.e.
    whether a monitor that knew the plan's deviation could meet them on this benchmark. ``auc_signed``: the
    same regression on the signed values, what a readout linear in the plan's deviation can reach (a miss to
    either side fails alike, so a linear read of a signed deviation sees neither side); ``auc_one_signed``:
    per field, the AUC with that field alone signed, the others absolute (how much of the outcome hangs on
    the magnitude of that field's two-sided deviation). None with fewer than ``folds`` attempts of either
    outcome."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.metrics import roc_auc_score, roc_curve
    from sklearn.model_selection import StratifiedKFold, cross_val_predict
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    labels = np.array([row["label"] for row in rows], dtype=int)
    if min(labels.sum(), len(labels) - labels.sum()) < folds:
        return None
    names = sorted(rows[0]["perturbation"])
    signed = np.array([[row["perturbation"][n] for n in names] for row in rows], dtype=float)  # (N, F)
    modes = np.array([row["perturbation_mode"] for row in rows])

    def cv_scores(x: np.ndarray) -> np.ndarray:
        scores = np.zeros(len(rows))
        for seed in range(repeats):
            model = make_pipeline(
                StandardScaler(), LogisticRegression(class_weight="balanced", max_iter=5000)
            )
            cv = StratifiedKFold(folds, shuffle=True, random_state=seed)
            scores += cross_val_predict(model, x, labels, cv=cv, method="predict_proba")[:, 1] / repeats
        return scores

    def auc(mask: np.ndarray, scores: np.ndarray) -> float | None:
        both = len(set(labels[mask])) == 2
        return round(float(roc_auc_score(labels[mask], scores[mask])), 3) if both else None

    every = np.ones(len(rows), dtype=bool)
    scores = cv_scores(np.abs(signed))
    one_signed = {}
    for i, name in enumerate(names):
        if (signed[:, i] >= 0).all():  # signed is absolute: the same regression as ``scores``
            one_signed[name] = auc(every, scores)
            continue
        x = np.abs(signed)
        x[:, i] = signed[:, i]
        one_signed[name] = auc(every, cv_scores(x))

    false_aborts, prevented, _ = roc_curve(labels, scores)  # one point per threshold, none to all vetoed
    most = float(prevented[false_aborts <= FALSE_ABORT_TARGET].max())
    return {
        "features": names,
        "auc": auc(every, scores),
        "auc_signed": auc(every, cv_scores(signed)),
        "auc_one_signed": one_signed,
        "operating_point": {
            "targets": {"prevention": PREVENTION_TARGET, "false_abort_rate": FALSE_ABORT_TARGET},
            "most_prevented_within_false_aborts": round(most, 3),
            "fewest_false_aborts_preventing": round(
                float(false_aborts[prevented >= PREVENTION_TARGET].min()), 3
            ),
            "one_threshold_meets_both": most >= PREVENTION_TARGET,
        },
        "modes": {
            mode: {
                "attempts": int((modes == mode).sum()),
                "failure_rate": round(float(labels[modes == mode].mean()), 3),
                "auc": auc(modes == mode, scores),
            }
            for mode in sorted(set(modes))
        },
    }


def labelled_predictability(rows_of: dict[str, list[dict]]) -> dict | None:
    """``plan_predictability``'s AUCs (``auc``, ``auc_signed``, ``auc_one_signed``) on the attempts of the
    labelled splits of ``rows_of`` (split -> its attempts' rows) alone: a monitor that knew the plan's
    deviation, learning from as many attempts as the guard's probe and tau do. None as
    ``plan_predictability``."""
    splits = [s for s in rows_of if s in LABELLED_SPLITS]
    rows = [row for s in splits for row in rows_of[s]]
    plan = plan_predictability(rows)
    if plan is None:
        return None
    return {
        "splits": splits,
        "attempts": len(rows),
        **{k: plan[k] for k in ("auc", "auc_signed", "auc_one_signed")},
    }


def _min_median_max(values: list[int]) -> dict[str, float] | None:
    if not values:
        return None
    return {"min": int(min(values)), "median": float(np.median(values)), "max": int(max(values))}


def _frame_images(dataset, episode: int, frame: int, cameras: list[str]) -> list[np.ndarray]:
    """(H, W, 3) float images in [0, 1] of one dataset frame, one per camera."""
    start = int(dataset.meta.episodes["dataset_from_index"][episode])
    length = int(dataset.meta.episodes["length"][episode])
    item = dataset[start + int(np.clip(frame, 0, length - 1))]
    return [item[f"observation.images.{cam}"].permute(1, 2, 0).numpy() for cam in cameras]


def closure_picture(root: Path, rows: list[dict], out_path: Path) -> dict[str, int] | None:
    """PNG grid: one success and one failure, every camera, frames around closure; None without both."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    success = next((r for r in rows if r["label"] == 0), None)
    failure = next((r for r in rows if r["label"] == 1), None)
    if success is None or failure is None:
        return None
    dataset = LeRobotDataset(f"local/{Path(root).name}", root=root)
    cameras = [k.removeprefix("observation.images.") for k in dataset.meta.camera_keys]
    fig, axes = plt.subplots(
        2 * len(cameras), len(PICTURE_OFFSETS), figsize=(2 * len(PICTURE_OFFSETS), 2 * 2 * len(cameras))
    )
    for block, row in enumerate((success, failure)):
        title = "success" if row["label"] == 0 else f"failure: {row['failure_kind']}"
        for col, offset in enumerate(PICTURE_OFFSETS):
            images = _frame_images(dataset, row["episode_index"], row["closure_frame"] + offset, cameras)
            for i, image in enumerate(images):
                ax = axes[block * len(cameras) + i, col]
                ax.imshow(image)
                ax.set_xticks([])
                ax.set_yticks([])
                if col == 0:
                    ax.set_ylabel(f"{title}\n{cameras[i]}", fontsize=7)
                if block == 0 and i == 0:
                    ax.set_title(f"closure {offset:+d}", fontsize=8)
    fig.tight_layout()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=100)
    plt.close(fig)
    return {"success_episode": success["episode_index"], "failure_episode": failure["episode_index"]}


def write_report(output_dir: Path, splits: list[str], extra: dict | None = None) -> dict:
    """Write ``report/report.json``, ``report/report.md`` and ``report/closure_<split>.png``."""
    output_dir = Path(output_dir)
    report_dir = output_dir / "report"
    report: dict = {"output_dir": str(output_dir), "splits": {}, **(extra or {})}
    rows_of: dict[str, list[dict]] = {}
    for split in splits:
        rows = read_attempts(output_dir / split)
        entry = split_summary(rows)
        picture = report_dir / f"closure_{split}.png"
        shown = closure_picture(output_dir / split, rows, picture) if rows else None
        entry["picture"] = picture.name if shown else None
        entry["picture_episodes"] = shown
        report["splits"][split] = entry
        rows_of[split] = rows
    report[PLAN_KEYS["all"]] = plan_predictability([row for rows in rows_of.values() for row in rows])
    report[PLAN_KEYS["labelled"]] = labelled_predictability(rows_of)
    record_entry(output_dir, report_dir.name)  # overwrite=true may delete it, and only what is listed
    report_dir.mkdir(parents=True, exist_ok=True)
    (report_dir / "report.json").write_text(json.dumps(report, indent=2))
    (report_dir / "report.md").write_text(_markdown(report))
    return report


def _markdown(report: dict) -> str:
    lines = ["# ContactGuard simulated grasp benchmark", "", f"Output: `{report['output_dir']}`", ""]
    header = "| split | attempts | successes | failures | rate | " + " | ".join(FAILURE_KINDS) + " |"
    lines += [header, "|" + "---|" * (5 + len(FAILURE_KINDS))]
    for split, entry in report["splits"].items():
        kinds = " | ".join(str(entry["failure_kinds"][k]) for k in FAILURE_KINDS)
        lines.append(
            f"| {split} | {entry['attempts']} | {entry['successes']} | {entry['failures']} | "
            f"{entry['failure_rate']} | {kinds} |"
        )
    for key in ("generation_seconds", "frames", "frames_generated", "frames_per_s"):
        if key in report:
            lines.append(f"\n{key}: {report[key]}")
    lines += _plan_markdown(report[PLAN_KEYS["all"]], report[PLAN_KEYS["labelled"]])
    for split, entry in report["splits"].items():
        if entry["picture"]:
            eps = entry["picture_episodes"]
            lines += [
                "",
                f"## {split}: success (episode {eps['success_episode']}) and failure "
                f"(episode {eps['failure_episode']}) around closure",
                "",
                f"![{split}]({entry['picture']})",
            ]
    return "\n".join(lines) + "\n"


def _plan_markdown(plan: dict | None, labelled: dict | None) -> list[str]:
    if plan is None:
        return []
    lines = [
        "",
        "## What the drawn perturbation decides",
        "",
        "Every split's attempts by perturbation mode; AUC: 5-fold cross-validated logistic regression on the "
        f"absolute perturbation values ({', '.join(plan['features'])}), i.e. what a monitor that knew the "
        "plan's deviation exactly could reach. A mode near 0.5 fails for reasons the plan does not fix.",
        "",
        f"All attempts: AUC {plan['auc']}. {_operating_sentence(plan['operating_point'])}",
        *_signed_lines(plan),
        *_labelled_lines(labelled),
        "",
        "| mode | attempts | failure rate | AUC within the mode |",
        "|---|---|---|---|",
    ]
    for mode, entry in plan["modes"].items():
        auc = "-" if entry["auc"] is None else entry["auc"]
        lines.append(f"| {mode} | {entry['attempts']} | {entry['failure_rate']} | {auc} |")
    return lines


def _signed_lines(plan: dict) -> list[str]:
    """The signed values' AUC and each field's, as a paragraph."""
    one = ", ".join(f"{name} {auc}" for name, auc in plan["auc_one_signed"].items())
    return [
        "",
        f"On the signed values the same regression reads AUC {plan['auc_signed']}: a readout linear in "
        "the plan's deviation sees neither side of a miss that fails to either side. With one field signed "
        f"and the others absolute: {one}.",
    ]


def _labelled_lines(labelled: dict | None) -> list[str]:
    """The same regressions on the labelled splits' attempts alone (as many as the guard learns from)."""
    if labelled is None:
        return []
    return [
        "",
        f"On the {labelled['attempts']} attempts of {' and '.join(labelled['splits'])} alone (the attempts "
        f"the guard's probe and tau learn from): AUC {labelled['auc']}, signed {labelled['auc_signed']}.",
    ]


def _operating_sentence(point: dict) -> str:
    """The operating point of the plan's scores against the closed loop's targets, as one sentence."""
    t = point["targets"]
    both = "one threshold meets both" if point["one_threshold_meets_both"] else "no threshold meets both"
    return (
        f"Against the closed loop's targets, a threshold on these scores vetoes at most "
        f"{point['most_prevented_within_false_aborts']:.0%} of the failures while aborting <= "
        f"{t['false_abort_rate']:.0%} of the successes, and vetoing >= {t['prevention']:.0%} aborts at least "
        f"{point['fewest_false_aborts_preventing']:.0%}: {both}."
    )
