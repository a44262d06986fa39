"""Observation latency for the actor: ``actor_proprio`` as it was a few control steps ago.

On a robot the state estimate the policy reads is late by the sensor, bus and filtering delays.
:class:`ObservationDelay` keeps the last ``hi + 1`` actor observations of each env and hands the
policy the one ``d`` steps old, ``d`` drawn per env at each reset in ``[lo, hi]`` (one control
step is 20 ms at 50 Hz). Until ``d`` steps have passed in an episode the policy reads the reset
observation. Only the sensor readings are late: the last action (the policy's own output, the
tail of ``proprio``) stays current. It acts in place on the actor's noisy copy, after
:class:`~rgmt.transforms.ObservationNoise` and before the history, so the critic's ``proprio``
stays current and exact.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs.transforms import Transform

from rgmt import keys as K
from rgmt.envs.randomization import check_latency_share, draw_latency
from rgmt.transforms.observation_noise import SeededNoise

__all__ = ["ObservationDelay"]


class ObservationDelay(SeededNoise, Transform):
    """``key`` replaced by its value ``d`` control steps ago, ``d ~ U{lo..hi}`` per env and episode.

    Args:
        steps: ``(lo, hi)`` control steps (``0 <= lo <= hi``), or one int for a fixed delay.
        key: the observation delayed in place (default ``"actor_proprio"``).
        delayed: how many leading components are sensor readings, the part that is late (default:
            gravity, angular velocity, joint positions and velocities of :mod:`rgmt.keys`'s
            layout; the rest, the last action, stays current). None: all of it.
        reset_key: the partial-reset mask key in the reset input (``"_reset"``).
        seed: seed of the delay draws (see :class:`~rgmt.transforms.observation_noise.SeededNoise`).
    """

    def __init__(self, steps: int | tuple[int, int], *, key: NestedKey = K.ACTOR_PROPRIO,
                 delayed: int | None = 6 + 2 * K.NUM_ACTIONS, reset_key: NestedKey = "_reset", seed: int | None = None):
        lo, hi = (steps, steps) if isinstance(steps, int) else (int(steps[0]), int(steps[1]))
        if not 0 <= lo <= hi:
            raise ValueError(f"ObservationDelay needs 0 <= lo <= hi control steps, got {steps}")
        super().__init__(in_keys=[key], out_keys=[key])
        self.lo, self.hi = lo, hi
        self.delayed = delayed
        self.reset_key = reset_key
        self.__dict__["_ring"] = None  # [N, hi + 1, D], newest first
        self.__dict__["_delay"] = None  # [N] long
        self.share = 1.0  # share of resets that draw a delay; the rest get lo (latency curriculum)
        self._init_seed(seed)

    @property
    def delay(self) -> torch.Tensor | None:
        """The current per-env delays [N] (control steps), or None before the first reset."""
        return self.__dict__["_delay"]

    def set_latency_scale(self, share: float) -> None:
        """Share of the coming resets whose delay is drawn in ``[lo, hi]``; the rest get ``lo``
        (the latency curriculum calls it, as it does the env's action delay)."""
        self.share = check_latency_share(share)

    def _draw(self, n: int, like: torch.Tensor, rows: torch.Tensor | None = None) -> torch.Tensor:
        """Delays for ``n`` envs, or with keyed streams for the env indices ``rows`` (None: all)."""
        if self.lo == self.hi:
            return torch.full((n if rows is None else rows.numel(),), self.lo, dtype=torch.long, device=like.device)
        if self.streams is not None:
            return draw_latency(n, self.lo, self.hi, self.share, device=like.device, streams=self.streams,
                                rows=None if rows is None else rows.to(self.streams.device))
        return draw_latency(n, self.lo, self.hi, self.share, device=like.device, generator=self._generator(like.device))

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        obs = tensordict_reset.get(self.in_keys[0], None)
        if obs is None:
            return tensordict_reset
        n = obs.shape[0]
        ring, delay = self.__dict__["_ring"], self.__dict__["_delay"]
        rows = tensordict.get(self.reset_key, None) if tensordict is not None else None
        fresh = obs[:, None].expand(n, self.hi + 1, *obs.shape[1:])
        if ring is None or ring.shape[0] != n or rows is None:
            self.__dict__["_ring"] = fresh.clone()
            self.__dict__["_delay"] = self._draw(n, obs)
        else:
            rows = rows.reshape(n).to(obs.device)
            self.__dict__["_ring"] = torch.where(rows.view(n, *([1] * (ring.ndim - 1))), fresh, ring)
            if self.streams is not None:  # keyed: only the reset rows draw
                ids = rows.nonzero().squeeze(-1)
                delay = delay.clone()
                delay[ids] = self._draw(n, obs, ids)
                self.__dict__["_delay"] = delay
            else:
                self.__dict__["_delay"] = torch.where(rows, self._draw(n, obs), delay)
        return tensordict_reset  # at a reset the newest observation is the only one: nothing to delay

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        obs = next_tensordict.get(self.in_keys[0], None)
        ring = self.__dict__["_ring"]
        if obs is None or ring is None:
            return next_tensordict
        ring = torch.cat([obs[:, None], ring[:, :-1]], dim=1)
        self.__dict__["_ring"] = ring
        late = ring[torch.arange(obs.shape[0], device=obs.device), self.__dict__["_delay"]]
        if self.delayed is not None and self.delayed < obs.shape[-1]:
            late = torch.cat([late[..., : self.delayed], obs[..., self.delayed :]], dim=-1)  # the last action: now
        next_tensordict.set(self.in_keys[0], late)
        return next_tensordict

    def __repr__(self) -> str:
        return f"{type(self).__name__}(steps=({self.lo}, {self.hi}), key={self.in_keys[0]!r})"
