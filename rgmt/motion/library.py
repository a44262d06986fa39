"""Many clips as flat tensors on one device: the env's only view of the reference motions.

All clips are concatenated along time (``F`` frames in total) with per-clip offsets, so sampling
start states and gathering frames or windows for thousands of environments is a single indexing
op. A preprocessed library saves to one ``.pt`` file and loads memory-mapped in seconds.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import torch
from tensordict import TensorDict
from torch import Tensor

from rgmt.errors import MotionFileError, brief, require_file
from rgmt.motion.clip import MotionClip
from rgmt.robot import g1

_FILE_VERSION = 1

# Per-frame fields kept in the library (MotionClip attribute names).
FRAME_FIELDS = (
    "root_pos",
    "root_quat",
    "joint_pos",
    "joint_vel",
    "body_pos_w",
    "body_quat_w",
    "body_lin_vel_w",
    "body_ang_vel_w",
    "command",
)


@dataclass(frozen=True)
class ClipInfo:
    name: str
    source_format: str
    source_path: str
    num_frames: int
    source_fps: float
    padded_joints: tuple[int, ...]


class MotionLibrary:
    """Reference frames of all clips, with (clip, frame) sampling and batched gathering."""

    def __init__(
        self,
        frames: TensorDict,
        clip_start: Tensor,
        clip_length: Tensor,
        clips: Sequence[ClipInfo],
        fps: float,
        body_names: Sequence[str],
    ):
        if clip_length.numel() == 0:
            raise ValueError("a MotionLibrary needs at least one clip")
        if int(clip_length.min()) < 1:
            raise ValueError("every clip needs at least one frame")
        self.frames = frames
        self.clip_start = clip_start.to(frames.device)
        self.clip_length = clip_length.to(frames.device)
        self.clips = tuple(clips)
        self.fps = float(fps)
        self.body_names = tuple(body_names)
        # where it was loaded from ("" if built here): what errors about the motions name
        self.source = ""

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_clips(
        cls,
        clips: Sequence[MotionClip],
        device: torch.device | str = "cpu",
        body_names: Sequence[str] | None = None,
    ) -> "MotionLibrary":
        """Concatenate ``clips`` (all at the same fps); ``body_names`` keeps a subset of bodies."""
        if not clips:
            raise ValueError("no clips given")
        fps = {round(c.fps, 6) for c in clips}
        if len(fps) != 1:
            raise ValueError(f"clips have different frame rates {sorted(fps)}; build them with the same fps")
        all_bodies = g1.BODY_NAMES
        body_names = tuple(body_names) if body_names is not None else all_bodies
        missing = [b for b in body_names if b not in all_bodies]
        if missing:
            raise KeyError(f"unknown bodies {missing}")
        body_idx = torch.tensor([all_bodies.index(b) for b in body_names])
        data = {}
        for k in FRAME_FIELDS:
            parts = [getattr(c, k) for c in clips]
            if k.startswith("body_"):
                parts = [p[:, body_idx] for p in parts]
            data[k] = torch.cat(parts, dim=0).to(torch.float32)
        lengths = torch.tensor([c.num_frames for c in clips], dtype=torch.int64)
        start = torch.cumsum(lengths, 0) - lengths
        frames = TensorDict(data, batch_size=[int(lengths.sum())]).to(device)
        infos = [
            ClipInfo(c.name, c.source_format, c.source_path, c.num_frames, float(c.source_fps or c.fps), tuple(c.padded_joints))
            for c in clips
        ]
        return cls(frames, start, lengths, infos, fps.pop(), body_names)

    @classmethod
    def from_paths(
        cls, paths, fps: float = 50.0, device="cpu", progress: bool = False, mirror: bool = False, **kwargs
    ) -> "MotionLibrary":
        """Read, preprocess and concatenate every clip under ``paths`` (files or folders); ``mirror``
        adds every clip's left-right mirror image (``<name>~mirror``)."""
        from rgmt.motion.preprocess import load_motions

        lib = cls.from_clips(load_motions(paths, fps=fps, progress=progress, mirror=mirror), device=device, **kwargs)
        names = [str(paths)] if isinstance(paths, (str, Path)) else [str(p) for p in paths]
        lib.source = names[0] + (f" and {len(names) - 1} more" if len(names) > 1 else "") if names else ""
        return lib

    @classmethod
    def bundled(cls, fps: float = 50.0, device="cpu", mirror: bool = False) -> "MotionLibrary":
        """The clips rgmt generates itself (no data files needed); ``mirror`` as in :meth:`from_paths`."""
        from rgmt.motion.bundled import bundled_library_clips, bundled_motions

        if mirror:
            from rgmt.motion.mirror import with_mirrors
            from rgmt.motion.preprocess import build_clip

            return cls.from_clips([build_clip(r, fps=fps) for r in with_mirrors(bundled_motions())], device=device)
        return cls.from_clips(bundled_library_clips(fps=fps), device=device)

    def export_reference(self, clip: int | str, path: str | Path) -> Path:
        """Write one clip as a numpy reference (:mod:`rgmt.deploy.reference`) for torch-free runners."""
        from rgmt.deploy.reference import ReferenceClip

        c = self.clip_names.index(clip) if isinstance(clip, str) else int(clip)
        start, length = int(self.clip_start[c]), int(self.clip_length[c])
        f = self.frames[start : start + length].to("cpu")
        root = self.body_names.index(g1.ROOT_BODY)
        np_ = lambda x: x.detach().numpy()  # noqa: E731
        ref = ReferenceClip(
            name=self.clips[c].name, fps=self.fps, root_pos=np_(f["root_pos"]), root_quat=np_(f["root_quat"]),
            root_lin_vel_w=np_(f["body_lin_vel_w"][:, root]), root_ang_vel_w=np_(f["body_ang_vel_w"][:, root]),
            joint_pos=np_(f["joint_pos"]), joint_vel=np_(f["joint_vel"]), command=np_(f["command"]),
            body_pos_w=np_(f["body_pos_w"]), body_names=self.body_names,
        )
        return ref.save(path)

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {
            "version": _FILE_VERSION,
            "fps": self.fps,
            "body_names": list(self.body_names),
            "clips": json.dumps([c.__dict__ for c in self.clips]),
            "clip_start": self.clip_start.cpu(),
            "clip_length": self.clip_length.cpu(),
            "frames": {k: v.cpu().contiguous() for k, v in self.frames.items()},
        }
        tmp = path.with_suffix(path.suffix + ".tmp")
        torch.save(payload, tmp)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: str | Path, device: torch.device | str = "cpu") -> "MotionLibrary":
        """A library :meth:`save` wrote (memory-mapped); a file that is not one raises
        :class:`~rgmt.errors.MotionFileError` naming it. The library's :attr:`source` is the path."""
        path = require_file(path, "motion library")
        hint = "give a library written by MotionLibrary.save or python -m rgmt.motion convert FILES -o LIB.pt"
        try:
            payload = torch.load(path, map_location="cpu", mmap=True, weights_only=True)
        except Exception as err:  # corrupt or not a torch file
            raise MotionFileError(path, f"not a saved rgmt MotionLibrary ({brief(err)})", hint) from err
        if not isinstance(payload, dict) or payload.get("version") != _FILE_VERSION:
            version = payload.get("version") if isinstance(payload, dict) else None
            raise MotionFileError(path, f"not a saved rgmt MotionLibrary (version {version}, this rgmt reads {_FILE_VERSION})", hint)
        clips = [ClipInfo(**{**c, "padded_joints": tuple(c["padded_joints"])}) for c in json.loads(payload["clips"])]
        n = int(payload["clip_length"].sum())
        frames = TensorDict(payload["frames"], batch_size=[n]).to(device)
        lib = cls(frames, payload["clip_start"], payload["clip_length"], clips, payload["fps"], payload["body_names"])
        lib.source = str(path)
        return lib

    def to(self, device: torch.device | str) -> "MotionLibrary":
        lib = MotionLibrary(self.frames.to(device), self.clip_start, self.clip_length, self.clips, self.fps, self.body_names)
        lib.source = self.source
        return lib

    def select(self, clips: Sequence[int]) -> "MotionLibrary":
        """A library of clips ``clips`` (indices, in that order)."""
        clips = [int(c) for c in clips]
        if not clips:
            raise ValueError("select needs at least one clip")
        idx = torch.cat([torch.arange(int(self.clip_start[c]), int(self.clip_start[c] + self.clip_length[c]),
                                      device=self.device) for c in clips])
        length = self.clip_length[clips].cpu()
        lib = MotionLibrary(self.frames[idx], torch.cumsum(length, 0) - length, length,
                            [self.clips[c] for c in clips], self.fps, self.body_names)
        lib.source = self.source
        return lib

    @classmethod
    def concatenate(cls, libraries: Sequence["MotionLibrary"]) -> "MotionLibrary":
        """One library of every clip of ``libraries`` in order (same fps and bodies; the first's device)."""
        first = libraries[0]
        for lib in libraries[1:]:
            if abs(lib.fps - first.fps) > 1e-6 or lib.body_names != first.body_names:
                raise ValueError(f"cannot concatenate libraries at {first.fps:g} and {lib.fps:g} fps or with other bodies")
        frames = torch.cat([lib.frames.to(first.device) for lib in libraries], dim=0)
        length = torch.cat([lib.clip_length.cpu() for lib in libraries])
        lib = cls(frames, torch.cumsum(length, 0) - length, length, [c for lib in libraries for c in lib.clips],
                  first.fps, first.body_names)
        lib.source = first.source
        return lib

    # ------------------------------------------------------------------ facts
    @property
    def device(self) -> torch.device:
        return self.frames.device

    @property
    def num_clips(self) -> int:
        return len(self.clips)

    @property
    def num_frames(self) -> int:
        return int(self.frames.batch_size[0])

    @property
    def clip_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.clips)

    @property
    def duration_s(self) -> float:
        return float((self.clip_length - 1).clamp_min(0).sum()) / self.fps

    def body_index(self, names: Sequence[str]) -> Tensor:
        """Positions of ``names`` in this library's body axis."""
        missing = [n for n in names if n not in self.body_names]
        if missing:
            raise KeyError(f"bodies {missing} not kept in this library (has {self.body_names})")
        return torch.tensor([self.body_names.index(n) for n in names], device=self.device)

    def __repr__(self) -> str:
        return (
            f"MotionLibrary({self.num_clips} clips, {self.num_frames} frames, {self.duration_s / 60:.1f} min "
            f"at {self.fps:g} fps, {len(self.body_names)} bodies, device={self.device})"
        )

    # ------------------------------------------------------------------ sampling and gathering
    def sample(self, n: int, generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
        """(clip, frame) pairs uniform over all frames of all clips, i.e. uniform over time."""
        g = torch.randint(0, self.num_frames, (n,), device=self.device, generator=generator)
        return self.locate(g)

    def locate(self, global_frame: Tensor) -> tuple[Tensor, Tensor]:
        """Global frame index → (clip, frame within clip)."""
        clip = torch.searchsorted(self.clip_start, global_frame, right=True) - 1
        return clip, global_frame - self.clip_start[clip]

    def global_index(self, clip: Tensor, frame: Tensor) -> Tensor:
        """Flat frame index, with ``frame`` clamped to the clip."""
        length = self.clip_length[clip]
        return self.clip_start[clip] + torch.minimum(frame.clamp_min(0), length - 1)

    def get(self, clip: Tensor, frame: Tensor, keys: Sequence[str] | None = None) -> TensorDict:
        """Reference quantities of frame ``frame`` of clip ``clip`` (frames clamped to the clip)."""
        frames = self.frames if keys is None else self.frames.select(*keys)
        return frames[self.global_index(clip, frame)]

    def window_index(self, clip: Tensor, frame: Tensor, offsets: Tensor) -> tuple[Tensor, Tensor]:
        """Flat indices [..., W] of frames ``frame + offsets`` clamped to the clip, and the validity mask."""
        target = frame.unsqueeze(-1) + offsets
        length = self.clip_length[clip].unsqueeze(-1)
        valid = (target >= 0) & (target < length)
        idx = self.clip_start[clip].unsqueeze(-1) + torch.minimum(target.clamp_min(0), length - 1)
        return idx, valid

    def window(
        self, clip: Tensor, frame: Tensor, half_length: int, keys: Sequence[str] = ("command",)
    ) -> tuple[TensorDict, Tensor]:
        """Frames t−L..t+L as [..., 2L+1] (edge frames repeated at clip boundaries) and a mask
        that is False where the window ran past the clip."""
        offsets = torch.arange(-half_length, half_length + 1, device=self.device)
        idx, valid = self.window_index(clip, frame, offsets)
        return self.frames.select(*keys)[idx], valid
