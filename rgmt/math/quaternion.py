"""Batched quaternion algebra on torch tensors.

rgmt's single convention: **unit quaternions are stored (w, x, y, z)**, scalar first, as MuJoCo
does. Readers of xyzw formats convert at the boundary with :func:`xyzw_to_wxyz`; nothing else in
rgmt ever sees xyzw. All functions broadcast over leading dimensions (``[..., 4]``, ``[..., 3]``).
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "xyzw_to_wxyz",
    "wxyz_to_xyzw",
    "quat_normalize",
    "quat_conjugate",
    "quat_mul",
    "quat_apply",
    "quat_apply_inverse",
    "quat_canonical",
    "quat_make_continuous",
    "quat_from_axis_angle",
    "quat_to_axis_angle",
    "quat_exp",
    "quat_log",
    "quat_slerp",
    "quat_yaw",
    "yaw_quat",
    "quat_from_euler_xyz",
    "quat_to_matrix",
    "quat_to_tangent_normal",
    "quat_error_magnitude",
    "angular_velocity_from_quats",
]

_EPS = 1e-9


def xyzw_to_wxyz(q: Tensor) -> Tensor:
    return torch.cat([q[..., 3:4], q[..., :3]], dim=-1)


def wxyz_to_xyzw(q: Tensor) -> Tensor:
    return torch.cat([q[..., 1:], q[..., :1]], dim=-1)


def quat_normalize(q: Tensor) -> Tensor:
    return q / q.norm(dim=-1, keepdim=True).clamp_min(_EPS)


def quat_conjugate(q: Tensor) -> Tensor:
    return torch.cat([q[..., :1], -q[..., 1:]], dim=-1)


def quat_mul(a: Tensor, b: Tensor) -> Tensor:
    """Hamilton product a ⊗ b (apply b first, then a)."""
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        dim=-1,
    )


def quat_apply(q: Tensor, v: Tensor) -> Tensor:
    """Rotate vectors ``v`` by unit quaternions ``q`` (body → world for a body's orientation)."""
    w = q[..., :1]
    xyz = q[..., 1:]
    t = 2.0 * torch.linalg.cross(xyz.expand(v.shape[:-1] + (3,)) if xyz.dim() < v.dim() else xyz, v)
    return v + w * t + torch.linalg.cross(xyz.expand_as(t) if xyz.shape != t.shape else xyz, t)


def quat_apply_inverse(q: Tensor, v: Tensor) -> Tensor:
    """Rotate ``v`` by q⁻¹ (world → body)."""
    return quat_apply(quat_conjugate(q), v)


def quat_canonical(q: Tensor) -> Tensor:
    """The representative with w ≥ 0 (q and −q are the same rotation)."""
    return torch.where(q[..., :1] < 0, -q, q)


def quat_make_continuous(q: Tensor, dim: int = 0) -> Tensor:
    """Flip signs along ``dim`` so consecutive quaternions lie in the same hemisphere.

    Needed before interpolating or differencing a sequence whose source flips sign between frames.
    """
    q = q.movedim(dim, 0).clone()
    if q.shape[0] > 1:
        dots = (q[1:] * q[:-1]).sum(-1)
        # Cumulative parity of sign flips: every negative dot flips all later frames.
        flips = torch.cumsum((dots < 0).to(torch.int64), dim=0) % 2
        sign = torch.ones_like(q[..., 0])
        sign[1:] = 1.0 - 2.0 * flips.to(q.dtype)
        q = q * sign.unsqueeze(-1)
    return q.movedim(0, dim)


def quat_from_axis_angle(axis: Tensor, angle: Tensor) -> Tensor:
    axis = axis / axis.norm(dim=-1, keepdim=True).clamp_min(_EPS)
    half = 0.5 * angle.unsqueeze(-1)
    return torch.cat([torch.cos(half), axis * torch.sin(half)], dim=-1)


def quat_exp(rotvec: Tensor) -> Tensor:
    """Rotation vector (axis · angle) → unit quaternion; exact near zero."""
    angle = rotvec.norm(dim=-1, keepdim=True)
    half = 0.5 * angle
    # sin(θ/2)/θ with its Taylor series near 0.
    small = angle < 1e-6
    k = torch.where(small, 0.5 - angle**2 / 48.0, torch.sin(half) / angle.clamp_min(1e-12))
    return torch.cat([torch.cos(half), rotvec * k], dim=-1)


def quat_log(q: Tensor) -> Tensor:
    """Unit quaternion → rotation vector with angle in [0, π] (shortest rotation)."""
    q = quat_canonical(q)
    xyz = q[..., 1:]
    s = xyz.norm(dim=-1, keepdim=True)
    w = q[..., :1].clamp(-1.0, 1.0)
    angle = 2.0 * torch.atan2(s, w)
    small = s < 1e-6
    k = torch.where(small, 2.0 / w.clamp_min(1e-12) * (1.0 - s**2 / (3.0 * w.clamp_min(1e-12) ** 2)), angle / s.clamp_min(1e-12))
    return xyz * k


def quat_to_axis_angle(q: Tensor) -> tuple[Tensor, Tensor]:
    rv = quat_log(q)
    angle = rv.norm(dim=-1)
    axis = rv / angle.unsqueeze(-1).clamp_min(_EPS)
    return axis, angle


def quat_slerp(q0: Tensor, q1: Tensor, t: Tensor | float) -> Tensor:
    """Spherical linear interpolation along the shorter arc; ``t`` broadcasts as [..., 1] or scalar."""
    if not torch.is_tensor(t):
        t = torch.tensor(t, dtype=q0.dtype, device=q0.device)
    if t.dim() < q0.dim():
        t = t.unsqueeze(-1)
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin_theta = torch.sin(theta)
    near = sin_theta < 1e-6
    w0 = torch.where(near, 1.0 - t, torch.sin((1.0 - t) * theta) / sin_theta.clamp_min(1e-12))
    w1 = torch.where(near, t, torch.sin(t * theta) / sin_theta.clamp_min(1e-12))
    return quat_normalize(w0 * q0 + w1 * q1)


def quat_yaw(q: Tensor) -> Tensor:
    """Heading angle (rotation about world z) of each quaternion."""
    w, x, y, z = q.unbind(-1)
    return torch.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_quat(q: Tensor) -> Tensor:
    """The pure-yaw part of ``q`` (used to re-anchor reference bodies to the robot's heading)."""
    yaw = quat_yaw(q)
    zeros = torch.zeros_like(yaw)
    return torch.stack([torch.cos(0.5 * yaw), zeros, zeros, torch.sin(0.5 * yaw)], dim=-1)


def quat_from_euler_xyz(roll: Tensor, pitch: Tensor, yaw: Tensor) -> Tensor:
    """Extrinsic x-y-z (= intrinsic z-y'-x'') Euler angles → quaternion, q = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = torch.cos(roll * 0.5), torch.sin(roll * 0.5)
    cp, sp = torch.cos(pitch * 0.5), torch.sin(pitch * 0.5)
    cy, sy = torch.cos(yaw * 0.5), torch.sin(yaw * 0.5)
    return torch.stack(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ],
        dim=-1,
    )


def quat_to_matrix(q: Tensor) -> Tensor:
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(q.shape[:-1] + (3, 3))


def quat_to_tangent_normal(q: Tensor) -> Tensor:
    """Continuous 6-D orientation encoding: the first two columns of the rotation matrix."""
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y),
            2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x),
        ],
        dim=-1,
    )


def quat_error_magnitude(a: Tensor, b: Tensor) -> Tensor:
    """Geodesic angle (rad, in [0, π]) between unit orientations ``a`` and ``b``.

    The scalar part of a⁻¹ ⊗ b is the dot product a · b, so the angle is 2 acos(|a · b|): one
    reduction instead of a product and a log map (this runs every env step).
    """
    return 2.0 * torch.acos((a * b).sum(-1).abs().clamp(max=1.0))


def angular_velocity_from_quats(q: Tensor, dt: float, dim: int = 0, frame: str = "world") -> Tensor:
    """Angular velocity of a sampled orientation trajectory, correct on SO(3).

    Central differences in the tangent space: ω_t = log(q_{t+1} ⊗ q_{t−1}⁻¹) / (2 dt) in the world
    frame (``frame="body"`` uses q_{t−1}⁻¹ ⊗ q_{t+1}); one-sided at the ends. A constant-rate spin
    is recovered exactly for any rate below π / (2 dt).
    """
    q = q.movedim(dim, 0)
    t = q.shape[0]
    if t < 2:
        return torch.zeros(q.shape[:-1] + (3,), dtype=q.dtype, device=q.device).movedim(0, dim)
    nxt = torch.cat([q[1:], q[-1:]], dim=0)
    prv = torch.cat([q[:1], q[:-1]], dim=0)
    steps = torch.full((t,), 2.0 * dt, dtype=q.dtype, device=q.device)
    steps[0] = steps[-1] = dt
    if frame == "world":
        delta = quat_mul(nxt, quat_conjugate(prv))
    elif frame == "body":
        delta = quat_mul(quat_conjugate(prv), nxt)
    else:
        raise ValueError(f"frame must be 'world' or 'body', got {frame!r}")
    omega = quat_log(delta) / steps.view((t,) + (1,) * (q.dim() - 1))
    return omega.movedim(0, dim)
