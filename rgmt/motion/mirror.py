"""Left-right mirror images of motions: twice the gaits from the same capture.

A walk mirrored in the sagittal plane is another person's plausible walk (the G1 is left-right
symmetric in its kinematics), so a corpus of eight walks trains as sixteen. Reflecting the world
in the x-z plane (y -> -y) maps

* the root: position y -> -y, orientation (w, x, y, z) -> (w, -x, y, -z) (a rotation about axis
  ``a`` by ``t`` becomes a rotation about ``M a`` by ``-t``, ``M = diag(1, -1, 1)``);
* the joints: each left joint takes its right twin's angle and vice versa; joints that turn about
  the x axis (roll) or the z axis (yaw) change sign, those about the y axis (pitch, knee, elbow) keep it.

``tests/test_motion_mirror.py`` checks this against forward kinematics: every body of the mirrored
clip lies where the reflected twin body of the original lies.
"""

from __future__ import annotations

import dataclasses

import torch

from rgmt.motion.clip import RawMotion
from rgmt.robot.g1 import BODY_NAMES, JOINT_NAMES

MIRROR_SUFFIX = "~mirror"


def mirrored_name(name: str) -> str:
    """``left_x`` <-> ``right_x``; names without a side map to themselves."""
    if name.startswith("left_"):
        return "right_" + name[len("left_"):]
    if name.startswith("right_"):
        return "left_" + name[len("right_"):]
    return name


def _joint_mirror_tables() -> tuple[list[int], torch.Tensor]:
    twin = [JOINT_NAMES.index(mirrored_name(n)) for n in JOINT_NAMES]
    sign = torch.tensor([-1.0 if ("_roll_" in n or "_yaw_" in n) else 1.0 for n in JOINT_NAMES], dtype=torch.float64)
    return twin, sign


JOINT_MIRROR_INDEX, JOINT_MIRROR_SIGN = _joint_mirror_tables()
_REFLECT = torch.tensor([1.0, -1.0, 1.0], dtype=torch.float64)
_QUAT_REFLECT = torch.tensor([1.0, -1.0, 1.0, -1.0], dtype=torch.float64)


def mirror_joint_pos(joint_pos: torch.Tensor) -> torch.Tensor:
    """Joint angles ``[..., 29]`` of the mirror-image pose."""
    return joint_pos[..., JOINT_MIRROR_INDEX] * JOINT_MIRROR_SIGN.to(joint_pos)


def mirror_raw(raw: RawMotion) -> RawMotion:
    """The mirror image of ``raw``, named ``<name>~mirror``; stored body positions are mirrored too."""
    stored_pos, stored_names = raw.stored_body_pos, raw.stored_body_names
    if stored_pos is not None:
        # without names the stored bodies are in the G1's body order (as build_clip's check assumes)
        names = list(stored_names or BODY_NAMES[: stored_pos.shape[1]])
        if all(mirrored_name(n) in names for n in names):
            twin = [names.index(mirrored_name(n)) for n in names]
            stored_pos = stored_pos[:, twin] * _REFLECT.to(stored_pos)
        else:  # a body whose twin is not stored cannot be mirrored: the mirror has no stored bodies
            stored_pos, stored_names = None, None
    padded = tuple(sorted(JOINT_MIRROR_INDEX[j] for j in raw.padded_joints))
    return dataclasses.replace(
        raw,
        name=raw.name + MIRROR_SUFFIX,
        root_pos=raw.root_pos * _REFLECT.to(raw.root_pos),
        root_quat=raw.root_quat * _QUAT_REFLECT.to(raw.root_quat),
        joint_pos=mirror_joint_pos(raw.joint_pos),
        padded_joints=padded,
        stored_body_pos=stored_pos,
        stored_body_names=stored_names,
        meta=dict(raw.meta, mirrored=True),
    )


def with_mirrors(raws: list[RawMotion]) -> list[RawMotion]:
    """Every motion followed by its mirror image."""
    return [m for r in raws for m in (r, mirror_raw(r))]
