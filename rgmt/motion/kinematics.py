"""Batched forward kinematics of the G1 in torch, read off a MuJoCo model's body tree.

Preprocessing thousands of frames through ``mj_kinematics`` one at a time is slow in Python; the
tree has only 30 bodies, so walking it once with every frame batched is both fast and exact (the
test suite checks it against MuJoCo to 1e-9 m).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import torch
from torch import Tensor

from rgmt.math.quaternion import quat_apply, quat_from_axis_angle, quat_mul, quat_normalize
from rgmt.robot import g1


class ForwardKinematics:
    """Body poses in the world frame from (root_pos, root_quat, joint_pos), for all model bodies.

    Supports a free joint on the root and hinge joints below it (what the G1 has). Output bodies
    are MuJoCo bodies 1..nbody-1, i.e. :data:`rgmt.robot.g1.BODY_NAMES` order for rgmt's model.
    """

    def __init__(self, model: mujoco.MjModel | None = None, dtype: torch.dtype = torch.float64):
        model = g1.load_model() if model is None else model
        self.dtype = dtype
        self.body_names = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody))
        self._parent = [int(p) - 1 for p in model.body_parentid[1:]]  # -1 = world
        self._pos = torch.as_tensor(model.body_pos[1:], dtype=dtype)
        self._quat = torch.as_tensor(model.body_quat[1:], dtype=dtype)
        # One hinge (or none) per non-root body; the root carries the free joint.
        self._qadr: list[int | None] = []
        axes, anchors = [], []
        for b in range(1, model.nbody):
            n = int(model.body_jntnum[b])
            j = int(model.body_jntadr[b])
            if b == 1:
                if n != 1 or model.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE:
                    raise ValueError("the root body must carry exactly one free joint")
                self._qadr.append(None)
            elif n == 0:
                self._qadr.append(None)
            elif n == 1 and model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
                self._qadr.append(int(model.jnt_qposadr[j]) - 7)
            else:
                raise ValueError(f"body {self.body_names[b - 1]!r}: only single hinge joints are supported")
            axes.append(model.jnt_axis[j] if n else np.zeros(3))
            anchors.append(model.jnt_pos[j] if n else np.zeros(3))
        self._axis = torch.as_tensor(np.array(axes), dtype=dtype)
        self._anchor = torch.as_tensor(np.array(anchors), dtype=dtype)
        self._index_joints()

    def _index_joints(self) -> None:
        # the body each hinge turns, in qpos order (for joint_axes), and those joints' qpos indices
        turned = sorted(((a, b) for b, a in enumerate(self._qadr) if a is not None))
        self._joint_body = [b for _, b in turned]
        self.joint_ids = tuple(a for a, _ in turned)

    def restricted(self, body_names) -> ForwardKinematics:
        """The same kinematics for only ``body_names`` and the bodies between them and the root:
        where a solve needs a few bodies (the crouch's feet need 13 of 30), walking fewer is faster.
        ``joint_axes`` then covers the joints of those bodies, in the order of ``joint_ids``."""
        keep = set()
        for name in body_names:
            b = self.body_names.index(name)
            while b >= 0:
                keep.add(b)
                b = self._parent[b]
        keep = sorted(keep)  # MuJoCo numbers a parent before its children
        index = {b: i for i, b in enumerate(keep)}
        sub = copy.copy(self)
        sub.body_names = tuple(self.body_names[b] for b in keep)
        sub._parent = [index[self._parent[b]] if self._parent[b] >= 0 else -1 for b in keep]
        sub._qadr = [self._qadr[b] for b in keep]
        sub._pos, sub._quat, sub._axis, sub._anchor = (x[keep] for x in (self._pos, self._quat, self._axis, self._anchor))
        sub._index_joints()
        return sub

    def __call__(self, root_pos: Tensor, root_quat: Tensor, joint_pos: Tensor) -> tuple[Tensor, Tensor]:
        """[..., 3], [..., 4] (wxyz), [..., 29] → body_pos [..., B, 3], body_quat [..., B, 4]."""
        dev = root_pos.device
        pos_off, quat_off = self._pos.to(dev, root_pos.dtype), self._quat.to(dev, root_pos.dtype)
        axis, anchor = self._axis.to(dev, root_pos.dtype), self._anchor.to(dev, root_pos.dtype)
        xpos: list[Tensor] = []
        xquat: list[Tensor] = []
        for b, parent in enumerate(self._parent):
            if b == 0:
                xpos.append(root_pos)
                xquat.append(quat_normalize(root_quat))
                continue
            p_pos = xpos[parent] if parent >= 0 else torch.zeros_like(root_pos)
            p_quat = xquat[parent] if parent >= 0 else torch.zeros_like(root_quat) + root_quat.new_tensor([1, 0, 0, 0])
            pos = p_pos + quat_apply(p_quat, pos_off[b].expand_as(p_pos))
            quat = quat_mul(p_quat, quat_off[b].expand_as(p_quat))
            adr = self._qadr[b]
            if adr is not None:
                jq = quat_from_axis_angle(axis[b].expand_as(p_pos), joint_pos[..., adr])
                # rotate about the joint anchor (zero for the G1, handled for generality)
                pre_anchor = pos + quat_apply(quat, anchor[b].expand_as(pos))
                quat = quat_mul(quat, jq)
                pos = pre_anchor - quat_apply(quat, anchor[b].expand_as(pos))
            xpos.append(pos)
            xquat.append(quat)
        return torch.stack(xpos, dim=-2), torch.stack(xquat, dim=-2)

    def joint_axes(self, body_pos: Tensor, body_quat: Tensor) -> tuple[Tensor, Tensor]:
        """World anchor [..., J, 3] and unit axis [..., J, 3] of every hinge joint (``joint_ids``: qpos order), from
        the body poses :meth:`__call__` returned. A point ``p`` moved by joint ``j`` moves at
        ``axis × (p - anchor)`` per radian: an exact Jacobian from one forward pass."""
        bodies = self._joint_body
        q = body_quat[..., bodies, :]
        axis = quat_apply(q, self._axis[bodies].to(q).expand(q.shape[:-1] + (3,)))
        anchor = body_pos[..., bodies, :] + quat_apply(q, self._anchor[bodies].to(q).expand(q.shape[:-1] + (3,)))
        return anchor, axis


def lowest_foot_point(body_pos_w: Tensor, body_quat_w: Tensor, body_names: tuple[str, ...] = g1.BODY_NAMES) -> Tensor:
    """Height [...] of the lowest sole corner of either foot (rotation-aware floor contact check)."""
    corners = torch.as_tensor(g1.FOOT_SOLE_CORNERS, dtype=body_pos_w.dtype, device=body_pos_w.device)
    z = []
    for foot in g1.FOOT_BODIES:
        i = body_names.index(foot)
        p, q = body_pos_w[..., i, :].unsqueeze(-2), body_quat_w[..., i, :].unsqueeze(-2)
        z.append((p + quat_apply(q.expand(q.shape[:-2] + (4, 4)), corners.expand(p.shape[:-2] + (4, 3))))[..., 2])
    return torch.cat(z, dim=-1).amin(dim=-1)
