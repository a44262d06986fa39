"""Get-up segments: stretches of recorded motion that go from lying on the floor to standing.

A residual tracker asked to hold a standing pose while it lies on its back has to discover the
way up by exploration; given a reference that shows the way (a person rolling over, pushing up
and standing), getting up becomes tracking. This module finds such stretches in a library's
get-up clips (LAFAN1's ``fallAndGetUp*``) and picks one for a fallen robot by its posture.

A **segment** starts at a frame where the root is down (``down_height``) and ends
``stand_s`` after the first later frame where it is up again (``up_height`` and upright within
``upright_tilt_rad``), at most ``max_rise_s`` after the start. Candidate starts are taken every
``stride`` frames of the down stretches. Each carries its **posture**: gravity in the root's
frame at its first frame (on the back it points along the root's -x, the pelvis' forward axis
pointing up; on the front along +x; on a side along ±y).

:meth:`GetUpSegments.choose` picks, for each fallen robot, one of the ``nearest`` segments whose
posture is closest to the robot's; :func:`align_to` gives the rigid yaw-and-ground-plane motion
that lays the segment's first frame onto the robot where it lies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from rgmt.math.quaternion import quat_apply, quat_apply_inverse, quat_conjugate, quat_mul
from rgmt.motion.library import MotionLibrary

__all__ = ["GetUpSegments", "align_to", "apply_alignment", "root_gravity", "DEFAULT_CLIP_PATTERN"]

DEFAULT_CLIP_PATTERN = "fallAndGetUp"  # LAFAN1's fall-and-get-up clips


def root_gravity(root_quat: Tensor) -> Tensor:
    """Unit gravity in the root's frame [..., 3] (quats wxyz): the posture descriptor."""
    down = torch.tensor([0.0, 0.0, -1.0], dtype=root_quat.dtype, device=root_quat.device)
    return quat_apply_inverse(root_quat, down.expand(root_quat.shape[:-1] + (3,)))


@dataclass(frozen=True)
class GetUpSegments:
    """Candidate get-up segments of one library: clip index, first and last frame, posture [K, 3]."""

    clip: Tensor
    start: Tensor
    end: Tensor
    posture: Tensor
    fps: float
    up_height: float = 0.65  # what "up" meant when they were found (root height, m)
    up_cos_tilt: float = math.cos(0.35)  # and cos of the largest tilt

    def __len__(self) -> int:
        return int(self.clip.numel())

    @classmethod
    def find(cls, library: MotionLibrary, clips: list[int] | None = None, *, pattern: str = DEFAULT_CLIP_PATTERN,
             down_height: float = 0.3, up_height: float = 0.65, upright_tilt_rad: float = 0.35,
             max_rise_s: float = 2.5, stand_s: float = 0.4, stride: int = 5) -> "GetUpSegments":
        """Segments of ``clips`` (library clip indices), or of every clip whose name contains
        ``pattern``; a library without any raises, naming the pattern and the clips it has."""
        names = library.clip_names
        chosen = list(clips) if clips is not None else [i for i, n in enumerate(names) if pattern in n]
        if not chosen:
            raise ValueError(f"no get-up clips: none of the library's {len(names)} clips ({', '.join(names[:6])}"
                             f"{'...' if len(names) > 6 else ''}) has {pattern!r} in its name")
        fps = library.fps
        rise, stand = int(round(max_rise_s * fps)), int(round(stand_s * fps))
        cos_tilt = math.cos(upright_tilt_rad)
        out = {k: [] for k in ("clip", "start", "end", "posture")}
        for c in chosen:
            n = int(library.clip_length[c])
            frames = library.get(torch.full((n,), c, device=library.device), torch.arange(n, device=library.device),
                                 keys=("root_pos", "root_quat"))
            h = frames["root_pos"][:, 2].cpu()
            g = root_gravity(frames["root_quat"]).cpu()
            up = (h >= up_height) & (-g[:, 2] >= cos_tilt)
            up_frames = up.nonzero().flatten()
            if not up_frames.numel():
                continue
            down = (h < down_height).nonzero().flatten()
            down = down[::max(1, int(stride))].contiguous()
            i = torch.searchsorted(up_frames, down, right=True)  # the first up frame after each down one
            ok = i < up_frames.numel()
            down, first_up = down[ok], up_frames[i[ok]]
            ok = first_up - down <= rise
            down, first_up = down[ok], first_up[ok]
            out["clip"].append(torch.full_like(down, c))
            out["start"].append(down)
            out["end"].append(torch.clamp(first_up + stand, max=n - 1))
            out["posture"].append(g[down])
        if not any(len(s) for s in out["start"]):
            raise ValueError(f"no get-up segments in clips {[names[c] for c in chosen]}: no frame below "
                             f"{down_height} m is followed within {max_rise_s} s by one up (root above {up_height} m, "
                             f"tilt below {upright_tilt_rad} rad)")
        dev = library.device
        cat = {k: torch.cat(v).to(dev) for k, v in out.items()}
        return cls(cat["clip"].long(), cat["start"].long(), cat["end"].long(), cat["posture"].float(), fps,
                   float(up_height), cos_tilt)

    def to(self, device) -> "GetUpSegments":
        return GetUpSegments(self.clip.to(device), self.start.to(device), self.end.to(device), self.posture.to(device),
                             self.fps, self.up_height, self.up_cos_tilt)

    def choose(self, gravity: Tensor, u: Tensor, nearest: int = 4) -> Tensor:
        """Segment index [N] for robots whose root-frame gravity is ``gravity`` [N, 3]: one of the
        ``nearest`` postures, picked by ``u`` [N] in [0, 1) (a keyed draw in evaluation)."""
        k = max(1, min(int(nearest), len(self)))
        d = torch.cdist(gravity.to(self.posture.dtype), self.posture)  # [N, K]
        near = d.topk(k, dim=1, largest=False).indices  # [N, k], nearest first
        pick = (u * k).long().clamp(0, k - 1)
        return near.gather(1, pick[:, None]).squeeze(1)


