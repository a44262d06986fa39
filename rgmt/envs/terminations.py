"""Termination conditions as pure functions of batched tensors (each returns a bool [N])."""

from __future__ import annotations

from torch import Tensor

from rgmt.math.quaternion import quat_apply_inverse

_DOWN = (0.0, 0.0, -1.0)


def projected_gravity(quat: Tensor) -> Tensor:
    """Gravity direction in the frame of ``quat`` [..., 4] → [..., 3]."""
    g = quat.new_tensor(_DOWN).expand(quat.shape[:-1] + (3,))
    return quat_apply_inverse(quat, g)


def anchor_height_error(anchor_pos: Tensor, ref_anchor_pos: Tensor, threshold: float) -> Tensor:
    return (ref_anchor_pos[..., 2] - anchor_pos[..., 2]).abs() > threshold


def anchor_orientation_error(anchor_quat: Tensor, ref_anchor_quat: Tensor, threshold: float) -> Tensor:
    """BeyondMimic: |g_z(ref) − g_z(robot)| of gravity projected into the anchor frame."""
    return (projected_gravity(ref_anchor_quat)[..., 2] - projected_gravity(anchor_quat)[..., 2]).abs() > threshold


def end_effector_height_error(ee_pos: Tensor, ref_ee_pos: Tensor, threshold: float) -> Tensor:
    """Any end effector [N, E, 3] further than ``threshold`` from its reference height."""
    return ((ref_ee_pos[..., 2] - ee_pos[..., 2]).abs() > threshold).any(-1)


def fell(root_pos: Tensor, ref_root_pos: Tensor, threshold: float = 0.2) -> Tensor:
    """The paper's evaluation fall criterion: root height deviates from the reference by > 0.2 m."""
    return (root_pos[..., 2] - ref_root_pos[..., 2]).abs() > threshold
