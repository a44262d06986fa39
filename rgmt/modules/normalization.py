"""Running observation normalisation that lives inside the policy, so export carries it.

``RunningNorm`` keeps a running mean and variance as buffers (saved in the ``state_dict``, folded
into TorchScript / ONNX graphs as constants) and maps ``x → clip((x - mean) / sqrt(var + eps))``.

It is **never** updated by ``forward``: PPO re-evaluates the actor and critic on the same batch for
several epochs, and a forward-time update would count those samples again and shift the inputs
between the collector's log-probs and the loss's. Instead the trainer calls, once per collected batch,

    update_normalizers(actor, critic, tensordict=batch)

which walks the modules, and for every ``RunningNorm`` with ``update_keys`` reads those entries of the
batch (e.g. ``"actor_proprio"``; frames where ``mask_key`` is False are skipped) and merges their
statistics (Chan et al.'s parallel mean/variance update). Recommended order: collect → PPO epochs on
the batch → ``update_normalizers(..., tensordict=batch)``, so each batch is collected and optimised
under the same statistics and the new ones take effect from the next collection.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["RunningNorm", "update_normalizers"]


class RunningNorm(nn.Module):
    """Per-feature running mean/variance over inputs with trailing shape ``shape``.

    Args:
        shape: feature shape (e.g. ``93`` or ``(93,)``); inputs are ``[..., *shape]``.
        eps: added to the variance, so a constant feature maps to ~0 instead of blowing up.
        clip: normalised values are clamped to ``[-clip, clip]`` (``None``: no clamp).
        update_keys: tensordict keys ``update_normalizers`` reads samples from.
        mask_key: optional bool entry ``[..., T]`` selecting the valid frames of those samples.
        until: stop updating once this many samples have been merged (``None``: never stop).
    """

    def __init__(
        self,
        shape: int | Sequence[int],
        eps: float = 1e-4,
        clip: float | None = 10.0,
        update_keys: Sequence = (),
        mask_key=None,
        until: int | None = None,
    ):
        super().__init__()
        self.shape = torch.Size([shape] if isinstance(shape, int) else shape)
        self.eps, self.clip, self.until = eps, clip, until
        self.update_keys = tuple(update_keys)
        self.mask_key = mask_key
        self.register_buffer("mean", torch.zeros(self.shape))
        self.register_buffer("var", torch.ones(self.shape))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = (x - self.mean) * torch.rsqrt(self.var + self.eps)
        if self.clip is not None:
            y = y.clamp(-self.clip, self.clip)
        return y

    @torch.no_grad()
    def update(self, x: torch.Tensor, mask: torch.Tensor | None = None, reduce=None) -> None:
        """Merge the statistics of the samples in ``x [..., *shape]`` (rows with ``mask`` False skipped).

        ``reduce(count, mean, var) -> (count, mean, var)`` first combines this batch's statistics with
        other processes' (data-parallel training: ``rgmt.training.distributed.Dist.sum_moments``), so
        every process merges the same global batch; it is called even when this batch is empty."""
        if self.until is not None and self.count.item() >= self.until:
            return
        nd = len(self.shape)
        if tuple(x.shape[x.dim() - nd :]) != tuple(self.shape):
            raise ValueError(f"expected trailing shape {tuple(self.shape)}, got {tuple(x.shape)}")
        x = x.detach().to(torch.float64)
        if mask is not None:
            x = x[mask.to(torch.bool).expand(x.shape[: x.dim() - nd])]
        x = x.reshape((-1,) + tuple(self.shape))
        n = x.shape[0]
        if n == 0 and reduce is None:
            return
        b_mean = x.mean(0) if n else x.new_zeros(self.shape)
        b_var = x.var(0, unbiased=False) if n else x.new_zeros(self.shape)
        if reduce is not None:
            n_all, b_mean, b_var = reduce(torch.tensor(float(n), dtype=torch.float64, device=x.device), b_mean, b_var)
            n = float(n_all)
            if n == 0:
                return
        count = self.count.to(torch.float64)
        total = count + n
        mean = self.mean.to(torch.float64)
        delta = b_mean - mean
        new_mean = mean + delta * (n / total)
        m2 = self.var.to(torch.float64) * count + b_var * n + delta.square() * (count * n / total)
        self.mean.copy_(new_mean)
        self.var.copy_(m2 / total)
        self.count.fill_(total.item())

    @torch.no_grad()
    def update_from(self, tensordict, reduce=None) -> bool:
        """Update from the ``update_keys`` entries of ``tensordict`` that are present; True if any was."""
        mask = None
        if self.mask_key is not None and self.mask_key in tensordict.keys(include_nested=True):
            mask = tensordict.get(self.mask_key)
        updated = False
        for key in self.update_keys:
            if key in tensordict.keys(include_nested=True):
                value = tensordict.get(key)
                # A mask [..., T] applies to samples [..., T, *shape] only if its shape matches.
                use_mask = mask is not None and tuple(mask.shape) == tuple(value.shape[: value.dim() - len(self.shape)])
                self.update(value, mask if use_mask else None, reduce=reduce)
                updated = True
        return updated

    def extra_repr(self) -> str:
        return f"shape={tuple(self.shape)}, eps={self.eps}, clip={self.clip}, update_keys={self.update_keys}"


@torch.no_grad()
def update_normalizers(*modules: nn.Module, tensordict, reduce=None) -> int:
    """Update every ``RunningNorm`` (with ``update_keys``) found in ``modules`` from ``tensordict``.

    Returns how many normalisers were updated. Each normaliser is updated at most once per call,
    even if it is reachable from several of the given modules. ``reduce``: see ``RunningNorm.update``.
    """
    seen: set[int] = set()
    n = 0
    for module in modules:
        for sub in module.modules():
            if isinstance(sub, RunningNorm) and id(sub) not in seen and sub.update_keys:
                seen.add(id(sub))
                n += int(sub.update_from(tensordict, reduce=reduce))
    return n
