"""Observation noise for the actor: ``proprio`` (clean, critic) → ``actor_proprio`` (noisy).

The paper says the actor receives noisy observations and the critic clean ones, without giving
the noise. The defaults are the field's, from BeyondMimic's tracking task (uniform, additive, per
component): base angular velocity ±0.2 rad/s, joint positions ±0.01 rad, joint velocities
±0.5 rad/s, previous action none; projected gravity ±0.05 as in the Isaac Lab / legged_gym
locomotion tasks (BeyondMimic's actor reads the anchor orientation instead, with ±0.05).

The transform writes a new key and never touches its input, so everything downstream of the
critic (``proprio``, ``command``, ``privileged``) stays noise-free by construction.

Beside the fresh noise it can add per-episode **sensor offsets** (``offset_level``, off by
default): a gyro bias, a tilt of the IMU's gravity estimate and joint-encoder offsets, drawn per
env at each reset and constant through the episode, as a badly calibrated robot's sensors would
be. The joint offsets' ±0.02 rad is the robustness suite's deploy value; the gyro's ±0.05 rad/s
and the gravity components' ±0.035 (about 2° of tilt) are rgmt's choices.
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
    # per-episode sensor offsets (see the module docstring); offset_level scales them, 0 = none
    offset_level: float = 0.0
    offset_gravity: float = 0.035  # projected gravity components: about 2 deg of IMU tilt
    offset_ang_vel: float = 0.05  # gyro bias, rad/s
    offset_joint_pos: float = 0.02  # joint encoder offset, rad

    def _parts(self, gravity, ang_vel, joint_pos, joint_vel, last_action) -> torch.Tensor:
        nj = self.num_joints
        parts = [(gravity, 3), (ang_vel, 3), (joint_pos, nj), (joint_vel, nj), (last_action, nj)]
        return torch.cat([torch.full((n,), float(v)) for v, n in parts])

    def scale(self) -> torch.Tensor:
        """Per-component half-width [3 + 3 + 3·num_joints] (without ``level``)."""
        return self._parts(self.gravity, self.ang_vel, self.joint_pos, self.joint_vel, self.last_action)

    def offset_scale(self) -> torch.Tensor:
        """Per-component half-width of the episode offsets (without ``offset_level``): joint
        velocities and the last action have none."""
        return self._parts(self.offset_gravity, self.offset_ang_vel, self.offset_joint_pos, 0.0, 0.0)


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

    def set_streams(self, streams) -> None:
        """Draw from per-row keyed streams (:class:`rgmt.envs.streams.KeyedStreams`, one row per env)
        instead of the generator: what an evaluation does, so that a segment's noise is its own
        whatever else shares its batch. ``None``: back to the generator."""
        self.__dict__["_streams"] = streams

    @property
    def streams(self):
        return self.__dict__.get("_streams")

    def _uniform(self, shape, like: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """U(-1, 1) of ``shape`` with the dtype and device of ``like``; with keyed streams the
        first dimension is the env rows (``rows``: their indices, None: every row)."""
        streams = self.streams
        if streams is not None:
            shape = tuple(shape)
            if rows is None and shape[0] != streams.num_rows:
                raise ValueError(f"{type(self).__name__}: keyed streams for {streams.num_rows} envs, a draw for {shape[0]}")
            return (streams.uniform(shape[1:], rows, dtype=like.dtype) * 2 - 1).to(like.device)
        u = torch.empty(shape, device=like.device, dtype=like.dtype)
        return u.uniform_(-1.0, 1.0, generator=self._generator(like.device))

    def _add_uniform(self, x: torch.Tensor, half_width: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """``x + half_width · U(-1, 1)`` (``half_width`` broadcast over ``x``), in two passes;
        ``rows``: with keyed streams, the env rows ``x`` holds (None: all)."""
        u = self._uniform(x.shape, x, rows)
        return torch.addcmul(x, u, half_width, out=u)

    def _redraw_rows(self, current: torch.Tensor | None, batch: torch.Size, width: int, like: torch.Tensor,
                     rows: torch.Tensor | None) -> torch.Tensor:
        """Per-episode U(-1, 1) draws [*batch, width]: fresh on the reset ``rows`` (a [*batch(, 1)]
        mask; None: all), the others kept; all fresh when there are none yet for this batch."""
        if current is None or current.shape != (*batch, width):
            rows = None  # first use, or another batch layout: draw every row
        elif current.device != like.device:
            current = current.to(like.device)
        if self.streams is not None and rows is not None:  # keyed: only the reset rows draw
            ids = rows.reshape(-1).nonzero().squeeze(-1)
            out = current.clone()
            out[ids] = self._uniform((ids.numel(), width), like, ids.to(self.streams.device))
            return out
        fresh = self._uniform((*batch, width), like)
        return fresh if rows is None else torch.where(rows.reshape(*batch, 1), fresh, current)


class ObservationNoise(RootOnlyOutputs, SeededNoise, Transform):
    """Uniform per-component noise on ``in_key`` written to ``out_key``, fresh every step and reset.

    ``out = in + level · scale · U(-1, 1)``, independently per env and per component.

    Args:
        config: noise ranges (:class:`ObservationNoiseConfig`; defaults as documented above).
        level: overrides ``config.level``; also settable later (``transform.level = 0.5``).
        in_key: clean observation (default ``"proprio"``), never modified.
        out_key: noisy copy for the actor (default ``"actor_proprio"``); must differ from ``in_key``.
        scale: per-component half-widths ``[D]`` for an env with another layout (overrides the
            config's ranges; then there are no episode offsets).
        offset_level: overrides ``config.offset_level`` (the per-episode sensor offsets); settable.
        reset_key: the partial-reset mask key in the reset input (``"_reset"``).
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
        offset_level: float | None = None,
        reset_key: NestedKey = "_reset",
        seed: int | None = None,
        root_only: bool = False,
    ):
        if in_key == out_key:
            raise ValueError("ObservationNoise must write a new key: the critic reads the clean observation")
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.config = config if config is not None else ObservationNoiseConfig()
        self.level = float(self.config.level if level is None else level)
        own_layout = scale is None
        scale = self.config.scale() if own_layout else torch.as_tensor(scale, dtype=torch.float32)
        self.register_buffer("scale", scale.flatten().clone(), persistent=False)
        offset = self.config.offset_scale() if own_layout else torch.zeros(self.scale.numel())
        self.register_buffer("offset_scale", offset, persistent=False)
        self.offset_level = float(self.config.offset_level if offset_level is None else offset_level) if own_layout else 0.0
        self.reset_key = reset_key
        self.__dict__["_offset"] = None  # the episode draws [*batch, D] in [-1, 1]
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

    @property
    def episode_offset(self) -> torch.Tensor | None:
        """The current per-episode sensor offsets ``offset_level · offset_scale · c`` [*batch, D], or None."""
        c = self.__dict__["_offset"]
        return None if c is None else c * self.offset_scale.to(c.device) * self.offset_level

    def noisy(self, obs: torch.Tensor) -> torch.Tensor:
        """``obs`` plus this transform's noise and episode offsets (a copy of ``obs`` when both are off)."""
        out = obs.clone() if self.level == 0.0 else self._add_uniform(obs, self.scale.to(device=obs.device, dtype=obs.dtype) * self.level)
        c = self.__dict__["_offset"]
        if self.offset_level != 0.0 and c is not None:
            out = out + c.to(obs.device) * (self.offset_scale.to(device=obs.device, dtype=obs.dtype) * self.offset_level)
        return out

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        obs = next_tensordict.get(self.in_keys[0], None)
        if obs is None:
            if self.missing_tolerance:
                return next_tensordict
            raise KeyError(f"{type(self).__name__}: {self.in_keys[0]!r} not found in {next_tensordict}")
        c = self.__dict__["_offset"]
        if self.offset_level != 0.0 and (c is None or c.shape[:-1] != next_tensordict.batch_size):
            self._draw_offsets(next_tensordict.batch_size, obs, None)  # first use, or another batch
        next_tensordict.set(self.out_keys[0], self.noisy(obs))
        return next_tensordict

    def _draw_offsets(self, batch: torch.Size, like: torch.Tensor, rows: torch.Tensor | None) -> None:
        self.__dict__["_offset"] = self._redraw_rows(self.__dict__["_offset"], batch, self.scale.numel(), like, rows)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        obs = tensordict_reset.get(self.in_keys[0], None)
        if obs is not None and self.offset_level != 0.0:  # new episodes, new offsets (others keep theirs)
            rows = tensordict.get(self.reset_key, None) if tensordict is not None else None
            self._draw_offsets(tensordict_reset.batch_size, obs, rows)
        return self._call(tensordict_reset)

    forward = _call

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(level={self.level}, offset_level={self.offset_level}, "
                f"in_key={self.in_keys[0]!r}, out_key={self.out_keys[0]!r})")
