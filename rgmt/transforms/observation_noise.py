"""Observation noise for the actor: ``proprio`` (clean, critic) → ``actor_proprio`` (noisy).

The paper says the actor receives noisy observations and the critic clean ones, without giving
the noise. The defaults are the field's, from BeyondMimic's tracking task (uniform, additive, per
component): base angular velocity ±0.2 rad/s, joint positions ±0.01 rad, joint velocities
±0.5 rad/s, previous action none; projected gravity ±0.05 as in the Isaac Lab / legged_gym
locomotion tasks (BeyondMimic's actor reads the anchor orientation instead, with ±0.05).

The transform writes a new key and never touches its input, so everything downstream of the
critic (``proprio``, ``command``, ``privileged``) stays noise-free by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from rgmt import keys as K
from rgmt.transforms.history import RootOnlyOutputs

__all__ = ["ObservationNoise", "ObservationNoiseConfig", "SeededNoise"]


@dataclass
class ObservationNoiseConfig:
    """Half-widths of the uniform noise on each part of ``proprio`` (layout of :mod:`rgmt.keys`).

    ``level`` scales every range (0 switches the noise off, 2.0 doubles it).
    """

    level: float = 1.0
    gravity: float = 0.05  # projected gravity (unit vector components)
    ang_vel: float = 0.2  # base angular velocity, rad/s
    joint_pos: float = 0.01  # q - q0, rad
    joint_vel: float = 0.5  # qdot, rad/s
    last_action: float = 0.0  # a_{t-1}: the policy's own output, known exactly
    num_joints: int = K.NUM_ACTIONS

    def scale(self) -> torch.Tensor:
        """Per-component half-width [3 + 3 + 3·num_joints] (without ``level``)."""
        nj = self.num_joints
        parts = [(self.gravity, 3), (self.ang_vel, 3), (self.joint_pos, nj), (self.joint_vel, nj), (self.last_action, nj)]
        return torch.cat([torch.full((n,), float(v)) for v, n in parts])


class SeededNoise:
    """Mixin: a reproducible ``torch.Generator`` per device for a noise transform.

    ``seed=None`` draws the seed from torch's global generator when the transform is built, so
    ``torch.manual_seed(s)`` before building makes a run reproducible. ``set_seed`` reseeds
    (TorchRL's ``TransformedEnv.set_seed`` only seeds the base env; :func:`rgmt.transforms.seed_transforms`
    seeds every noise transform of a stack).
    """

    def _init_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.randint(0, 2**62, ()).item())
        self.__dict__["_seed"] = int(seed)
        self.__dict__["_generators"] = {}

    @property
    def seed(self) -> int:
        return self.__dict__["_seed"]

    def set_seed(self, seed: int) -> int:
        """Restart the noise stream from ``seed``; returns the next free seed (``seed + 1``)."""
        self.__dict__["_seed"] = int(seed)
        self.__dict__["_generators"] = {}
        return int(seed) + 1

    def _generator(self, device: torch.device) -> torch.Generator:
        gens = self.__dict__["_generators"]
        g = gens.get(device)
        if g is None:
            g = torch.Generator(device=device)
            g.manual_seed(self.seed)
            gens[device] = g
        return g

    def _uniform(self, shape, like: torch.Tensor) -> torch.Tensor:
        """U(-1, 1) of ``shape`` with the dtype and device of ``like``."""
        u = torch.empty(shape, device=like.device, dtype=like.dtype)
        return u.uniform_(-1.0, 1.0, generator=self._generator(like.device))

    def _add_uniform(self, x: torch.Tensor, half_width: torch.Tensor) -> torch.Tensor:
        """``x + half_width · U(-1, 1)`` (``half_width`` broadcast over ``x``), in two passes."""
        u = self._uniform(x.shape, x)
        return torch.addcmul(x, u, half_width, out=u)


class ObservationNoise(RootOnlyOutputs, SeededNoise, Transform):
    """Uniform per-component noise on ``in_key`` written to ``out_key``, fresh every step and reset.

    ``out = in + level · scale · U(-1, 1)``, independently per env and per component.

    Args:
        config: noise ranges (:class:`ObservationNoiseConfig`; defaults as documented above).
        level: overrides ``config.level``; also settable later (``transform.level = 0.5``).
        in_key: clean observation (default ``"proprio"``), never modified.
        out_key: noisy copy for the actor (default ``"actor_proprio"``); must differ from ``in_key``.
        scale: per-component half-widths ``[D]`` for an env with another layout (overrides the
            config's ranges).
        seed: noise seed (see :class:`SeededNoise`).
        root_only: store ``out_key`` only at the root of collected steps (see
            :mod:`rgmt.transforms.history`).
    """

    def __init__(
        self,
        config: ObservationNoiseConfig | None = None,
        *,
        level: float | None = None,
        in_key: NestedKey = K.PROPRIO,
        out_key: NestedKey = K.ACTOR_PROPRIO,
        scale: torch.Tensor | None = None,
        seed: int | None = None,
        root_only: bool = False,
    ):
        if in_key == out_key:
            raise ValueError("ObservationNoise must write a new key: the critic reads the clean observation")
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.config = config if config is not None else ObservationNoiseConfig()
        self.level = float(self.config.level if level is None else level)
        scale = self.config.scale() if scale is None else torch.as_tensor(scale, dtype=torch.float32)
        self.register_buffer("scale", scale.flatten().clone(), persistent=False)
        self.root_only = bool(root_only)
        self._init_seed(seed)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        src = observation_spec[self.in_keys[0]]
        if src.shape[-1] != self.scale.numel():
            raise ValueError(
                f"{self.in_keys[0]!r} has {src.shape[-1]} components but the noise scale has {self.scale.numel()}"
            )
        observation_spec[self.out_keys[0]] = Unbounded(shape=src.shape, dtype=src.dtype, device=src.device)
        return observation_spec

    def noisy(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs`` plus this transform's noise (a copy of ``obs`` when ``level`` is 0)."""
        if self.level == 0.0:
            return obs.clone()
        return self._add_uniform(obs, self.scale.to(device=obs.device, dtype=obs.dtype) * self.level)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        obs = next_tensordict.get(self.in_keys[0], None)
        if obs is None:
            if self.missing_tolerance:
                return next_tensordict
            raise KeyError(f"{type(self).__name__}: {self.in_keys[0]!r} not found in {next_tensordict}")
        next_tensordict.set(self.out_keys[0], self.noisy(obs))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    forward = _call

    def __repr__(self) -> str:
        return f"{type(self).__name__}(level={self.level}, in_key={self.in_keys[0]!r}, out_key={self.out_keys[0]!r})"
