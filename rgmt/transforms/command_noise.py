"""Reference command noise: the paper's Table I jitter, scaled by a settable noise level.

Command layout (38 = 3 + 3 + 3 + 29, :mod:`rgmt.keys`): reference base linear velocity and
angular velocity in the reference body frame, reference gravity in the body frame, reference
joint positions. Table I ("noise specifications for command"), per step:

=============================  ===============================
base linear velocity jitter    U([-0.5, 0.5]^3), z: ±0.2
base angular velocity jitter   U([-0.52, 0.52]^3)
base gravity direction jitter  U([-0.05, 0.05]^3)
joint position jitter          U([-0.1, 0.1]) per joint
=============================  ===============================

"The noise level (%) is defined by uniformly scaling the ranges": ``level=2.0`` is 200 %, the
paper sweeps up to 15.0 (1500 %). The jitter is drawn independently per env, per step and per
window frame. Optional per-episode offsets (``offset_level``, same table) model a biased source
as a training-time randomisation: drawn at each env's reset, constant over its episode, added to
every frame. Gravity is jittered as a vector and not renormalised (the table perturbs
components).

The transform perturbs the *actor's* window (``command_window``) in place by default; the
critic's ``command`` stays the exact current frame. ``current_key`` additionally writes the
noisy current frame (window slot L) under a new key for an actor that reads one.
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
from rgmt.transforms.observation_noise import SeededNoise

__all__ = ["CommandNoise", "CommandNoiseConfig"]


@dataclass
class CommandNoiseConfig:
    """Half-widths of the paper's Table I, the jitter level and the per-episode offset level."""

    level: float = 1.0  # jitter scale, 1.0 = 100 % of the table
    offset_level: float = 0.0  # per-episode constant offset scale (same table), 0 = off
    lin_vel_xy: float = 0.5  # m/s
    lin_vel_z: float = 0.2  # m/s
    ang_vel: float = 0.52  # rad/s, all three axes
    gravity: float = 0.05  # unit-vector components
    joint_pos: float = 0.1  # rad
    num_joints: int = K.NUM_ACTIONS

    def scale(self) -> torch.Tensor:
        """Per-component half-width [9 + num_joints] (without the levels)."""
        v = [self.lin_vel_xy, self.lin_vel_xy, self.lin_vel_z] + [self.ang_vel] * 3 + [self.gravity] * 3
        return torch.tensor(v + [self.joint_pos] * self.num_joints, dtype=torch.float32)


