import json

import numpy as np

from lerobot_contactguard.evaluation.ablations import SwapResult
from lerobot_contactguard.evaluation.cross_validation import BootstrapCI
from lerobot_contactguard.evaluation.held_out import MethodResult, NotRun
from lerobot_contactguard.evaluation.metrics import binary_metrics
from lerobot_contactguard.evaluation.report import CVRow, EvaluationResults, datasets_lines, write_outputs


def _result(name, scores, labels, tau=0.5):
    return MethodResult(name, binary_metrics(labels, scores, tau), scores, labels, scorer=None)


def test_outputs_hold_every_section(tmp_path):
    labels = np.array([0, 1] * 10)
    scores = np.linspace(0.05, 0.95, 20) * 0.5 + 0.5 * labels * 0.8
    guard = _result("ContactGuard", scores, labels)
    current = _result("Current latent", np.full(20, 0.5), labels)
    res = EvaluationResults(
        guard="ContactGuard",
        provenance={"guard": "g"},
        counts={"test": {"failures": 10, "successes": 10}},
        held_out=[guard, current, NotRun("World model + state", "no checkpoint given")],
        ablations={"shuffled": _result("ContactGuard (shuffled actions)", scores[::-1].copy(), labels)},
        swap={"ContactGuard": SwapResult("ContactGuard", 0.3, 0.1, 0.9, 10)},
        cv=[CVRow("ContactGuard", [0.9, 0.92]), CVRow("Current latent", [0.6, 0.64])],
        bootstrap={"ContactGuard": BootstrapCI(0.29, 0.2, 0.4, 0.95, 1000)},
    )
    return_paths = write_outputs(res, tmp_path)
    metrics = json.loads(return_paths["metrics"].read_text())
    assert metrics["ablation_aucs"] == {
        "Full": guard.metrics.auc,
        "Current": 0.5,
        "Shuffled": res.ablations["shuffled"].metrics.auc,
    }
    assert metrics["held_out"][2] == {
        "name": "World model + state",
        "status": "not run",
        "reason": "no checkpoint given",
    }
    assert metrics["bootstrap_vs_reference"]["ContactGuard"]["excludes_zero"] is True
    assert metrics["cross_validation"][0]["mean"] == 0.91
    report = return_paths["report"].read_text()
    assert "| ContactGuard | 0.910 +- 0.010 | +0.290 [+0.200, +0.400] (95%, excludes 0) |" in report
    assert f"| ContactGuard | 10/10 | 0.500 | {guard.metrics.tp}/{guard.metrics.fp}/" in report
    assert "| ContactGuard | +0.300 |" in report
    for key in ("roc", "p_fail_hist", "ablations"):
        assert return_paths[key].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_datasets_line_names_each_roots_episodes():
    """A split of several roots with one episode list per root (null: all of it) names each root's own."""
    provenance = {
        "datasets": {"train": ["a", "b"], "val": ["a"], "test": []},
        "episodes": {"train": [None, [0, 2]], "val": [5, 6], "test": None},
    }
    assert (
        datasets_lines(provenance)[0]
        == "Datasets (train: `a`, `b` (episodes [0, 2]); val: `a` (episodes [5, 6]))."
    )
