"""A reference motion as plain numpy arrays at the control rate: what a deployed tracker reads.

``MotionLibrary.export_reference`` writes one clip to an ``.npz`` with the fields below (frames
already resampled to ``fps`` and preprocessed exactly as in training), so the runner needs no
motion readers, no torch and no forward kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rgmt.errors import MotionFileError, brief, require_file

FIELDS = {  # name -> trailing shape
    "root_pos": (3,),
    "root_quat": (4,),  # wxyz
    "root_lin_vel_w": (3,),
    "root_ang_vel_w": (3,),
    "joint_pos": (29,),
    "joint_vel": (29,),
    "command": (38,),  # g_t, the policy's command frame (rgmt.deploy.metadata.COMMAND_LAYOUT)
    "body_pos_w": (None, 3),  # [T, B, 3] bodies in ``body_names`` order (for metrics only)
}


def window_frames(frame: int, half_length: int, num_frames: int, lookahead: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Clip frames of the window ``frame - L .. frame + L`` (clamped to the clip) and the validity
    mask, with ``rgmt.transforms.CommandWindow``'s offline/streaming convention."""
    offsets = np.arange(-half_length, half_length + 1)
    target = frame + offsets
    valid = (target >= 0) & (target < num_frames)
    if lookahead is not None:
        target = frame + np.minimum(offsets, lookahead)
        valid &= offsets <= lookahead
    return np.clip(target, 0, num_frames - 1), valid


@dataclass
class ReferenceClip:
    name: str
    fps: float
    root_pos: np.ndarray
    root_quat: np.ndarray
    root_lin_vel_w: np.ndarray
    root_ang_vel_w: np.ndarray
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    command: np.ndarray
    body_pos_w: np.ndarray
    body_names: tuple[str, ...]

    @property
    def num_frames(self) -> int:
        return int(self.root_pos.shape[0])

    def window(self, frame: int, half_length: int, lookahead: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Command frames ``frame - L .. frame + L`` (clamped to the clip) and their validity mask,
        with the offline/streaming convention of ``rgmt.transforms.CommandWindow``."""
        idx, valid = window_frames(frame, half_length, self.num_frames, lookahead)
        return self.command[idx].astype(np.float32), valid

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {k: np.asarray(getattr(self, k), dtype=np.float32) for k in FIELDS}
        np.savez_compressed(path, name=np.array(self.name), fps=np.array(self.fps), body_names=np.array(self.body_names), **arrays)
        return path


_HINT = "write it with MotionLibrary.export_reference (recipes/export_onnx.py --references)"


def load_reference(path: str | Path) -> ReferenceClip:
    """Read and check a reference ``.npz`` (errors name the file and the field)."""
    path = require_file(path, "reference")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as err:
        raise MotionFileError(path, f"not a readable .npz file ({brief(err)})", _HINT) from None
    missing = [k for k in (*FIELDS, "fps", "body_names") if k not in data.files]
    if missing:
        raise MotionFileError(path, f"missing fields {missing}", _HINT)
    arrays = {k: np.asarray(data[k], dtype=np.float64) for k in FIELDS}
    t = arrays["root_pos"].shape[0]
    for k, shape in FIELDS.items():
        a = arrays[k]
        ok = a.ndim == 1 + len(shape) and a.shape[0] == t and all(s is None or s == d for s, d in zip(shape, a.shape[1:]))
        if not ok:
            raise MotionFileError(path, f"field {k!r} has shape {a.shape}, expected [{t}, {', '.join('B' if s is None else str(s) for s in shape)}]", _HINT)
        if not np.isfinite(a).all():
            raise MotionFileError(path, f"field {k!r} contains NaN or inf", _HINT)
    if t < 2:
        raise MotionFileError(path, f"a reference needs at least 2 frames, got {t}", _HINT)
    names = tuple(str(x) for x in data["body_names"])
    if len(names) != arrays["body_pos_w"].shape[1]:
        raise MotionFileError(path, f"{len(names)} body names for {arrays['body_pos_w'].shape[1]} bodies", _HINT)
    name = str(data["name"]) if "name" in data.files else path.stem
    return ReferenceClip(name=name, fps=float(data["fps"]), body_names=names, **arrays)
