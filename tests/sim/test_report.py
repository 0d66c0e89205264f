"""The report written by contactguard-sim: counts agree with the attempts, pictures are real PNGs."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lerobot_contactguard.evaluation.closed_loop import OperatingTargets
from lerobot_contactguard.sim.constants import FAILURE_KINDS
from lerobot_contactguard.sim.generate import SPLITS
from lerobot_contactguard.sim.report import (
    labelled_predictability,
    plan_predictability,
    read_attempts,
    split_summary,
)


@pytest.mark.slow
def test_report_counts_and_pictures(benchmark_root: Path):
    report = json.loads((benchmark_root / "report" / "report.json").read_text())
    assert report["frames"] > 0 and report["frames_per_s"] > 0
    pictures = 0
    for split in SPLITS:
        rows = read_attempts(benchmark_root / split)
        entry = report["splits"][split]
        assert entry["attempts"] == len(rows)
        assert entry["failures"] == sum(r["label"] for r in rows)
        assert sum(entry["failure_kinds"].values()) == entry["failures"]
        assert set(entry["failure_kinds"]) == set(FAILURE_KINDS)
        has_both = {r["label"] for r in rows} == {0, 1}
        assert (entry["picture"] is not None) == has_both
        if has_both:
            pictures += 1
            with Image.open(benchmark_root / "report" / entry["picture"]) as image:
                assert image.format == "PNG" and image.width > 200 and image.height > image.width
            shown = entry["picture_episodes"]
            assert rows[shown["success_episode"]]["label"] == 0
            assert rows[shown["failure_episode"]]["label"] == 1
    assert pictures >= 1
    markdown = (benchmark_root / "report" / "report.md").read_text()
    assert "| probe_train |" in markdown and "closure_" in markdown
    plan = report["plan_predictability"]  # None where the tiny benchmark lacks either outcome
    assert plan is None or (
        "What the drawn perturbation decides" in markdown and f"reads AUC {plan['auc_signed']}" in markdown
    )
    labelled = report["plan_predictability_labelled"]  # None where the labelled splits lack an outcome
    assert labelled is None or f"On the {labelled['attempts']} attempts of" in markdown


def test_split_summary_counts():
    rows = [
        {"label": 0, "failure_kind": None, "perturbation_mode": "nominal", "closure_frame": 36},
        {"label": 1, "failure_kind": "slip", "perturbation_mode": "weak", "closure_frame": 35},
        {"label": 1, "failure_kind": "miss", "perturbation_mode": "timing", "closure_frame": 21},
    ]
    summary = split_summary(rows)
    assert summary["failures"] == 2 and summary["successes"] == 1
    assert summary["failure_kinds"] == {"miss": 1, "edge_pinch": 0, "pushed_away": 0, "slip": 1}
    assert summary["failure_rate"] == pytest.approx(0.667)
    assert summary["closure_frame"] == {"min": 21, "median": 35.0, "max": 36}
    with pytest.raises(FileNotFoundError, match="not a contactguard-sim dataset"):
        read_attempts(Path("/nonexistent"))


def _row(mode: str, label: int, lateral: float, noise: float) -> dict:
    perturbation = {"lateral_offset": lateral, "noise": noise, "grip": 0.0}
    return {"label": label, "perturbation_mode": mode, "perturbation": perturbation}


def test_plan_predictability_separates_decided_from_undecided_failures():
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(40):  # a lateral miss fails exactly when the offset is large, whatever its sign
        lateral = rng.uniform(0.0, 0.06) * rng.choice([-1, 1])
        rows.append(_row("lateral", int(abs(lateral) > 0.03), lateral, rng.uniform(0, 0.01)))
    for _ in range(40):  # shaking: the same drawn noise level, the outcome a coin flip
        rows.append(_row("shake", int(rng.random() < 0.5), rng.normal(0, 0.004), 0.08))
    plan = plan_predictability(rows)
    assert plan["features"] == ["grip", "lateral_offset", "noise"]
    assert plan["modes"]["lateral"]["attempts"] == 40 and plan["modes"]["lateral"]["auc"] > 0.95
    assert abs(plan["modes"]["shake"]["auc"] - 0.5) < 0.2
    assert plan["modes"]["shake"]["failure_rate"] == pytest.approx(
        np.mean([r["label"] for r in rows[40:]]), abs=1e-3
    )
    assert 0.6 < plan["auc"] < plan["modes"]["lateral"]["auc"]
    # the lateral miss fails to either side: its signed value reads nothing of it, the others' signs no matter
    assert plan["auc_signed"] < plan["auc"] - 0.2 and plan["auc_one_signed"]["lateral_offset"] < 0.6
    assert plan["auc_one_signed"]["noise"] == plan["auc_one_signed"]["grip"] == plan["auc"]
    assert plan_predictability(rows[:4]) is None  # fewer attempts of an outcome than folds


def test_the_labelled_splits_are_read_alone():
    """The guard's labelled splits' attempts, read without the world-model and test splits' ones."""
    rng = np.random.default_rng(2)

    def rows(n: int, decided: bool) -> list[dict]:
        out = []
        for _ in range(n):
            lateral = rng.uniform(0.0, 0.06) * rng.choice([-1, 1])
            label = int(abs(lateral) > 0.03) if decided else int(rng.random() < 0.5)
            out.append(_row("lateral", label, lateral, 0.0))
        return out

    rows_of = {"world_model": rows(60, False), "probe_train": rows(40, True), "probe_val": rows(20, True)}
    labelled = labelled_predictability({**rows_of, "probe_test": rows(20, False)})
    assert labelled["splits"] == ["probe_train", "probe_val"] and labelled["attempts"] == 60
    assert labelled["auc"] > 0.95 and labelled["auc_signed"] < 0.75  # the coin flips of the others left out
    assert plan_predictability([r for v in rows_of.values() for r in v])["auc"] < labelled["auc"] - 0.1
    assert labelled_predictability({"world_model": rows(60, True)}) is None  # no labelled split


def test_plan_operating_point_says_whether_a_threshold_meets_the_closed_loop_targets():
    """Failures the plan decides can be vetoed without aborting successes; coin-flip failures cannot."""
    rng = np.random.default_rng(1)
    decided = []
    for _ in range(60):
        lateral = rng.uniform(0.0, 0.06) * rng.choice([-1, 1])
        decided.append(_row("lateral", int(abs(lateral) > 0.03), lateral, rng.uniform(0, 0.01)))
    point = plan_predictability(decided)["operating_point"]
    assert point["targets"] == asdict(OperatingTargets())  # the closed loop's own defaults
    assert point["most_prevented_within_false_aborts"] > 0.9 and point["fewest_false_aborts_preventing"] < 0.1
    assert point["one_threshold_meets_both"]
    coins = [
        _row("shake", int(rng.random() < 0.5), rng.normal(0, 0.004), rng.uniform(0.04, 0.1))
        for _ in range(60)
    ]
    point = plan_predictability(coins)["operating_point"]
    assert point["most_prevented_within_false_aborts"] < 0.6 and point["fewest_false_aborts_preventing"] > 0.1
    assert not point["one_threshold_meets_both"]
