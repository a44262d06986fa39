"""Fixed sinusoidal positional encoding.

Both RGMT encoders add "a sinusoidal positional encoding ... to preserve temporal order" to their
token sequences (paper, Sec. "Policy Learning Framework", History / Command Encoder). Without it,
self-attention, cross-attention and max pooling are all permutation-invariant over time, so the
policy could not tell a past command frame from a future one.
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["sinusoidal_table", "SinusoidalPositionalEncoding"]


def sinusoidal_table(length: int, dim: int, base: float = 10000.0) -> torch.Tensor:
    """The Transformer table (Vaswani et al., 2017): PE[p, 2i] = sin(p / base^(2i/d)), PE[p, 2i+1] = cos(...)."""
    position = torch.arange(length, dtype=torch.float64).unsqueeze(1)
    inv_freq = torch.exp(-math.log(base) * torch.arange(0, dim, 2, dtype=torch.float64) / dim)
    table = torch.zeros(length, dim, dtype=torch.float64)
    table[:, 0::2] = torch.sin(position * inv_freq)
    table[:, 1::2] = torch.cos(position * inv_freq[: dim // 2])
    return table.float()


class SinusoidalPositionalEncoding(nn.Module):
    """Adds a fixed sinusoidal table to tokens ``[..., T, dim]`` (position 0 = first/oldest token).

    The table is a non-persistent buffer: it is a deterministic function of the sizes, so it does not
    need to be in the ``state_dict``, but it still moves with ``.to(device)`` and is exported as a constant.
    """

    def __init__(self, dim: int, max_len: int = 256, base: float = 10000.0):
        super().__init__()
        self.dim = dim
        self.register_buffer("table", sinusoidal_table(max_len, dim, base), persistent=False)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        length = tokens.shape[-2]
        if not torch.jit.is_tracing() and length > self.table.shape[0]:
            raise ValueError(f"sequence of length {length} exceeds max_len={self.table.shape[0]}")
        return tokens + self.table[:length].to(tokens.dtype)