def align_to(ref_root_pos: Tensor, ref_root_quat: Tensor, robot_root_pos: Tensor, robot_root_quat: Tensor) -> tuple[Tensor, Tensor]:
    """The yaw rotation (quat [N, 4]) and ground-plane shift (translation [N, 3], z = 0) that lay
    a reference frame's root onto the robot's: the rotation about world z closest to the one that
    takes the reference root's orientation to the robot's (the twist of their relative rotation,
    defined for lying postures, where a heading is not), and the shift that then puts the roots at
    the same x, y. Heights are kept: the reference lies on the floor as recorded."""
    rel = quat_mul(robot_root_quat, quat_conjugate(ref_root_quat))
    twist = torch.stack([rel[:, 0], torch.zeros_like(rel[:, 0]), torch.zeros_like(rel[:, 0]), rel[:, 3]], dim=-1)
    norm = twist.norm(dim=-1, keepdim=True)
    identity = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=rel.dtype, device=rel.device).expand_as(twist)
    yaw = torch.where(norm > 1e-6, twist / norm.clamp_min(1e-12), identity)
    shift = robot_root_pos - quat_apply(yaw, ref_root_pos)
    shift = torch.cat([shift[:, :2], torch.zeros_like(shift[:, 2:])], dim=-1)
    return yaw, shift


def apply_alignment(frames: dict, yaw: Tensor, shift: Tensor) -> dict:
    """Reference fields (``root_pos``, ``root_quat``, ``body_*_w``; others unchanged: the command
    is in the body frame) moved by yaw [N, 4] and shift [N, 3]."""
    out = dict(frames)
    for k, v in frames.items():
        per_body = v.dim() == 3
        q = yaw[:, None] if per_body else yaw
        if k in ("root_pos", "body_pos_w"):
            out[k] = quat_apply(q.expand(v.shape[:-1] + (4,)), v) + (shift[:, None] if per_body else shift)
        elif k in ("root_quat", "body_quat_w"):
            out[k] = quat_mul(q.expand(v.shape), v)
        elif k in ("body_lin_vel_w", "body_ang_vel_w"):
            out[k] = quat_apply(q.expand(v.shape[:-1] + (4,)), v)
    return out


def export_get_up(library: MotionLibrary, segments: GetUpSegments, path, half_length: int, nearest: int = 4):
    """Write what a deployed policy needs to get up (:mod:`rgmt.deploy.get_up`) to an ``.npz``:
    the segments (postures, first and last frames) and the frames their command windows reach,
    as *pieces* of their clips (each segment's frames with ``half_length`` on either side, merged
    per clip), so no motion files, torch or forward kinematics are needed on the robot."""
    import numpy as np
    from pathlib import Path

    pieces: list[tuple[int, int, int]] = []  # (clip, first frame, last frame), merged
    for c in sorted(set(segments.clip.tolist())):
        mine = segments.clip == c
        n = int(library.clip_length[c])
        spans = sorted(zip((segments.start[mine] - half_length).clamp_min(0).tolist(),
                           (segments.end[mine] + half_length).clamp_max(n - 1).tolist()))
        for lo, hi in spans:
            if pieces and pieces[-1][0] == c and lo <= pieces[-1][2] + 1:
                pieces[-1] = (c, pieces[-1][1], max(pieces[-1][2], hi))
            else:
                pieces.append((c, lo, hi))
    fields = {k: [] for k in ("command", "joint_pos", "root_quat")}
    offset = []
    for c, lo, hi in pieces:
        frames = library.get(torch.full((hi - lo + 1,), c, device=library.device),
                             torch.arange(lo, hi + 1, device=library.device), keys=tuple(fields))
        offset.append(sum(len(x) for x in fields["command"]))
        for k in fields:
            fields[k].append(frames[k].cpu().numpy())
    seg_piece = [next(i for i, (c, lo, hi) in enumerate(pieces) if c == sc and lo <= s and e <= hi)
                 for sc, s, e in zip(segments.clip.tolist(), segments.start.tolist(), segments.end.tolist())]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path, **{k: np.concatenate(v).astype(np.float32) for k, v in fields.items()},
        piece_offset=np.array(offset), piece_first=np.array([lo for _, lo, _ in pieces]),
        piece_clip_length=np.array([int(library.clip_length[c]) for c, _, _ in pieces]),
        piece_clip=np.array([library.clip_names[c] for c, _, _ in pieces]),
        segment_piece=np.array(seg_piece), segment_start=segments.start.cpu().numpy(), segment_end=segments.end.cpu().numpy(),
        posture=segments.posture.cpu().numpy().astype(np.float32), nearest=np.array(int(nearest)), fps=np.array(segments.fps),
        up_cos_tilt=np.array(segments.up_cos_tilt))
    return path
