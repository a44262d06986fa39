"""NumPy quaternion helpers (wxyz, as everywhere in rgmt) for the torch-free deployment code.

The deployment side (:mod:`rgmt.deploy`) must run with numpy, onnxruntime and mujoco alone, so it
cannot use :mod:`rgmt.math.quaternion`. These mirror the torch functions of the same names; the
tests check them against each other.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "quat_conjugate", "quat_mul", "quat_apply", "quat_apply_inverse", "quat_log", "quat_slerp",
    "quat_normalize", "projected_gravity", "angular_velocity_world",
]


def quat_normalize(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True).clip(1e-12)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # np.cross costs ~100 us per call on small arrays; the robot controller's step has ~1 ms in all
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def quat_apply(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    w, xyz = q[..., :1], q[..., 1:]
    t = 2.0 * _cross(xyz, v)
    return v + w * t + _cross(xyz, t)


def quat_apply_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    return quat_apply(quat_conjugate(q), v)


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector (axis · angle) of a unit quaternion, shortest arc."""
    q = np.where(q[..., :1] < 0, -q, q)
    xyz = q[..., 1:]
    s = np.linalg.norm(xyz, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    scale = np.where(s > 1e-9, angle / np.maximum(s, 1e-12), 2.0 / np.maximum(q[..., :1], 1e-12))
    return xyz * scale


def quat_slerp(q0: np.ndarray, q1: np.ndarray, t) -> np.ndarray:
    t = np.asarray(t, dtype=q0.dtype)[..., None] if np.ndim(t) else np.asarray(t, dtype=q0.dtype)
    dot = (q0 * q1).sum(-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot).clip(max=1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-6
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / np.where(small, 1.0, sin))
    w1 = np.where(small, t, np.sin(t * theta) / np.where(small, 1.0, sin))
    return quat_normalize(w0 * q0 + w1 * q1)


def quat_yaw(q: np.ndarray) -> np.ndarray:
    """Heading angle (rotation about world z) of each quaternion."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=np.float64), -1, 0)
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat_to_tangent_normal(q: np.ndarray) -> np.ndarray:
    """The first two columns of the rotation matrix of ``q`` (wxyz), concatenated [..., 6]."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y),
                     2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], axis=-1)


def projected_gravity(q: np.ndarray) -> np.ndarray:
    """Gravity direction (0, 0, −1) in the frame of ``q``: minus the third row of its rotation
    matrix, in closed form (it runs once per control step on the robot)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([2.0 * (w * y - x * z), -2.0 * (w * x + y * z), 2.0 * (x * x + y * y) - 1.0], axis=-1)


def angular_velocity_world(q_prev: np.ndarray, q_next: np.ndarray, dt: float) -> np.ndarray:
    """World-frame angular velocity log(q_next ⊗ q_prev⁻¹) / dt (the training data's convention)."""
    return quat_log(quat_mul(q_next, quat_conjugate(q_prev))) / dt
