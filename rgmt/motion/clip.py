"""The two data types of the motion pipeline.

``RawMotion`` is what a file reader returns: the generalised coordinates of the G1 over time at
the file's own rate, already in rgmt's conventions (29 joints in :data:`rgmt.robot.g1.JOINT_NAMES`
order, quaternions wxyz). ``MotionClip`` is a raw motion after resampling to the control rate and
forward kinematics: every per-frame reference quantity the env, rewards and metrics read.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

from rgmt.errors import MotionFileError


# A motion file that could not be read: ``MotionFormatError(path, problem, hint=None)``, with
# ``.path`` and ``.problem``; a ValueError and a UserError (reported in one line by the recipes).
MotionFormatError = MotionFileError


@dataclass
class RawMotion:
    """Generalised coordinates of one clip at its source rate (float64, CPU)."""

    name: str
    source_format: str
    source_path: str
    fps: float
    root_pos: Tensor  # [T, 3] world, metres
    root_quat: Tensor  # [T, 4] wxyz, world
    joint_pos: Tensor  # [T, 29] rad, JOINT_NAMES order
    padded_joints: tuple[int, ...] = ()  # joint indices filled with zeros (23-DoF sources)
    # Body positions stored by the file itself (BeyondMimic/holosoma NPZ), used to check body order.
    stored_body_pos: Tensor | None = None  # [T, B, 3]
    stored_body_names: tuple[str, ...] | None = None
    meta: dict = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.root_pos.shape[0])


@dataclass
class MotionClip:
    """One reference clip at the control rate, with everything derived from it (float32)."""

    name: str
    source_format: str
    source_path: str
    fps: float
    root_pos: Tensor  # [T, 3]
    root_quat: Tensor  # [T, 4] wxyz
    joint_pos: Tensor  # [T, 29]
    joint_vel: Tensor  # [T, 29]
    body_pos_w: Tensor  # [T, B, 3] all model bodies (rgmt.robot.g1.BODY_NAMES order)
    body_quat_w: Tensor  # [T, B, 4] wxyz
    body_lin_vel_w: Tensor  # [T, B, 3]
    body_ang_vel_w: Tensor  # [T, B, 3]
    root_lin_vel_b: Tensor  # [T, 3] reference base linear velocity in the base frame
    root_ang_vel_b: Tensor  # [T, 3] reference base angular velocity in the base frame
    gravity_b: Tensor  # [T, 3] gravity direction in the base frame
    command: Tensor  # [T, 38] the paper's g_t = [v_ref_b, w_ref_b, g_ref_b, q_ref]
    padded_joints: tuple[int, ...] = ()
    source_fps: float | None = None
    meta: dict = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.root_pos.shape[0])

    @property
    def duration(self) -> float:
        return (self.num_frames - 1) / self.fps if self.num_frames > 1 else 0.0

    @property
    def base_height(self) -> Tensor:
        return self.root_pos[:, 2]

    def to(self, device: torch.device | str) -> "MotionClip":
        out = {}
        for k, v in self.__dict__.items():
            out[k] = v.to(device) if isinstance(v, Tensor) else v
        return MotionClip(**out)
