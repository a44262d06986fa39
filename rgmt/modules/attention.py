"""Multi-head attention and the pre-LN transformer block used by both RGMT encoders.

Written out with explicit matmuls (rather than ``nn.MultiheadAttention``) for three reasons: the
attention weights are always available for introspection, boolean masks are applied the same way
for causal and padding masks, and the graph exports cleanly to TorchScript / ONNX (no fused
fast-path kernels).
"""

from __future__ import annotations

import torch
from torch import nn

from .mlp import make_activation

__all__ = ["MultiHeadAttention", "FeedForward", "TransformerBlock", "causal_mask"]


def causal_mask(length: int, device: torch.device | None = None) -> torch.Tensor:
    """``[T, T]`` bool, True where query τ may attend key σ, i.e. σ ≤ τ (paper: "the token at time τ
    can attend only to tokens from times ≤ τ")."""
    return torch.ones(length, length, dtype=torch.bool, device=device).tril()


class MultiHeadAttention(nn.Module):
    """Scaled dot-product attention in ``heads`` learned subspaces (Vaswani et al., 2017).

    ``forward(query [B, Tq, dim], context [B, Tk, context_dim], allowed [Tq, Tk] or [B, Tq, Tk],
    key_mask [B, Tk])`` → ``(out [B, Tq, dim], weights [B, heads, Tq, Tk])``. Masks are boolean with
    True = attend. Disallowed scores are set to the dtype's lowest finite value (not -inf), so a row
    whose keys are all masked gives finite output instead of NaN; any masked key gets exactly zero
    weight as long as one key in the row is allowed.
    """

    def __init__(self, dim: int, heads: int, context_dim: int | None = None, bias: bool = True):
        super().__init__()
        if dim % heads:
            raise ValueError(f"dim={dim} is not divisible by heads={heads}")
        context_dim = dim if context_dim is None else context_dim
        self.dim, self.heads, self.head_dim = dim, heads, dim // heads
        self.q_proj = nn.Linear(dim, dim, bias=bias)
        self.k_proj = nn.Linear(context_dim, dim, bias=bias)
        self.v_proj = nn.Linear(context_dim, dim, bias=bias)
        self.out_proj = nn.Linear(dim, dim, bias=bias)

    def _split(self, x: torch.Tensor) -> torch.Tensor:  # [B, T, dim] -> [B, heads, T, head_dim]
        return x.unflatten(-1, (self.heads, self.head_dim)).transpose(1, 2)

    def forward(
        self,
        query: torch.Tensor,
        context: torch.Tensor,
        allowed: torch.Tensor | None = None,
        key_mask: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        q = self._split(self.q_proj(query))
        k = self._split(self.k_proj(context))
        v = self._split(self.v_proj(context))
        scores = (q @ k.transpose(-2, -1)) * (self.head_dim**-0.5)  # [B, h, Tq, Tk]
        keep: torch.Tensor | None = None
        if allowed is not None:
            keep = allowed if allowed.dim() == 2 else allowed.unsqueeze(1)
        if key_mask is not None:
            km = key_mask[:, None, None, :]
            keep = km if keep is None else keep & km
        if keep is not None:
            scores = scores.masked_fill(~keep, torch.finfo(scores.dtype).min)
        weights = scores.softmax(dim=-1)
        out = (weights @ v).transpose(1, 2).flatten(-2)  # [B, Tq, dim]
        return self.out_proj(out), weights


class FeedForward(nn.Sequential):
    """The transformer's position-wise MLP: Linear → activation → Linear."""

    def __init__(self, dim: int, hidden: int, activation: str = "gelu"):
        super().__init__(nn.Linear(dim, hidden), make_activation(activation), nn.Linear(hidden, dim))


class TransformerBlock(nn.Module):
    """Pre-LN self-attention block (paper eq. for H^(1), H^(2)):
    H1 = H0 + MHA(LN(H0)); H2 = H1 + MLP(LN(H1))."""

    def __init__(self, dim: int, heads: int, mlp_hidden: int, activation: str = "gelu"):
        super().__init__()
        self.ln_attn = nn.LayerNorm(dim)
        self.attn = MultiHeadAttention(dim, heads)
        self.ln_mlp = nn.LayerNorm(dim)
        self.mlp = FeedForward(dim, mlp_hidden, activation)

    def forward(
        self,
        x: torch.Tensor,
        allowed: torch.Tensor | None = None,
        key_mask: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        normed = self.ln_attn(x)
        attn_out, weights = self.attn(normed, normed, allowed=allowed, key_mask=key_mask)
        x = x + attn_out
        x = x + self.mlp(self.ln_mlp(x))
        return x, weights
