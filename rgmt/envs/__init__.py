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
from rgmt.envs.gym_vector_env import G1TrackingVectorEnv, TorchVectorEnv


def _register_gymnasium() -> None:
    """``gymnasium.make("rgmt/G1Tracking-v0", motions=..., config=...)``: the single-env gym interface;
    ``gymnasium.make_vec("rgmt/G1Tracking-v0", num_envs=N, ...)``: the batched ``VectorEnv``."""
    try:
        import gymnasium
    except ImportError:  # pragma: no cover - gymnasium is a dependency
        return
    if "rgmt/G1Tracking-v0" not in gymnasium.registry:
        gymnasium.register(
            id="rgmt/G1Tracking-v0",
            entry_point="rgmt.envs.gym_env:G1TrackingGymEnv",
            vector_entry_point="rgmt.envs.gym_vector_env:G1TrackingVectorEnv",  # make_vec: one batched simulator
            max_episode_steps=None,  # the env truncates itself (episode time limit, end of clip)
            disable_env_checker=False,
        )


_register_gymnasium()

__all__ = [
    "G1TrackingEnv",
    "G1TrackingGymEnv",
    "G1TrackingVectorEnv",
    "TorchVectorEnv",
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
