"""Data-parallel PPO under torchrun: one process per device, each with its own envs, one learner state.

The pattern of rsl_rl / mjlab / Isaac Lab (DESIGN.md): rank 0's parameters are broadcast at start;
per minibatch the gradients are averaged by one flat all-reduce before clipping and the optimiser
step (torchrl's ``ClipPPOLoss`` is functional, so DDP around the actor/critic would not see its
calls); the measured KL is averaged so the adaptive learning rate moves alike on every rank; the
observation normalisers merge the statistics of the global batch. Every rank thus holds the same
parameters, optimiser state and learning rate after every step.

Every function here is a collective: every rank must call it, in the same order, on every path.
Without torchrun (no ``WORLD_SIZE`` in the environment, or 1) :class:`Dist` is a no-op and
nothing changes.
"""

from __future__ import annotations

import os
import signal
import threading
from datetime import timedelta

import torch
import torch.distributed as dist
from torch import nn


class Dist:
    """This process's rank in the job and the collectives the trainer needs (no-ops for one process)."""

    def __init__(self, rank: int = 0, world_size: int = 1, local_rank: int = 0, owns_group: bool = False, control=None):
        self.rank, self.world_size, self.local_rank = rank, world_size, local_rank
        self.owns_group = owns_group
        self.control = control  # gloo group for objects and flags (the default group itself when it is gloo)

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    # ------------------------------------------------------------------ tensors
    @torch.no_grad()
    def broadcast_modules(self, *modules: nn.Module) -> None:
        """Rank 0's parameters and buffers (normaliser statistics included) on every rank."""
        if not self.enabled:
            return
        for module in modules:
            for t in list(module.parameters()) + list(module.buffers()):
                dist.broadcast(t.data, src=0)

    @torch.no_grad()
    def average_gradients(self, params: list[torch.Tensor]) -> None:
        """One flat all-reduce (mean) of all gradients; a missing gradient counts as zeros on that rank."""
        if not self.enabled:
            return
        for p in params:
            if p.grad is None:
                p.grad = torch.zeros_like(p)
        flat = torch.cat([p.grad.reshape(-1) for p in params])
        dist.all_reduce(flat)
        flat /= self.world_size
        offset = 0
        for p in params:
            n = p.numel()
            p.grad.copy_(flat[offset : offset + n].view_as(p.grad))
            offset += n

    def mean(self, value, device: torch.device | str = "cpu"):
        """The mean over ranks of a per-rank scalar: a float, or a tensor (kept on its device, no host sync)."""
        if not self.enabled:
            return value
        if torch.is_tensor(value):
            t = value.detach().to(torch.float64).reshape(1).clone()
            dist.all_reduce(t)
            return (t / self.world_size).reshape(value.shape).to(value.dtype)
        t = torch.tensor([float(value)], dtype=torch.float64, device=device)
        dist.all_reduce(t)
        return float(t.item() / self.world_size)

    def sum_moments(self, n: torch.Tensor, mean: torch.Tensor, var: torch.Tensor):
        """(count, mean, population variance) of the union of every rank's samples (Chan et al.)."""
        if not self.enabled:
            return n, mean, var
        n = n.to(torch.float64).reshape(1)
        total = n.clone()
        dist.all_reduce(total)
        weighted = mean * n
        dist.all_reduce(weighted)
        g_mean = weighted / total.clamp_min(1)
        m2 = (var + (mean - g_mean).square()) * n
        dist.all_reduce(m2)
        return total.squeeze(0), g_mean, m2 / total.clamp_min(1)

    # ------------------------------------------------------------------ objects and flags
    def any(self, flag: bool) -> bool:
        """True on every rank when it is True on any rank (for stopping together)."""
        if not self.enabled:
            return bool(flag)
        t = torch.tensor([int(bool(flag))], dtype=torch.int64)
        dist.all_reduce(t, op=dist.ReduceOp.MAX, group=self.control)
        return bool(t.item())

    def all_gather(self, obj) -> list:
        """Every rank's ``obj``, in rank order, on every rank (picklable objects)."""
        if not self.enabled:
            return [obj]
        out = [None] * self.world_size
        dist.all_gather_object(out, obj, group=self.control)
        return out

    def broadcast(self, obj):
        """Rank 0's ``obj`` on every rank."""
        if not self.enabled:
            return obj
        box = [obj]
        dist.broadcast_object_list(box, src=0, group=self.control)
        return box[0]

    def mean_scalars(self, scalars: dict[str, float], sum_keys: tuple[str, ...] = ()) -> dict[str, float]:
        """Per-key mean over the ranks that logged the key (sum for ``sum_keys``, e.g. throughput)."""
        if not self.enabled:
            return scalars
        every = self.all_gather(scalars)
        keys = list(dict.fromkeys(k for s in every for k in s))
        out = {}
        for k in keys:
            vals = [float(s[k]) for s in every if k in s]
            out[k] = sum(vals) if k in sum_keys else sum(vals) / len(vals)
        return out

    def barrier(self) -> None:
        if self.enabled:
            dist.barrier(group=self.control)

    def close(self) -> None:
        if self.owns_group and dist.is_initialized():
            dist.destroy_process_group()
            self.owns_group = False


def setup(learner_device_type: str = "cpu", timeout_s: float = 600.0) -> Dist:
    """Join the torchrun job described by the environment (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_*).

    ``nccl`` for CUDA learners, ``gloo`` otherwise; object and flag collectives go through a gloo
    group either way. ``timeout_s`` bounds every collective, so a rank that hangs or dies ends the
    job with an error instead of a hang (torchrun also stops the other ranks when one exits with
    an error).
    """
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    if world_size <= 1 and not dist.is_initialized():
        return Dist()
    timeout = timedelta(seconds=timeout_s)
    owns = False
    if not dist.is_initialized():
        local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        # NCCL needs this rank's GPU; without one, gloo joins and resolve_placement names the problem
        cuda_ok = learner_device_type == "cuda" and torch.cuda.is_available() and local_rank < torch.cuda.device_count()
        backend = "nccl" if cuda_ok else "gloo"
        if backend == "nccl":
            torch.cuda.set_device(local_rank)
        dist.init_process_group(backend=backend, timeout=timeout)
        owns = True
    control = None if dist.get_backend() == "gloo" else dist.new_group(backend="gloo", timeout=timeout)
    return Dist(rank=dist.get_rank(), world_size=dist.get_world_size(),
                local_rank=int(os.environ.get("LOCAL_RANK", "0")), owns_group=owns, control=control)


class StopRequest:
    """SIGTERM (preemption, torchrun stopping the job) and Ctrl-C ask the run to stop at the end of
    the current iteration, where every rank agrees to stop (:meth:`Dist.any`) and a checkpoint is
    written. One process: a second Ctrl-C interrupts at once (KeyboardInterrupt, as before). Several
    ranks: repeats are ignored (a terminal's Ctrl-C reaches every rank, and torchrun adds a SIGTERM),
    since interrupting one rank mid-collective would deadlock the others; torchrun kills the workers
    30 s after its own SIGTERM.
    """

    def __init__(self, multi_rank: bool):
        self.multi_rank = multi_rank
        self.requested = False
        self.signal_name = ""
        self._previous: dict[int, object] = {}

    def __enter__(self) -> "StopRequest":
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGINT):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def _handle(self, signum, frame) -> None:
        if self.requested:
            if signum == signal.SIGINT and not self.multi_rank:
                raise KeyboardInterrupt
            return
        self.requested = True
        self.signal_name = signal.Signals(signum).name
