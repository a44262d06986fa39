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
from rgmt.envs.gym_env import G1TrackingGymEnv


def _register_gymnasium() -> None:
    """``gymnasium.make("rgmt/G1Tracking-v0", motions=..., config=...)``: the single-env gym interface."""
    try:
        import gymnasium
    except ImportError:  # pragma: no cover - gymnasium is a dependency
        return
    if "rgmt/G1Tracking-v0" not in gymnasium.registry:
        gymnasium.register(
            id="rgmt/G1Tracking-v0",
            entry_point="rgmt.envs.gym_env:G1TrackingGymEnv",
            max_episode_steps=None,  # the env truncates itself (episode time limit, end of clip)
            disable_env_checker=False,
        )


_register_gymnasium()

__all__ = [
    "G1TrackingEnv",
    "G1TrackingGymEnv",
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
