"""PPO objective wiring for the asymmetric tracker, the adaptive KL schedule and curriculum hooks."""

from rgmt.objectives.curriculum import AssistForceCurriculum, CurriculumConfig, FallRecoveryCurriculum, linear_anneal, linear_ramp
from rgmt.objectives.ppo import AdaptiveKLSchedule, PPOConfig, TrackingPPOLoss, gaussian_kl, make_ppo_loss, measure_kl

__all__ = [
    "PPOConfig",
    "make_ppo_loss",
    "gaussian_kl",
    "measure_kl",
    "TrackingPPOLoss",
    "AdaptiveKLSchedule",
    "CurriculumConfig",
    "AssistForceCurriculum",
    "FallRecoveryCurriculum",
    "linear_ramp",
    "linear_anneal",
]
