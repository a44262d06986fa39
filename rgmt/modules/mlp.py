"""Plain MLPs: the building block of every token embedding and head, and the flattening MLP encoder.

``MLPEncoder`` is the encoder of the plain-MLP baseline: it flattens (a selection of) the frames of a
``[..., T, D]`` sequence and maps them with an MLP. With every frame it is a "stacked observation"
policy; with only the current command frame it is the BeyondMimic-style tracker, whose actor is an
MLP over the current observation and the current reference (Liao et al., 2025, "BeyondMimic").
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

__all__ = ["ACTIVATIONS", "make_activation", "MLP", "MLPEncoder", "MLPCommandEncoder"]

ACTIVATIONS = {"elu": nn.ELU, "gelu": nn.GELU, "relu": nn.ReLU, "silu": nn.SiLU, "tanh": nn.Tanh}


def make_activation(name: str) -> nn.Module:
    try:
        return ACTIVATIONS[name.lower()]()
    except KeyError:
        raise ValueError(f"unknown activation {name!r}; choose from {sorted(ACTIVATIONS)}") from None


class MLP(nn.Sequential):
    """Linear layers with an activation between them (none after the last layer unless asked)."""

    def __init__(
        self,
        in_dim: int,
        hidden: Sequence[int],
        out_dim: int,
        activation: str = "elu",
        activate_last: bool = False,
    ):
        dims = [in_dim, *hidden, out_dim]
        layers: list[nn.Module] = []
        for i, (d_in, d_out) in enumerate(zip(dims[:-1], dims[1:])):
            layers.append(nn.Linear(d_in, d_out))
            if i < len(dims) - 2 or activate_last:
                layers.append(make_activation(activation))
        super().__init__(*layers)
        self.in_dim, self.out_dim = in_dim, out_dim


class MLPEncoder(nn.Module):
    """Flattens the selected frames of ``x [..., T, D]`` and applies an MLP → ``[..., out_dim]``.

    Args:
        frames: ``"all"`` (flatten every frame), ``"last"`` (newest frame only), ``"center"`` (the
            middle frame, i.e. g_t of a window g_{t-L..t+L}), or an int index.

    ``forward(x, mask=None)`` takes an optional ``[..., T]`` bool mask; False frames are zeroed
    before the MLP, so padding never leaks its (arbitrary) contents into the embedding.
    """

    def __init__(
        self,
        frame_dim: int,
        num_frames: int,
        out_dim: int,
        hidden: Sequence[int] = (256,),
        frames: str | int = "all",
        activation: str = "elu",
    ):
        super().__init__()
        if frames == "all":
            self.index: int | None = None
        elif frames == "last":
            self.index = num_frames - 1
        elif frames == "center":
            self.index = num_frames // 2
        elif isinstance(frames, int):
            self.index = frames % num_frames
        else:
            raise ValueError(f"frames must be 'all', 'last', 'center' or an int, got {frames!r}")
        self.frame_dim, self.num_frames, self.out_dim = frame_dim, num_frames, out_dim
        in_dim = frame_dim * (num_frames if self.index is None else 1)
        self.mlp = MLP(in_dim, hidden, out_dim, activation)

    def forward(self, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        if mask is not None:
            x = x * mask.unsqueeze(-1).to(x.dtype)
        if self.index is None:
            flat = x.flatten(-2)
        else:
            flat = x[..., self.index, :]
        return self.mlp(flat)


class MLPCommandEncoder(MLPEncoder):
    """``MLPEncoder`` behind the command-encoder interface ``(window, h, mask, return_weights)``.

    It ignores ``h`` and has no attention, so ``return_weights=True`` gives ``None`` weights.
    """

    has_attention = False
    uses_history = False

    def forward(  # type: ignore[override]
        self,
        window: torch.Tensor,
        h: torch.Tensor | None = None,
        mask: torch.Tensor | None = None,
        return_weights: bool = False,
    ):
        u = super().forward(window, mask)
        return (u, None) if return_weights else u
