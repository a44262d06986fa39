"""The batched MuJoCo G1 tracking env and its parts (simulator, rewards, terminations, resets)."""

from rgmt.envs.config import (
    DomainRandomizationConfig,
    FallRecoveryConfig,
    G1TrackingEnvConfig,
    ResetConfig,
    RewardConfig,
    TerminationConfig,
)
from rgmt.envs.sim import MujocoCpuBackend, SimBackend, SimState
from rgmt.envs.tracking_env import G1TrackingEnv

__all__ = [
    "G1TrackingEnv",
    "G1TrackingEnvConfig",
    "RewardConfig",
    "TerminationConfig",
    "ResetConfig",
    "FallRecoveryConfig",
    "DomainRandomizationConfig",
    "MujocoCpuBackend",
    "SimBackend",
    "SimState",
]