class CommandNoise(RootOnlyOutputs, SeededNoise, Transform):
    """Add Table I jitter (and optional per-episode offsets) to a command window.

    ``out = in + level · scale · U(-1, 1) + offset_level · scale · c_episode``, with
    ``c_episode ~ U(-1, 1)`` per env and component, resampled on reset rows only. With both levels
    at 0 the output is the input, exactly.

    Args:
        level: jitter level (overrides ``config.level``); settable at any time, e.g.
            ``transform.level = 5.0`` between evaluation episodes of a sweep.
        config: :class:`CommandNoiseConfig` (ranges and levels).
        offset_level: per-episode offset level (overrides ``config.offset_level``); settable.
        in_key: the window ``[..., W, D]`` (or a single command ``[..., D]``) to perturb.
        out_key: where the noisy copy goes (default: ``in_key``, in place).
        current_key: if given, also write the noisy current frame (slot ``W // 2``) there.
        reset_key: the partial-reset mask key in the reset input (``"_reset"``).
        seed: noise seed (see :class:`~rgmt.transforms.observation_noise.SeededNoise`).
        root_only: store new keys only at the root of collected steps (see
            :mod:`rgmt.transforms.history`); an in-place ``in_key`` follows its producer.
    """

    def __init__(
        self,
        level: float | None = None,
        *,
        config: CommandNoiseConfig | None = None,
        offset_level: float | None = None,
        in_key: NestedKey = K.COMMAND_WINDOW,
        out_key: NestedKey | None = None,
        current_key: NestedKey | None = None,
        reset_key: NestedKey = "_reset",
        seed: int | None = None,
        root_only: bool = False,
    ):
        out_key = in_key if out_key is None else out_key
        out_keys = [out_key] if current_key is None else [out_key, current_key]
        super().__init__(in_keys=[in_key], out_keys=out_keys)
        self.config = config if config is not None else CommandNoiseConfig()
        self.level = float(self.config.level if level is None else level)
        self.offset_level = float(self.config.offset_level if offset_level is None else offset_level)
        self.register_buffer("scale", self.config.scale(), persistent=False)
        self.reset_key = reset_key
        self.current_key = current_key
        self.root_only = bool(root_only)
        self.__dict__["_offset"] = None  # c_episode [*batch, D] in [-1, 1]
        self._init_seed(seed)

    def _root_only_keys(self):
        return [k for k in self.out_keys if k not in self.in_keys]

    # ------------------------------------------------------------------ specs
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        src = observation_spec[self.in_keys[0]]
        if src.shape[-1] != self.scale.numel():
            raise ValueError(f"{self.in_keys[0]!r} has {src.shape[-1]} components, the noise table {self.scale.numel()}")
        if self.out_keys[0] != self.in_keys[0]:
            observation_spec[self.out_keys[0]] = Unbounded(shape=src.shape, dtype=src.dtype, device=src.device)
        if self.current_key is not None:
            batch = observation_spec.shape
            observation_spec[self.current_key] = Unbounded(
                shape=(*batch, src.shape[-1]), dtype=src.dtype, device=src.device
            )
        return observation_spec

    # ------------------------------------------------------------------ offsets
    @property
    def episode_offset(self) -> torch.Tensor | None:
        """The current per-episode offsets ``offset_level · scale · c`` [*batch, D], or None."""
        c = self.__dict__["_offset"]
        return None if c is None else c * self.scale.to(c.device) * self.offset_level

    def _resample_offsets(self, batch: torch.Size, like: torch.Tensor, rows: torch.Tensor | None) -> None:
        self.__dict__["_offset"] = self._redraw_rows(self.__dict__["_offset"], batch, self.scale.numel(), like, rows)

    # ------------------------------------------------------------------ data
    def noisy(self, command: torch.Tensor, batch_dims: int, rows: torch.Tensor | None = None) -> torch.Tensor:
        """``command`` [*batch, ..., D] with jitter and the per-episode offsets added; ``rows``:
        with keyed streams, the env rows ``command`` holds (None: every row)."""
        out = command
        scale = self.scale.to(device=command.device, dtype=command.dtype)
        if self.level != 0.0:
            out = self._add_uniform(out, scale * self.level, rows)
        c = self.__dict__["_offset"]
        if self.offset_level != 0.0 and c is not None:
            extra = command.ndim - batch_dims - 1
            off = (c.to(command.device) * (scale * self.offset_level)).reshape(
                *c.shape[:-1], *([1] * extra), c.shape[-1]
            )
            out = out + off
        return out

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        cmd = next_tensordict.get(self.in_keys[0], None)
        if cmd is None:
            if self.missing_tolerance:
                return next_tensordict
            raise KeyError(f"{type(self).__name__}: {self.in_keys[0]!r} not found in {next_tensordict}")
        c = self.__dict__["_offset"]
        if self.offset_level != 0.0 and (c is None or c.shape[:-1] != next_tensordict.batch_size):
            self._resample_offsets(next_tensordict.batch_size, cmd, None)  # first use or another batch
        out = self.noisy(cmd, next_tensordict.batch_dims)
        if out is cmd and self.out_keys[0] != self.in_keys[0]:
            out = cmd.clone()  # never alias the clean input under the noisy key
        next_tensordict.set(self.out_keys[0], out)
        if self.current_key is not None:
            current = out[..., out.shape[-2] // 2, :] if out.ndim > next_tensordict.batch_dims + 1 else out
            next_tensordict.set(self.current_key, current)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        cmd = tensordict_reset.get(self.in_keys[0], None)
        if cmd is not None and (self.offset_level != 0.0 or self.__dict__["_offset"] is not None):
            rows = tensordict.get(self.reset_key, None) if tensordict is not None else None
            self._resample_offsets(tensordict_reset.batch_size, cmd, rows)
        return self._call(tensordict_reset)

    forward = _call

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(level={self.level}, offset_level={self.offset_level}, "
            f"in_key={self.in_keys[0]!r}, out_keys={self.out_keys})"
        )
