"""Simulator backends behind one interface (:class:`SimBackend`), selected by name.

``base`` holds the interface and the batched state; each backend is one module beside it.
"""

from __future__ import annotations

import mujoco
import torch

from rgmt.envs.sim.base import CLOCK_EPOCH, ModelRandomization, SimBackend, SimState
from rgmt.envs.sim.mujoco_batch import MujocoBatchBackend
from rgmt.envs.sim.mujoco_threads import MujocoCpuBackend

__all__ = ["SimBackend", "SimState", "ModelRandomization", "CLOCK_EPOCH", "MujocoBatchBackend", "MujocoCpuBackend",
           "make_sim_backend", "SIM_BACKENDS"]

# name -> "module:Class", imported on demand so optional backends cost nothing when unused
SIM_BACKENDS: dict[str, str] = {
    "mujoco": "rgmt.envs.sim.mujoco_batch:MujocoBatchBackend",  # all worlds in MuJoCo's C thread pool
    "mujoco_threads": "rgmt.envs.sim.mujoco_threads:MujocoCpuBackend",  # reference: mj_step per world from Python threads
    "warp": "rgmt.envs.sim.warp:MujocoWarpBackend",  # MuJoCo Warp: all worlds on one device (GPU, or Warp's CPU)
}


def make_sim_backend(
    name: str,
    model: mujoco.MjModel,
    num_envs: int,
    *,
    decimation: int,
    device: torch.device | str,
    num_threads: int | None = None,
    max_joint_velocity: float = 200.0,
    per_env_models: bool = False,
    options: dict | None = None,
) -> SimBackend:
    """The backend registered as ``name`` (``G1TrackingEnvConfig.sim``), built for ``num_envs`` worlds.

    ``options``: keyword arguments only that backend takes (e.g. ``G1TrackingEnvConfig.warp``)."""
    if name not in SIM_BACKENDS:
        raise ValueError(f"unknown simulator backend {name!r}; choose one of {sorted(SIM_BACKENDS)}")
    import importlib

    module, cls = SIM_BACKENDS[name].split(":")
    backend = getattr(importlib.import_module(module), cls)
    return backend(model, num_envs, decimation=decimation, device=device, num_threads=num_threads,
                   max_joint_velocity=max_joint_velocity, per_env_models=per_env_models, **(options or {}))
