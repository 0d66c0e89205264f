"""The report written by contactguard-sim: counts agree with the attempts, pictures are real PNGs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from PIL import Image

from lerobot_contactguard.sim.constants import FAILURE_KINDS
from lerobot_contactguard.sim.generate import SPLITS
from lerobot_contactguard.sim.report import read_attempts, split_summary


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
