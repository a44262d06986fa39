"""History encoders: proprioceptive history o_{t-K..t} [..., K+1, 93] → dynamics embedding h_t [..., n_embd].

``CausalHistoryEncoder`` is the paper's encoder (Sec. "History Encoder"): a 2-layer MLP per frame to
n_embd = 128, plus a sinusoidal positional encoding, one pre-LN causal transformer block, a final
LayerNorm and an element-wise max over time. ``CNNHistoryEncoder`` is the "Ours CNN HistEnc"
ablation (Table (b)): temporal 1-D convolutions instead of the transformer, same pooling and output.
Both take the history oldest first, newest last (``rgmt.keys.PROPRIO_HISTORY``), accept any number
of leading batch dims, and expose their per-time-step outputs through ``tokens()``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from .attention import TransformerBlock, causal_mask
from .mlp import MLP, make_activation
from .positional import SinusoidalPositionalEncoding

__all__ = ["CausalHistoryEncoder", "CNNHistoryEncoder"]


def _fold(x: torch.Tensor) -> tuple[torch.Tensor, tuple[int, ...]]:
    """[*B, T, D] → [prod(B), T, D] plus the batch shape to unfold with."""
    batch = tuple(x.shape[:-2])
    return x.reshape((-1,) + tuple(x.shape[-2:])), batch


class CausalHistoryEncoder(nn.Module):
    """Per-frame MLP tokens + sinusoidal PE → ``layers`` pre-LN causal blocks → LN → max over time.

    Causality (token τ attends only to τ' ≤ τ) makes every token a summary of the history up to its
    own time step; the max pool then picks, per feature, the strongest such summary (paper eq. h_t[j]
    = max_τ H̄_τ[j]). Paper defaults: n_embd = 128, one block; heads and widths are not given in the
    paper, so ours are the usual GPT choices (4 heads of 32, MLP 4 × n_embd).
    """

    def __init__(
        self,
        obs_dim: int = 93,
        num_frames: int = 10,
        n_embd: int = 128,
        heads: int = 4,
        layers: int = 1,
        token_hidden: int = 128,
        mlp_hidden: int = 512,
        activation: str = "gelu",
    ):
        super().__init__()
        self.obs_dim, self.num_frames, self.out_dim = obs_dim, num_frames, n_embd
        self.embed = MLP(obs_dim, (token_hidden,), n_embd, activation)
        self.pos = SinusoidalPositionalEncoding(n_embd, max_len=max(num_frames, 1))
        self.blocks = nn.ModuleList(
            TransformerBlock(n_embd, heads, mlp_hidden, activation) for _ in range(layers)
        )
        self.ln_f = nn.LayerNorm(n_embd)
        self.register_buffer("causal", causal_mask(num_frames), persistent=False)

    def tokens(self, history: torch.Tensor) -> torch.Tensor:
        """Per-time-step features H̄ ``[..., T, n_embd]`` (before the max pool)."""
        x, batch = _fold(history)
        length = x.shape[-2]
        allowed = self.causal[:length, :length]  # a longer history fails in the positional encoding
        h = self.pos(self.embed(x))
        for block in self.blocks:
            h, _ = block(h, allowed=allowed)
        h = self.ln_f(h)
        return h.reshape(batch + tuple(h.shape[-2:]))

    def forward(self, history: torch.Tensor) -> torch.Tensor:
        return self.tokens(history).amax(dim=-2)


class CNNHistoryEncoder(nn.Module):
    """Temporal 1-D convolutions over the history, a per-step projection to n_embd, max over time.

    The convolutions are 'same'-padded and not causal: they are the ablation's stand-in for the
    transformer, with a fixed local receptive field instead of content-based attention.
    """

    def __init__(
        self,
        obs_dim: int = 93,
        num_frames: int = 10,
        n_embd: int = 128,
        channels: Sequence[int] = (64, 128),
        kernel_size: int = 3,
        activation: str = "gelu",
    ):
        super().__init__()
        if kernel_size % 2 != 1:
            raise ValueError("kernel_size must be odd (same padding)")
        self.obs_dim, self.num_frames, self.out_dim = obs_dim, num_frames, n_embd
        layers: list[nn.Module] = []
        c_in = obs_dim
        for c_out in channels:
            layers += [nn.Conv1d(c_in, c_out, kernel_size, padding=kernel_size // 2), make_activation(activation)]
            c_in = c_out
        self.convs = nn.Sequential(*layers)
        self.proj = nn.Linear(c_in, n_embd)
        self.ln_f = nn.LayerNorm(n_embd)

    def tokens(self, history: torch.Tensor) -> torch.Tensor:
        x, batch = _fold(history)
        h = self.convs(x.transpose(-1, -2)).transpose(-1, -2)  # [B, T, C]
        h = self.ln_f(self.proj(h))
        return h.reshape(batch + tuple(h.shape[-2:]))

    def forward(self, history: torch.Tensor) -> torch.Tensor:
        return self.tokens(history).amax(dim=-2)
