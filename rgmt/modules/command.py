"""Command encoders: command window g_{t-L..t+L} [..., 2L+1, 38] (+ h_t) → command embedding u_t [..., n_embd].

``CrossAttentionCommandEncoder`` is the paper's dynamics-conditioned encoder (Sec. "Command
Encoder"): the query comes from the dynamics embedding h_t, so the attention weights over the
window depend on the robot's current state and "down-weight unreliable segments" of the reference.
``SelfAttentionCommandEncoder`` is the "Ours SelfAttn CmdEnc" ablation (Table (b)): self-attention
over the window alone, pooled, with no conditioning on h_t.

Common interface: ``forward(window, h, mask=None, return_weights=False)``; ``mask [..., 2L+1]`` bool,
False = padding frame (e.g. beyond the end of a clip), which receives zero attention weight. With
``return_weights=True`` the call returns ``(u, weights [..., heads, 2L+1])``, each row summing to 1.
"""

from __future__ import annotations

import torch
from torch import nn

from .attention import FeedForward, MultiHeadAttention, TransformerBlock
from .mlp import MLP
from .positional import SinusoidalPositionalEncoding

__all__ = ["CrossAttentionCommandEncoder", "SelfAttentionCommandEncoder"]


def _fold_window(window, mask):
    batch = tuple(window.shape[:-2])
    window = window.reshape((-1,) + tuple(window.shape[-2:]))
    if mask is not None:
        mask = mask.reshape(-1, mask.shape[-1]).to(torch.bool)
    return window, mask, batch


class CrossAttentionCommandEncoder(nn.Module):
    """q = MLP_dyn(h); Z = MLP_cmd(window) + PE; s1 = q + MHA(LN(q), Z); s2 = s1 + MLP(LN(s1)); u = LN(s2).

    A single query token, so the output is one n_embd vector and the weights one distribution over
    the 2L+1 frames per head. Note the residual stream starts at q, so u_t carries h_t's information
    even where the attention output is small.
    """

    has_attention = True
    uses_history = True

    def __init__(
        self,
        cmd_dim: int = 38,
        num_frames: int = 21,
        n_embd: int = 128,
        heads: int = 4,
        history_dim: int | None = None,
        token_hidden: int = 128,
        dyn_hidden: int = 128,
        mlp_hidden: int = 512,
        activation: str = "gelu",
    ):
        super().__init__()
        history_dim = n_embd if history_dim is None else history_dim
        self.cmd_dim, self.num_frames, self.out_dim, self.heads = cmd_dim, num_frames, n_embd, heads
        self.mlp_dyn = MLP(history_dim, (dyn_hidden,), n_embd, activation)
        self.mlp_cmd = MLP(cmd_dim, (token_hidden,), n_embd, activation)
        self.pos = SinusoidalPositionalEncoding(n_embd, max_len=max(num_frames, 1))
        self.ln_q = nn.LayerNorm(n_embd)
        self.attn = MultiHeadAttention(n_embd, heads)
        self.ln_mlp = nn.LayerNorm(n_embd)
        self.mlp = FeedForward(n_embd, mlp_hidden, activation)
        self.ln_f = nn.LayerNorm(n_embd)

    def forward(
        self,
        window: torch.Tensor,
        h: torch.Tensor,
        mask: torch.Tensor | None = None,
        return_weights: bool = False,
    ):
        window, mask, batch = _fold_window(window, mask)
        q = self.mlp_dyn(h.reshape(-1, h.shape[-1])).unsqueeze(-2)  # [B, 1, d]
        z = self.pos(self.mlp_cmd(window))  # [B, T, d]
        attn_out, weights = self.attn(self.ln_q(q), z, key_mask=mask)
        s1 = q + attn_out
        s2 = s1 + self.mlp(self.ln_mlp(s1))
        u = self.ln_f(s2).squeeze(-2).reshape(batch + (self.out_dim,))
        if not return_weights:
            return u
        weights = weights.squeeze(-2).reshape(batch + (self.heads, weights.shape[-1]))
        return u, weights


class SelfAttentionCommandEncoder(nn.Module):
    """Z = MLP_cmd(window) + PE → ``layers`` pre-LN self-attention blocks → LN → pool over valid frames.

    ``h`` is accepted for interface compatibility and ignored. ``pool`` is ``"mean"`` (default) or
    ``"max"``, both over unmasked frames only. The reported weights are the last block's attention,
    averaged over the valid query frames: still one distribution over the window per head.
    """

    has_attention = True
    uses_history = False

    def __init__(
        self,
        cmd_dim: int = 38,
        num_frames: int = 21,
        n_embd: int = 128,
        heads: int = 4,
        layers: int = 1,
        token_hidden: int = 128,
        mlp_hidden: int = 512,
        pool: str = "mean",
        activation: str = "gelu",
    ):
        super().__init__()
        if pool not in ("mean", "max"):
            raise ValueError(f"pool must be 'mean' or 'max', got {pool!r}")
        self.cmd_dim, self.num_frames, self.out_dim, self.heads = cmd_dim, num_frames, n_embd, heads
        self.pool = pool
        self.mlp_cmd = MLP(cmd_dim, (token_hidden,), n_embd, activation)
        self.pos = SinusoidalPositionalEncoding(n_embd, max_len=max(num_frames, 1))
        self.blocks = nn.ModuleList(
            TransformerBlock(n_embd, heads, mlp_hidden, activation) for _ in range(layers)
        )
        self.ln_f = nn.LayerNorm(n_embd)

    def forward(
        self,
        window: torch.Tensor,
        h: torch.Tensor | None = None,
        mask: torch.Tensor | None = None,
        return_weights: bool = False,
    ):
        window, mask, batch = _fold_window(window, mask)
        z = self.pos(self.mlp_cmd(window))
        weights = z.new_zeros(())
        for block in self.blocks:
            z, weights = block(z, key_mask=mask)
        z = self.ln_f(z)  # [B, T, d]
        if mask is None:
            valid = torch.ones(z.shape[:-1], dtype=z.dtype, device=z.device)
        else:
            valid = mask.to(z.dtype)
        count = valid.sum(-1, keepdim=True).clamp_min(1.0)  # [B, 1]
        if self.pool == "mean":
            u = (z * valid.unsqueeze(-1)).sum(-2) / count
        else:
            keep = valid.unsqueeze(-1) > 0
            u = z.masked_fill(~keep, torch.finfo(z.dtype).min).amax(-2)
        u = u.reshape(batch + (self.out_dim,))
        if not return_weights:
            return u
        # weights [B, heads, Tq, Tk] -> mean over valid queries -> [B, heads, Tk]
        w = (weights * valid[:, None, :, None]).sum(-2) / count[:, None, :]
        return u, w.reshape(batch + tuple(w.shape[1:]))
