"""Tracking metrics on trajectories, as pure functions (the paper's definitions).

Inputs are robot and reference positions ``[T, ..., B, 3]`` (metres) with an optional validity
mask ``[T, ...]`` (False after a fall or past the clip end); outputs are in millimetres, averaged
over valid frames and bodies.

- E_MPJPE: mean per-body position error after subtracting each frame's root position (root-relative).
- E_MPKPE: mean per-keypoint position error in the world frame (global).
- E_vel:   mean norm of the difference of per-frame displacements (mm/frame).
- E_acc:   mean norm of the difference of second differences (mm/frame²).
- E_yaw:   mean absolute heading (root yaw) error in degrees. Not one of the paper's metrics:
  E_MPJPE subtracts the root position but keeps world axes, so a robot that steps in place where
  the reference turns is charged through E_MPJPE without saying why; E_yaw says it.
"""

from __future__ import annotations

import math

from torch import Tensor

from rgmt.math.quaternion import quat_yaw


def _masked_mean(err: Tensor, mask: Tensor | None) -> Tensor:
    """Mean of ``err`` [T, ..., B] over bodies, then over valid frames; returns [...]."""
    per_frame = err.mean(-1)
    if mask is None:
        return per_frame.mean(0)
    m = mask.to(per_frame.dtype)
    return (per_frame * m).sum(0) / m.sum(0).clamp_min(1)


def mpjpe(body_pos: Tensor, ref_body_pos: Tensor, root: int = 0, mask: Tensor | None = None) -> Tensor:
    """E_MPJPE (mm): body-position error after subtracting each frame's root position."""
    rel = body_pos - body_pos[..., root : root + 1, :]
    ref_rel = ref_body_pos - ref_body_pos[..., root : root + 1, :]
    return 1000.0 * _masked_mean((rel - ref_rel).norm(dim=-1), mask)


def mpkpe(body_pos: Tensor, ref_body_pos: Tensor, mask: Tensor | None = None) -> Tensor:
    """E_MPKPE (mm): global position error."""
    return 1000.0 * _masked_mean((body_pos - ref_body_pos).norm(dim=-1), mask)


def velocity_error(body_pos: Tensor, ref_body_pos: Tensor, mask: Tensor | None = None) -> Tensor:
    """E_vel (mm/frame): error of the per-frame displacements."""
    d = (body_pos[1:] - body_pos[:-1]) - (ref_body_pos[1:] - ref_body_pos[:-1])
    m = None if mask is None else mask[1:] & mask[:-1]
    return 1000.0 * _masked_mean(d.norm(dim=-1), m)


def acceleration_error(body_pos: Tensor, ref_body_pos: Tensor, mask: Tensor | None = None) -> Tensor:
    """E_acc (mm/frame²): error of the second differences."""
    acc = body_pos[2:] - 2 * body_pos[1:-1] + body_pos[:-2]
    ref_acc = ref_body_pos[2:] - 2 * ref_body_pos[1:-1] + ref_body_pos[:-2]
    m = None if mask is None else mask[2:] & mask[1:-1] & mask[:-2]
    return 1000.0 * _masked_mean((acc - ref_acc).norm(dim=-1), m)


def heading_error(root_quat: Tensor, ref_root_quat: Tensor, mask: Tensor | None = None) -> Tensor:
    """Mean |yaw(robot root) - yaw(reference root)| in degrees, wrapped to [0, 180]; quats [T, ..., 4] (wxyz)."""
    d = quat_yaw(root_quat) - quat_yaw(ref_root_quat)
    d = (d + math.pi).remainder(2 * math.pi) - math.pi
    return (180.0 / math.pi) * _masked_mean(d.abs().unsqueeze(-1), mask)


class SegmentErrors:
    """Running per-segment sums of the four errors over the frames before a fall, for a batch of
    ``n`` segments rolled in lockstep (any simulator: the evaluators of rgmt policies and of peers
    feed it the same way). Keeps the last three keypoint frames for E_vel and E_acc."""

    NAMES = ("mpjpe_mm", "mpkpe_mm", "vel_mm_per_frame", "acc_mm_per_frame2", "heading_deg")

    def __init__(self, body_pos: Tensor, ref_body_pos: Tensor, keypoints, root: int):
        import torch

        n, dev = body_pos.shape[0], body_pos.device
        self.kp, self.root = keypoints, int(root)
        self.sums = {k: torch.zeros(n, device=dev, dtype=torch.float64) for k in self.NAMES}
        self.counts = {k: torch.zeros(n, device=dev, dtype=torch.float64) for k in ("pos", "vel", "acc")}
        # the reset frame counts for the differences, not for the position errors
        self.history = [(body_pos[:, keypoints], ref_body_pos[:, keypoints], torch.ones(n, dtype=torch.bool, device=dev))]

    def add(self, body_pos: Tensor, ref_body_pos: Tensor, valid: Tensor, root_quat: Tensor, ref_root_quat: Tensor) -> None:
        """One frame of every segment; ``valid`` [n] marks segments still tracking (not fallen, not
        over); ``root_quat``/``ref_root_quat`` [n, 4] (wxyz) are the robot's and the reference's root."""
        import torch

        bk, rk = body_pos[:, self.kp], ref_body_pos[:, self.kp]
        self.history = (self.history + [(bk, rk, valid)])[-3:]
        f = valid.double()
        self.sums["mpjpe_mm"] += mpjpe(body_pos[None], ref_body_pos[None], root=self.root).double() * f
        self.sums["mpkpe_mm"] += mpkpe(bk[None], rk[None]).double() * f
        self.sums["heading_deg"] += heading_error(root_quat[None], ref_root_quat[None]).double() * f
        self.counts["pos"] += f
        b, r, v = (torch.stack(x) for x in zip(*self.history))
        if len(self.history) >= 2:
            ok = (v[-1] & v[-2]).double()
            self.sums["vel_mm_per_frame"] += velocity_error(b[-2:], r[-2:]).double() * ok
            self.counts["vel"] += ok
        if len(self.history) == 3:
            ok = v.all(0).double()
            self.sums["acc_mm_per_frame2"] += acceleration_error(b, r).double() * ok
            self.counts["acc"] += ok

    def rows(self, segments, seed: int, success) -> list[dict]:
        """One row per segment: its start, success, and each error's sum and frame count."""
        out = []
        for i, s in enumerate(segments):
            row = {"clip_index": s.clip, "start": s.start, "steps": s.steps, "seed": seed, "success": bool(success[i])}
            for k, c in zip(self.NAMES, ("pos", "pos", "vel", "acc", "pos")):
                row[k + "_sum"], row[k + "_count"] = float(self.sums[k][i]), float(self.counts[c][i])
            row["frames"] = int(self.counts["pos"][i])
            out.append(row)
        return out
