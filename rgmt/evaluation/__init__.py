"""Evaluation: the paper's tracking metrics, deterministic rollouts over a motion set, reports."""

from rgmt.evaluation.metrics import acceleration_error, mpjpe, mpkpe, velocity_error
from rgmt.evaluation.policies import LoadedPolicy, OnnxPolicy, ZeroResidualPolicy, load_checkpoint_policy
from rgmt.evaluation.rollout import METRICS, EvaluationConfig, EvaluationResult, Segment, evaluate, plan_segments
from rgmt.evaluation.subsets import assign_subsets
from rgmt.evaluation.peers import Peer, PeerUnderTest, evaluate_peer, resolve_peers  # noqa: E402  (after rollout: peers build on it)

__all__ = [
    "mpjpe", "mpkpe", "velocity_error", "acceleration_error",
    "evaluate", "EvaluationConfig", "EvaluationResult", "Segment", "plan_segments", "METRICS",
    "ZeroResidualPolicy", "OnnxPolicy", "LoadedPolicy", "load_checkpoint_policy", "assign_subsets",
    "Peer", "PeerUnderTest", "evaluate_peer", "resolve_peers",
]
