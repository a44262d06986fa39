"""Frame ranges of motion files: ``walk.csv[2700:3000]`` trains on a slice of a long clip.

A motion path may end in ``[START:END]``: frames of the file at its own rate (the LAFAN1 CSV's
30 fps frame numbers, not the 50 Hz control frames), ``END`` exclusive, either side optional, as
Python slices (negative counts from the end). The slice is taken before resampling, and the clip
is named ``<clip>[START:END]`` so that evaluation tables say which part was tracked. Quote the
argument in a shell (``--motions 'walk1_subject1.csv[2700:3000]'``).
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from rgmt.motion.clip import MotionFormatError, RawMotion

_RANGE = re.compile(r"^(?P<path>.+)\[(?P<start>-?\d*):(?P<end>-?\d*)\]$")


@dataclasses.dataclass(frozen=True)
class MotionSpec:
    """A motion path and an optional frame range (``slice``) of every clip it holds."""

    path: Path
    frames: slice | None = None

    def __str__(self) -> str:
        return str(self.path) if self.frames is None else f"{self.path}[{_fmt(self.frames)}]"


def _fmt(s: slice) -> str:
    return f"{'' if s.start is None else s.start}:{'' if s.stop is None else s.stop}"


def parse_motion_spec(spec: str | Path | MotionSpec) -> MotionSpec:
    """``"a.csv[10:200]"`` → ``MotionSpec(Path("a.csv"), slice(10, 200))``; plain paths pass through.

    A path that exists as written is never parsed (a file may be named ``x[1:2].csv``).
    """
    if isinstance(spec, MotionSpec):
        return spec
    text = str(spec)
    m = _RANGE.match(text)
    if m is None or Path(text).exists():
        return MotionSpec(Path(text))
    to_int = lambda s: int(s) if s not in ("", "-") else None  # noqa: E731
    return MotionSpec(Path(m["path"]), slice(to_int(m["start"]), to_int(m["end"])))


def slice_motion(raw: RawMotion, frames: slice) -> RawMotion:
    """Frames ``frames`` of ``raw`` (source rate); an empty or one-frame range is an error naming the file."""
    start, stop, _ = frames.indices(raw.num_frames)
    if stop - start < 2:
        raise MotionFormatError(
            raw.source_path,
            f"frame range [{_fmt(frames)}] selects {max(0, stop - start)} of the clip's {raw.num_frames} frames "
            f"({raw.name!r}, {raw.fps:g} fps); a clip needs at least 2",
        )
    cut = lambda t: None if t is None else t[start:stop]  # noqa: E731
    meta = dict(raw.meta, source_frames=(start, stop))
    return dataclasses.replace(
        raw, name=f"{raw.name}[{start}:{stop}]", root_pos=cut(raw.root_pos), root_quat=cut(raw.root_quat),
        joint_pos=cut(raw.joint_pos), stored_body_pos=cut(raw.stored_body_pos), meta=meta,
    )
