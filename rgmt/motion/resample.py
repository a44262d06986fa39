"""Resampling a :class:`~rgmt.motion.clip.RawMotion` to another frame rate.

Output frames sit at ``t_k = k / fps_out`` for ``k = 0 .. floor(duration * fps_out)`` with
``duration = (T - 1) / fps_in``: the first source frame is kept, nothing is extrapolated past the
last one (so the last output frame may fall before it). Positions and joint angles are linearly
interpolated, the root orientation is slerped. ``stored_body_pos`` (file-stored body positions) is
linearly interpolated too, so forward kinematics of the resampled joints can still be compared with
it (to interpolation accuracy). Fully vectorised; float64 in, float64 out.
"""

from __future__ import annotations

import math
from dataclasses import replace

import torch
from torch import Tensor

from rgmt.math.quaternion import quat_make_continuous, quat_slerp
from rgmt.motion.clip import RawMotion

__all__ = ["resample", "resample_times"]

_FPS_EQUAL_TOL = 1e-6


def resample_times(num_frames: int, fps_in: float, fps_out: float) -> Tensor:
    """Output sample times (s, float64) for a clip of ``num_frames`` frames at ``fps_in``."""
    duration = (num_frames - 1) / fps_in
    # The small slack keeps floor() from losing the last frame to rounding (e.g. 3.9999999 → 3).
    n = int(math.floor(duration * fps_out + 1e-9)) + 1
    return torch.arange(n, dtype=torch.float64) / fps_out


def _lerp(x: Tensor, i0: Tensor, a: Tensor) -> Tensor:
    a = a.reshape((-1,) + (1,) * (x.dim() - 1)).to(x.dtype)
    x0 = x[i0]
    return x0 + a * (x[i0 + 1] - x0)


def _copy(raw: RawMotion, **changes) -> RawMotion:
    fields = {
        "root_pos": raw.root_pos.clone(),
        "root_quat": raw.root_quat.clone(),
        "joint_pos": raw.joint_pos.clone(),
        "stored_body_pos": None if raw.stored_body_pos is None else raw.stored_body_pos.clone(),
        "meta": dict(raw.meta),
    }
    fields.update(changes)
    return replace(raw, **fields)


def resample(raw: RawMotion, fps_out: float = 50.0) -> RawMotion:
    """``raw`` at ``fps_out`` (a copy when the rates already agree within 1e-6).

    ``meta["source_fps"]`` keeps the rate of the original file (also across repeated resampling).
    """
    fps_out = float(fps_out)
    if not math.isfinite(fps_out) or fps_out <= 0:
        raise ValueError(f"fps_out must be positive and finite, got {fps_out}")
    fps_in = float(raw.fps)
    if not math.isfinite(fps_in) or fps_in <= 0:
        raise ValueError(f"{raw.name}: source fps must be positive and finite, got {fps_in}")
    meta = dict(raw.meta)
    meta.setdefault("source_fps", fps_in)
    if abs(fps_in - fps_out) <= _FPS_EQUAL_TOL:
        return _copy(raw, meta=meta)
    T = raw.num_frames
    if T < 2:
        raise ValueError(f"{raw.name}: cannot resample a clip of {T} frame(s)")

    t = resample_times(T, fps_in, fps_out)
    s = t * fps_in  # fractional source index
    i0 = torch.floor(s).to(torch.int64).clamp(0, T - 2)
    a = (s - i0.to(torch.float64)).clamp(0.0, 1.0)

    root_pos = _lerp(raw.root_pos, i0, a)
    joint_pos = _lerp(raw.joint_pos, i0, a)
    q = quat_make_continuous(raw.root_quat, dim=0)
    root_quat = quat_make_continuous(quat_slerp(q[i0], q[i0 + 1], a.to(q.dtype)), dim=0)
    stored = None if raw.stored_body_pos is None else _lerp(raw.stored_body_pos, i0, a)
    if raw.padded_joints:  # keep padded joints exactly zero
        joint_pos[:, list(raw.padded_joints)] = 0.0
    return replace(
        raw,
        fps=fps_out,
        root_pos=root_pos,
        root_quat=root_quat,
        joint_pos=joint_pos,
        stored_body_pos=stored,
        meta=meta,
    )
