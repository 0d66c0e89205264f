"""Offline evaluation of a guard: metrics, baselines, ablations, cross-validation, plots and the report.

A method is a feature builder (attempts -> X) plus a scorer with FailureProbe's interface; `evaluate_guard`
runs the guard and every baseline through the same fit-on-train / tau-on-validation / score-on-test
procedure, then the action ablations, the counterfactual swap and the paper's seeds x folds protocol.
"""

from lerobot_contactguard.evaluation.evaluate import EvaluationConfig, WorldModelVariant, evaluate_guard
from lerobot_contactguard.evaluation.held_out import Splits, ThresholdConfig
from lerobot_contactguard.evaluation.metrics import BinaryMetrics, binary_metrics
from lerobot_contactguard.evaluation.report import EvaluationResults, write_outputs

__all__ = [
    "BinaryMetrics",
    "EvaluationConfig",
    "EvaluationResults",
    "Splits",
    "ThresholdConfig",
    "WorldModelVariant",
    "binary_metrics",
    "evaluate_guard",
    "write_outputs",
]
