"""BeyondMimic's tracking reward as small pure functions of batched tensors.

Each term maps robot and reference quantities ``[N, ...]`` to ``[N]``. Tracking terms are
exp(−error / σ²) in [0, 1], equal to 1 at perfect tracking; penalties are ≥ 0 and multiplied by
a negative weight in :func:`combine`. Shapes: bodies ``[N, B, 3]`` positions, ``[N, B, 4]`` wxyz.
"""

from __future__ import annotations

import torch
from torch import Tensor

from rgmt.math.quaternion import quat_apply, quat_conjugate, quat_error_magnitude, quat_mul, yaw_quat


def _exp_kernel(error: Tensor, sigma: float) -> Tensor:
    return torch.exp(-error / sigma**2)


def anchor_position_error(anchor_pos: Tensor, ref_anchor_pos: Tensor) -> Tensor:
    return (ref_anchor_pos - anchor_pos).square().sum(-1)


def anchor_orientation_error(anchor_quat: Tensor, ref_anchor_quat: Tensor) -> Tensor:
    return quat_error_magnitude(anchor_quat, ref_anchor_quat).square()


def relative_reference_bodies(
    ref_body_pos: Tensor, ref_body_quat: Tensor, ref_anchor_pos: Tensor, ref_anchor_quat: Tensor,
    anchor_pos: Tensor, anchor_quat: Tensor,
) -> tuple[Tensor, Tensor]:
    """Reference bodies re-anchored to the robot: xy from the robot anchor, z from the reference,
    rotated by the yaw difference between robot and reference anchors (BeyondMimic)."""
    target_anchor = torch.cat([anchor_pos[..., :2], ref_anchor_pos[..., 2:3]], dim=-1)
    delta_yaw = yaw_quat(quat_mul(anchor_quat, quat_conjugate(ref_anchor_quat)))
    dq = delta_yaw.unsqueeze(-2).expand(ref_body_quat.shape)
    pos = target_anchor.unsqueeze(-2) + quat_apply(dq, ref_body_pos - ref_anchor_pos.unsqueeze(-2))
    quat = quat_mul(dq, ref_body_quat)
    return pos, quat


def body_position_error(body_pos: Tensor, rel_ref_body_pos: Tensor) -> Tensor:
    return (rel_ref_body_pos - body_pos).square().sum(-1).mean(-1)


def body_orientation_error(body_quat: Tensor, rel_ref_body_quat: Tensor) -> Tensor:
    return quat_error_magnitude(body_quat, rel_ref_body_quat).square().mean(-1)


def body_velocity_error(body_vel: Tensor, ref_body_vel: Tensor) -> Tensor:
    return (ref_body_vel - body_vel).square().sum(-1).mean(-1)


def action_rate(action: Tensor, prev_action: Tensor) -> Tensor:
    return (action - prev_action).square().sum(-1)


def joint_limit_violation(joint_pos: Tensor, soft_lower: Tensor, soft_upper: Tensor) -> Tensor:
    """Sum over joints of how far each is outside its soft limits (rad)."""
    return ((soft_lower - joint_pos).clamp_min(0) + (joint_pos - soft_upper).clamp_min(0)).sum(-1)


def undesired_contacts(contact_force: Tensor, penalised: Tensor, threshold: float) -> Tensor:
    """Number of penalised bodies [B] (bool mask) touching anything with more than ``threshold`` N."""
    return ((contact_force > threshold) & penalised).sum(-1).to(contact_force.dtype)


def uprightness(quat: Tensor) -> Tensor:
    """World-z component of a body's own z axis (wxyz): 1 upright, 0 lying, -1 upside down."""
    return 1.0 - 2.0 * (quat[..., 1].square() + quat[..., 2].square())


def recovery_height(anchor_z: Tensor, ref_anchor_z: Tensor, recovering: Tensor) -> Tensor:
    """How far the anchor has risen towards its reference height, in [0, 1], for envs in the
    fall-recovery window (0 elsewhere). Linear, unlike the exp kernels, whose gradient vanishes
    when the robot lies a body length from the reference: shaping for getting up."""
    return (anchor_z / ref_anchor_z.clamp_min(1e-3)).clamp(0.0, 1.0) * recovering


def recovery_upright(anchor_quat: Tensor, recovering: Tensor) -> Tensor:
    """The anchor's uprightness clipped to [0, 1], for envs in the fall-recovery window."""
    return uprightness(anchor_quat).clamp(0.0, 1.0) * recovering


def soft_joint_limits(lower: Tensor, upper: Tensor, factor: float) -> tuple[Tensor, Tensor]:
    mid, half = (lower + upper) / 2, (upper - lower) / 2 * factor
    return mid - half, mid + half


def tracking_terms(robot: dict[str, Tensor], ref: dict[str, Tensor], anchor: int, cfg) -> dict[str, Tensor]:
    """All six exp-kernel terms from robot/reference keypoint tensors (``body_pos_w`` ... [N, K, ·])."""
    a_pos, a_quat = robot["body_pos_w"][:, anchor], robot["body_quat_w"][:, anchor]
    r_pos, r_quat = ref["body_pos_w"][:, anchor], ref["body_quat_w"][:, anchor]
    rel_pos, rel_quat = relative_reference_bodies(ref["body_pos_w"], ref["body_quat_w"], r_pos, r_quat, a_pos, a_quat)
    return {
        "anchor_pos": _exp_kernel(anchor_position_error(a_pos, r_pos), cfg.anchor_pos_sigma),
        "anchor_ori": _exp_kernel(anchor_orientation_error(a_quat, r_quat), cfg.anchor_ori_sigma),
        "body_pos": _exp_kernel(body_position_error(robot["body_pos_w"], rel_pos), cfg.body_pos_sigma),
        "body_ori": _exp_kernel(body_orientation_error(robot["body_quat_w"], rel_quat), cfg.body_ori_sigma),
        "body_lin_vel": _exp_kernel(body_velocity_error(robot["body_lin_vel_w"], ref["body_lin_vel_w"]), cfg.body_lin_vel_sigma),
        "body_ang_vel": _exp_kernel(body_velocity_error(robot["body_ang_vel_w"], ref["body_ang_vel_w"]), cfg.body_ang_vel_sigma),
    }


TERM_WEIGHTS = {
    "anchor_pos": "anchor_pos_weight",
    "anchor_ori": "anchor_ori_weight",
    "body_pos": "body_pos_weight",
    "body_ori": "body_ori_weight",
    "body_lin_vel": "body_lin_vel_weight",
    "body_ang_vel": "body_ang_vel_weight",
    "action_rate": "action_rate_weight",
    "joint_limit": "joint_limit_weight",
    "undesired_contacts": "undesired_contact_weight",
    "recovery_height": "recovery_height_weight",
    "recovery_upright": "recovery_upright_weight",
}


def combine(terms: dict[str, Tensor], cfg, dt: float) -> Tensor:
    """Weighted sum of the terms (times dt when ``cfg.scale_by_dt``, as in Isaac Lab / mjlab)."""
    total = sum(getattr(cfg, TERM_WEIGHTS[k]) * v for k, v in terms.items())
    return total * dt if cfg.scale_by_dt else total
