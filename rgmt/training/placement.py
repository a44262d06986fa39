"""Where each part of training runs: the simulator/env/transforms on one device, the learner on another.

``--device`` (``run.device``) places the learner: policy, critic, GAE and PPO. ``--env-device``
(``run.env_device``, "" = the learner's device) places the simulator, the env and its transforms.
The useful split is a CPU simulator (MuJoCo C) feeding a GPU learner::

    python recipes/train_full.py --device cuda --env-device cpu

Then the policy acting in the collector runs on the GPU: each control step copies the policy's
inputs to the GPU once and its outputs back once, through pinned host memory
(:class:`CrossDevicePolicy`), and each collected batch goes to the learner in one pinned copy.
Under torchrun, ``cuda`` means ``cuda:<LOCAL_RANK>``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase


@dataclass(frozen=True)
class Placement:
    learner: torch.device
    env: torch.device

    @property
    def split(self) -> bool:
        """True when the env and the learner sit on different devices (a copy each way per step)."""
        return self.learner != self.env


def _device(name: str, what: str, flag: str, local_rank: int, world_size: int) -> torch.device:
    try:
        dev = torch.device(name)
    except (RuntimeError, TypeError) as err:
        raise ValueError(f"{flag} {name!r}: not a torch device (cpu, cuda, cuda:1, ...)") from err
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"{flag} {name!r}: rgmt trains on cpu or cuda devices, not {dev.type}")
    if dev.type == "cpu":
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise RuntimeError(f"{flag} {name!r} was requested for the {what} but torch sees no CUDA device "
                           f"(torch {torch.__version__}); use {flag} cpu")
    if dev.index is not None and world_size > 1:
        raise ValueError(f"{flag} {name!r}: under torchrun every rank takes cuda:<LOCAL_RANK>; "
                         f"give {flag} cuda without an index")
    index = local_rank if dev.index is None else dev.index
    if index >= torch.cuda.device_count():
        raise RuntimeError(f"{flag} {name!r}: the {what} needs cuda:{index} but torch sees "
                           f"{torch.cuda.device_count()} CUDA device(s)"
                           + (" (more ranks per node than GPUs?)" if world_size > 1 else ""))
    return torch.device("cuda", index)


def resolve_placement(device: str, env_device: str = "", local_rank: int = 0, world_size: int = 1) -> Placement:
    """The learner and env devices of this rank, or a clear error for a combination that cannot run."""
    learner = _device(device, "learner", "--device", local_rank, world_size)
    env = learner if not env_device else _device(env_device, "simulator and env", "--env-device", local_rank, world_size)
    if env.type == "cuda" and learner.type == "cuda" and env != learner:
        raise ValueError(f"--env-device {env} and --device {learner}: the env and the learner must share one GPU "
                         "(or put the env on the cpu)")
    return Placement(learner=learner, env=env)


class CrossDevicePolicy(TensorDictModuleBase):
    """Runs ``policy`` on ``device`` for an env on another device.

    One copy in (only the policy's ``in_keys``, pinned before the host-to-device copy) and one copy
    out (only its ``out_keys``; a non-blocking device-to-host copy lands in pinned memory, one
    synchronisation for all of them). torchrl's Collector with ``policy_device`` would copy the
    whole carrier from pageable memory instead.
    """

    def __init__(self, policy: TensorDictModuleBase, device: torch.device | str):
        super().__init__()
        self.policy = policy
        self.device = torch.device(device)
        self.in_keys = list(policy.in_keys)
        self.out_keys = list(policy.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pin = self.device.type == "cuda" and tensordict.device is not None and tensordict.device.type == "cpu"
        inputs = tensordict.select(*self.in_keys, strict=False).to(self.device, non_blocking_pin=pin)
        outputs = self.policy(inputs).select(*self.out_keys, strict=False)
        return tensordict.update(outputs.to(tensordict.device))  # to(): one sync after all copies


def to_learner(batch: TensorDictBase, placement: Placement) -> TensorDictBase:
    """A collected batch on the learner's device (one pinned copy when the env is on the host)."""
    if not placement.split:
        return batch
    return batch.to(placement.learner, non_blocking_pin=placement.env.type == "cpu" and placement.learner.type == "cuda")
