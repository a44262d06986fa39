"""The get-up reference: what a fallen env tracks during its recovery window.

Without it, a fallen env's reference holds the user's frame (usually a standing pose) and the
policy must find a way up by itself. With ``FallRecoveryConfig.get_up_reference``, an env that
starts its window down plays a get-up segment from recorded motion instead
(:class:`rgmt.motion.get_up.GetUpSegments`, picked by the fallen posture and laid onto the
robot where it lies), then holds the segment's last, standing frame. Whether it is *up* is still
judged against the user's motion (the termination criteria at the held frame), and once it is,
the user's motion takes over again. The env supplies the segment's frames to everything that
reads the reference (reward, privileged observation, ``motion_clip`` / ``motion_frame`` for the
command window), so a policy learns get-ups as tracking, from the same clips it sees in training.

The get-up clips live in the env's library: the env's own clips whose names match, or clips
appended to it (``FallRecoveryConfig.get_up_motions``; clips already in the library by name
are not added twice). The start sampler keeps the user's clips only.
"""

from __future__ import annotations

import functools

import torch
from torch import Tensor

from rgmt.motion.get_up import GetUpSegments, align_to, apply_alignment, root_gravity
from rgmt.motion.library import MotionLibrary

__all__ = ["GetUpReference", "attach_get_up_clips"]


@functools.lru_cache(maxsize=4)
def _load_get_up_library(spec: str, device: str) -> MotionLibrary:
    from rgmt.envs.tracking_env import make_library  # the env's own loader (motion sets, files, .pt)

    return make_library([s for s in spec.split(",") if s], device)


def attach_get_up_clips(library: MotionLibrary, get_up_motions: str, pattern: str, device) -> tuple[MotionLibrary, list[int]]:
    """The library to serve the env (``library``, with ``get_up_motions``' clips appended when
    given and not already in it) and the indices of its get-up clips."""
    if not get_up_motions:
        return library, [i for i, n in enumerate(library.clip_names) if pattern in n]
    extra = _load_get_up_library(str(get_up_motions), str(device))
    have = {n: i for i, n in enumerate(library.clip_names)}
    new = [i for i, n in enumerate(extra.clip_names) if n not in have]
    combined = MotionLibrary.concatenate([library, extra.select(new)]) if new else library
    index = {n: i for i, n in enumerate(combined.clip_names)}
    return combined, [index[n] for n in extra.clip_names]


class GetUpReference:
    """Per-env get-up state, all tensors: whether an env plays a segment, which, where in it,
    and the yaw and ground shift that lay it onto the robot."""

    def __init__(self, library: MotionLibrary, segments: GetUpSegments, num_envs: int, device, nearest: int = 4):
        self.library, self.segments, self.nearest = library, segments.to(device), int(nearest)
        n = int(num_envs)
        self.active = torch.zeros(n, dtype=torch.bool, device=device)
        self.segment = torch.zeros(n, dtype=torch.long, device=device)
        self.frame = torch.zeros(n, dtype=torch.long, device=device)
        self._identity = torch.tensor([1.0, 0.0, 0.0, 0.0], device=device)
        self.yaw = self._identity.repeat(n, 1)
        self.shift = torch.zeros(n, 3, device=device)

    def begin(self, ids: Tensor, root_pos: Tensor, root_quat: Tensor, u: Tensor) -> None:
        """Rows ``ids`` (robot roots as they lie) start a segment picked by their posture."""
        seg = self.segments.choose(root_gravity(root_quat), u, self.nearest)
        clip, start = self.segments.clip[seg], self.segments.start[seg]
        first = self.library.get(clip, start, keys=("root_pos", "root_quat"))
        yaw, shift = align_to(first["root_pos"], first["root_quat"], root_pos, root_quat)
        self.segment[ids], self.frame[ids] = seg, start
        self.yaw[ids], self.shift[ids] = yaw, shift
        self.active[ids] = True

    def stop(self, mask: Tensor) -> None:
        """Rows in ``mask`` go back to the user's motion (up again, or reset)."""
        self.active = self.active & ~mask  # torch.where, not masked writes: no host sync on a GPU
        self.yaw = torch.where(mask[:, None], self._identity, self.yaw)
        self.shift = torch.where(mask[:, None], torch.zeros_like(self.shift), self.shift)

    def advance(self) -> None:
        """One control step along each active segment, holding its last frame."""
        end = self.segments.end[self.segment]
        self.frame = torch.where(self.active, torch.minimum(self.frame + 1, end), self.frame)

    def index(self, clip: Tensor, frame: Tensor) -> tuple[Tensor, Tensor]:
        """The (clip, frame) each env tracks now: its segment's where active, else the given."""
        return (torch.where(self.active, self.segments.clip[self.segment], clip),
                torch.where(self.active, self.frame, frame))

    def reference(self, clip: Tensor, frame: Tensor):
        """Reference frames of every env at :meth:`index`, segments laid onto their robots (the
        others' exactly as the library has them: identity yaw, zero shift)."""
        c, f = self.index(clip, frame)
        ref = self.library.get(c, f)
        moved = apply_alignment({k: ref[k] for k in ref.keys()}, self.yaw, self.shift)
        for k, v in moved.items():
            ref[k] = v
        return ref
