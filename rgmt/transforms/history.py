"""Proprioceptive history: the last K+1 actor observations as one ``[..., K+1, D]`` entry.

Design (memory)
---------------
:class:`~torchrl.envs.transforms.CatFrames` keeps a ring buffer inside the transform and writes
the stacked frames into ``("next", out_key)``; ``step_mdp`` promotes that entry to the root of the
following step, so a collected rollout stores every history **twice**. For the paper's 10 × 93
float32 history that is 7,440 bytes per environment step, more than everything else the env writes.
:class:`ProprioHistory` is built differently:

* **No internal buffer.** The history at ``t+1`` is ``cat(h_t[1:], o_{t+1})``, from the history at
  the root of the step's input and the newest observation in ``"next"``. The transform holds no
  state, so partial resets, ``env.to(device)`` and cloning need no bookkeeping; a root without a
  history (a hand-made tensordict) starts a fresh one.
* **Root only in collected data** (``root_only=True``, the trainer's ``TransformsConfig``; off by
  default). After ``step_mdp`` has carried ``("next", out_key)`` to the root, the transform drops
  it from what collectors and ``env.rollout`` store (TorchRL's ``_post_step_mdp_hooks``) and from
  the layout a ``Collector`` preallocates (:meth:`transform_fake_tensordict`), so each history is
  stored once. The policy reads the root; PPO/GAE read ``"next"`` only for the critic's clean
  inputs. A plain ``env.step(td)`` still returns the history in ``"next"``. Keep
  ``root_only=False`` for TorchRL's usual layout (e.g. a critic that reads the history).
* **TorchRL's checks and workers.** ``torchrl.envs.utils.check_env_specs`` wants every observation
  key in ``"next"``: run it inside :func:`torchrl_layout`. The hook does not run inside
  ``SerialEnv``/``ParallelEnv`` workers, so a root-only transform refuses to be built into one;
  with ``root_only=False`` the transforms work inside workers. ``env.rollout(...,
  break_when_any_done=False)`` runs its last step with a plain ``env.step``, so that step keeps
  its ``"next"`` outputs (the rollout comes back as a lazy stack); collectors store all alike.

Padding
-------
After a reset (full or partial, via ``"_reset"``) the history of the reset rows is refilled:
``padding="same"`` (default) repeats the reset observation K+1 times (as ``CatFrames``'s
``"same"``), ``padding="zeros"`` puts zeros in the K older slots. Only reset rows change.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Sequence

import torch
from torch import nn
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform

from rgmt import keys as K

__all__ = ["ProprioHistory", "RootOnlyOutputs", "torchrl_layout"]


class RootOnlyOutputs:
    """Mixin: keep a transform's outputs out of the ``"next"`` half of *collected* rollouts.

    The keys returned by :meth:`_root_only_keys` (default: ``out_keys``) are popped from the
    post-step ``("next", ...)`` sub-tensordict after ``step_mdp`` has promoted them to the root
    of the next step, and from :meth:`transform_fake_tensordict`'s layout. Enabled by the
    ``root_only`` attribute. Suitable for actor-only inputs: nothing downstream reads them at
    ``"next"``.
    """

    root_only: bool = False

    def _root_only_keys(self) -> Sequence[NestedKey]:
        return self.out_keys

    def _drop_next(self, tensordict: TensorDictBase) -> None:
        nxt = tensordict.get("next", None)
        if nxt is None:
            return
        for key in self._root_only_keys():
            nxt.pop(key, None)

    def _post_step_mdp_hooks(self, tensordict: TensorDictBase, tensordict_: TensorDictBase):
        if self.root_only:
            self._drop_next(tensordict)
        return tensordict, tensordict_

    def transform_fake_tensordict(self, fake_tensordict: TensorDictBase) -> TensorDictBase:
        if self.root_only:
            self._drop_next(fake_tensordict)
        return fake_tensordict

    def _check_batched_worker_compat(self) -> None:
        if self.root_only:
            raise RuntimeError(
                f"{type(self).__name__}(root_only=True) cannot live inside a SerialEnv/ParallelEnv worker: the "
                "batched env does not run the worker's post-step hook. Put it outside the batched env."
            )


@contextmanager
def torchrl_layout(module: nn.Module):
    """Within the block, every root-only transform in ``module`` (an env, a ``Compose``, a
    transform) also stores its outputs in ``"next"``: TorchRL's usual layout, as
    ``check_env_specs`` expects.

    >>> with torchrl_layout(env):
    ...     check_env_specs(env)
    """
    found = [m for m in module.modules() if isinstance(m, RootOnlyOutputs)]
    saved = [m.root_only for m in found]
    try:
        for m in found:
            m.root_only = False
        yield module
    finally:
        for m, flag in zip(found, saved):
            m.root_only = flag


class ProprioHistory(RootOnlyOutputs, Transform):
    """Stack the last ``length`` (= K+1) observations of ``in_key`` into ``out_key`` [..., K+1, D].

    Oldest first, newest last (``out[..., -1, :]`` is the current observation). See the module
    docstring for the memory design and the padding after resets.

    Args:
        length: frames kept, K+1 (the paper: 10).
        in_key: observation to stack, ``[..., D]`` (default ``"actor_proprio"``, the noisy one).
        out_key: where the history goes (default ``"proprio_history"``).
        padding: ``"same"`` (repeat the reset observation) or ``"zeros"``.
        root_only: store the history only at the root of collected steps (see module docstring).

    Examples:
        >>> env = TransformedEnv(base_env, Compose(ObservationNoise(), ProprioHistory(10)))
        >>> env.reset()["proprio_history"].shape
        torch.Size([N, 10, 93])
    """

    PADDINGS = ("same", "zeros")

    def __init__(
        self,
        length: int = 10,
        in_key: NestedKey = K.ACTOR_PROPRIO,
        out_key: NestedKey = K.PROPRIO_HISTORY,
        *,
        padding: str = "same",
        root_only: bool = False,
    ):
        if int(length) < 1:
            raise ValueError(f"length must be >= 1, got {length}")
        if padding not in self.PADDINGS:
            raise ValueError(f"padding must be one of {self.PADDINGS}, got {padding!r}")
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.length = int(length)
        self.padding = padding
        self.root_only = bool(root_only)

    # ------------------------------------------------------------------ specs
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        src = observation_spec[self.in_keys[0]]
        shape = (*src.shape[:-1], self.length, src.shape[-1])
        if isinstance(src, Bounded) and self.padding == "same":
            low = src.space.low.unsqueeze(-2).expand(shape).clone()
            high = src.space.high.unsqueeze(-2).expand(shape).clone()
            spec: TensorSpec = Bounded(low, high, shape=shape, dtype=src.dtype, device=src.device)
        else:
            spec = Unbounded(shape=shape, dtype=src.dtype, device=src.device)
        observation_spec[self.out_keys[0]] = spec
        return observation_spec

    # ------------------------------------------------------------------ data
    def fresh(self, obs: torch.Tensor) -> torch.Tensor:
        """The history right after a reset whose observation is ``obs`` [..., D]."""
        shape = (*obs.shape[:-1], self.length, obs.shape[-1])
        if self.padding == "same":
            return obs.unsqueeze(-2).expand(shape).clone()
        hist = obs.new_zeros(shape)
        hist[..., -1, :] = obs
        return hist

    def push(self, history: torch.Tensor | None, obs: torch.Tensor) -> torch.Tensor:
        """Drop the oldest frame of ``history`` and append ``obs`` (fresh when there is none)."""
        if history is None or history.shape[:-2] != obs.shape[:-1] or history.shape[-2:] != (self.length, obs.shape[-1]):
            return self.fresh(obs)
        return torch.cat([history[..., 1:, :], obs.unsqueeze(-2).to(history.dtype)], dim=-2)

    def _get_obs(self, tensordict: TensorDictBase) -> torch.Tensor | None:
        obs = tensordict.get(self.in_keys[0], None)
        if obs is None and not self.missing_tolerance:
            raise KeyError(f"{type(self).__name__}: {self.in_keys[0]!r} not found in {tensordict}")
        return obs

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        obs = self._get_obs(tensordict_reset)
        if obs is not None:
            tensordict_reset.set(self.out_keys[0], self.fresh(obs))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        obs = self._get_obs(next_tensordict)
        if obs is not None:
            next_tensordict.set(self.out_keys[0], self.push(tensordict.get(self.out_keys[0], None), obs))
        return next_tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        # Without the previous step at hand, the best we can do is a fresh history.
        obs = self._get_obs(next_tensordict)
        if obs is not None:
            next_tensordict.set(self.out_keys[0], self.fresh(obs))
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Offline use on a trajectory ``[..., T]`` (time last, ``("next", "done")`` present or
        not): rebuild every step's history from the stacked observations, restarting at episode
        boundaries (``("next", "done")`` of the previous step)."""
        obs = tensordict.get(self.in_keys[0])
        T = tensordict.shape[-1]
        done = tensordict.get(("next", "done"), None)
        hist = None
        out = []
        for t in range(T):
            o = obs[..., t, :]
            if hist is None:
                hist = self.fresh(o)
            else:
                new = self.push(hist, o)
                if done is not None:
                    d = done[..., t - 1, :].reshape(*o.shape[:-1], 1, 1)
                    new = torch.where(d, self.fresh(o), new)
                hist = new
            out.append(hist)
        tensordict.set(self.out_keys[0], torch.stack(out, dim=-3))
        return tensordict

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(length={self.length}, in_key={self.in_keys[0]!r}, "
            f"out_key={self.out_keys[0]!r}, padding={self.padding!r}, root_only={self.root_only})"
        )
