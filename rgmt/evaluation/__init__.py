"""Evaluation: the paper's tracking metrics and deterministic rollouts over a motion set."""

from rgmt.evaluation.metrics import acceleration_error, mpjpe, mpkpe, velocity_error
from rgmt.evaluation.rollout import METRICS, EvaluationResult, ZeroResidualPolicy, evaluate

__all__ = ["mpjpe", "mpkpe", "velocity_error", "acceleration_error", "evaluate", "EvaluationResult", "ZeroResidualPolicy", "METRICS"]
