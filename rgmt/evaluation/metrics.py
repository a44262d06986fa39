"""Tracking metrics on trajectories, as pure functions (the paper's definitions).

Inputs are robot and reference positions ``[T, ..., B, 3]`` (metres) with an optional validity
mask ``[T, ...]`` (False after a fall or past the clip end); outputs are in millimetres, averaged
over valid frames and bodies.

- E_MPJPE: mean per-body position error after subtracting each frame's root position (root-relative).
- E_MPKPE: mean per-keypoint position error in the world frame (global).
- E_vel:   mean norm of the difference of per-frame displacements (mm/frame).
- E_acc:   mean norm of the difference of second differences (mm/frame²).
"""

from __future__ import annotations

from torch import Tensor


def _masked_mean(err: Tensor, mask: Tensor | None) -> Tensor:
    """Mean of ``err`` [T, ..., B] over bodies, then over valid frames; returns [...]."""
    per_frame = err.mean(-1)
    if mask is None:
        return per_frame.mean(0)
    m = mask.to(per_frame.dtype)
    return (per_frame * m).sum(0) / m.sum(0).clamp_min(1)


def mpjpe(body_pos: Tensor, ref_body_pos: Tensor, root: int = 0, mask: Tensor | None = None) -> Tensor:
    rel = body_pos - body_pos[..., root : root + 1, :]
    ref_rel = ref_body_pos - ref_body_pos[..., root : root + 1, :]
    return 1000.0 * _masked_mean((rel - ref_rel).norm(dim=-1), mask)


def mpkpe(body_pos: Tensor, ref_body_pos: Tensor, mask: Tensor | None = None) -> Tensor:
    return 1000.0 * _masked_mean((body_pos - ref_body_pos).norm(dim=-1), mask)


def velocity_error(body_pos: Tensor, ref_body_pos: Tensor, mask: Tensor | None = None) -> Tensor:
    d = (body_pos[1:] - body_pos[:-1]) - (ref_body_pos[1:] - ref_body_pos[:-1])
    m = None if mask is None else mask[1:] & mask[:-1]
    return 1000.0 * _masked_mean(d.norm(dim=-1), m)


def acceleration_error(body_pos: Tensor, ref_body_pos: Tensor, mask: Tensor | None = None) -> Tensor:
    acc = body_pos[2:] - 2 * body_pos[1:-1] + body_pos[:-2]
    ref_acc = ref_body_pos[2:] - 2 * ref_body_pos[1:-1] + ref_body_pos[:-2]
    m = None if mask is None else mask[2:] & mask[1:-1] & mask[:-2]
    return 1000.0 * _masked_mean((acc - ref_acc).norm(dim=-1), m)
