"""Observation terms as pure functions: proprioception o_t and the critic's privileged o_priv."""

from __future__ import annotations

import torch
from torch import Tensor

from rgmt.envs.terminations import projected_gravity
from rgmt.math.quaternion import quat_apply_inverse, quat_conjugate, quat_mul, quat_to_tangent_normal


def proprioception(root_quat: Tensor, root_ang_vel_b: Tensor, joint_pos: Tensor, joint_vel: Tensor,
                   default_joint_pos: Tensor, last_action: Tensor) -> Tensor:
    """o_t (93) = [projected gravity (3), base angular velocity (3), q − q0 (29), q̇ (29), a_{t−1} (29)]."""
    return torch.cat([projected_gravity(root_quat), root_ang_vel_b, joint_pos - default_joint_pos, joint_vel, last_action], dim=-1)


def bodies_in_frame(frame_pos: Tensor, frame_quat: Tensor, body_pos: Tensor, body_quat: Tensor) -> tuple[Tensor, Tensor]:
    """Body poses [N, B, ·] expressed in the frame (pos [N, 3], quat [N, 4])."""
    q = frame_quat.unsqueeze(-2).expand(body_quat.shape)
    pos = quat_apply_inverse(q, body_pos - frame_pos.unsqueeze(-2))
    return pos, quat_mul(quat_conjugate(q), body_quat)


def relative_orientation(frame_quat: Tensor, quat: Tensor) -> Tensor:
    """Orientation ``quat`` expressed in the frame ``frame_quat``, as 6-D tangent/normal [N, 6]."""
    return quat_to_tangent_normal(quat_mul(quat_conjugate(frame_quat), quat))


def ref_root_orientation(root_quat: Tensor, ref_root_quat: Tensor) -> Tensor:
    """The reference root orientation in the robot root frame [N, 6]: the one input that tells the
    actor its heading error (the paper's g_t holds the reference's tilt and rates, not its
    heading). BeyondMimic's actor reads the same of its torso anchor (``motion_anchor_ori_b``); the
    root needs no forward kinematics on the robot, only the pelvis IMU's orientation, its yaw
    aligned with the reference's at the start."""
    return relative_orientation(root_quat, ref_root_quat)


def privileged(ref_root_height: Tensor, root_pos: Tensor, root_quat: Tensor, root_lin_vel_w: Tensor,
               body_pos: Tensor, body_quat: Tensor, anchor: int, ref_anchor_pos: Tensor, ref_anchor_quat: Tensor) -> Tensor:
    """o_priv = [ref base height (1), keypoint positions in the root frame (3K), keypoint
    orientations in the root frame as 6-D tangent/normal (6K), base linear velocity in the base
    frame (3), reference anchor position (3) and orientation (6) in the robot anchor frame]."""
    pos, quat = bodies_in_frame(root_pos, root_quat, body_pos, body_quat)
    ref_a_pos = quat_apply_inverse(body_quat[:, anchor], ref_anchor_pos - body_pos[:, anchor])
    return torch.cat([
        ref_root_height.unsqueeze(-1),
        pos.flatten(-2),
        quat_to_tangent_normal(quat).flatten(-2),
        quat_apply_inverse(root_quat, root_lin_vel_w),
        ref_a_pos,
        relative_orientation(body_quat[:, anchor], ref_anchor_quat),
    ], dim=-1)


def privileged_dim(num_keypoints: int) -> int:
    return 1 + 9 * num_keypoints + 3 + 9
