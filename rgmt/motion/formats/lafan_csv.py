"""LAFAN1-G1 CSV (Unitree / BeyondMimic retargets of LAFAN1).

No header, one frame per line, 36 comma-separated numbers: root position x y z (m), root
quaternion **x y z w**, then the 29 joint angles (rad) in :data:`rgmt.robot.g1.JOINT_NAMES` order.
The file stores no frame rate; the dataset is 30 fps, which is assumed (and recorded as
``meta["fps_assumed"]``) unless ``fps=`` is given. CRLF line endings and blank lines are accepted.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from rgmt.motion.clip import RawMotion
from rgmt.motion.formats._common import check_readable, fail, make_raw, quat_to_wxyz_tensor, resolve_fps
from rgmt.robot.g1 import JOINT_NAMES

__all__ = ["read_lafan_csv", "write_lafan_csv", "LAFAN_FPS", "LAFAN_COLUMNS"]

SOURCE_FORMAT = "lafan_csv"
LAFAN_FPS = 30.0
LAFAN_COLUMNS: tuple[str, ...] = ("root_x", "root_y", "root_z", "quat_x", "quat_y", "quat_z", "quat_w") + JOINT_NAMES
_NCOL = len(LAFAN_COLUMNS)  # 36
# What to do about a CSV that is not laid out as one: the layout, in one line.
LAYOUT_HINT = (f"a LAFAN1-G1 CSV has {_NCOL} comma-separated numbers per line and no header: "
               "root x y z, root quaternion x y z w, the 29 joint angles")


def _data_lines(text: str):
    """(line number, stripped line) of every non-blank, non-comment line."""
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if s and not s.startswith("#"):
            yield lineno, s


def _diagnose(path: Path) -> None:
    """Slow path, only after the fast parser failed: find and report the first offending line."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise fail(path, f"not a text CSV file (undecodable byte at offset {exc.start})", LAYOUT_HINT) from None
    for lineno, s in _data_lines(text):
        cells = s.split(",")
        if len(cells) != _NCOL:
            raise fail(path, f"line {lineno}: expected {_NCOL} columns, got {len(cells)}", LAYOUT_HINT)
        for j, c in enumerate(cells):
            try:
                float(c)
            except ValueError:
                hint = " (the format has no header line)" if lineno == 1 else ""
                raise fail(path, f"line {lineno}, column {j + 1} ({LAFAN_COLUMNS[j]}): non-numeric cell {c.strip()!r}{hint}",
                           LAYOUT_HINT) from None


def _line_of_row(path: Path, row: int) -> int:
    text = path.read_text(encoding="utf-8")
    for k, (lineno, _) in enumerate(_data_lines(text)):
        if k == row:
            return lineno
    return -1


def read_lafan_csv(path: str | Path, fps: float | None = None) -> list[RawMotion]:
    path = Path(path)
    check_readable(path)
    fps_val, meta = resolve_fps(path, None, fps, default=LAFAN_FPS)
    try:
        with warnings.catch_warnings():  # an empty file warns; it is reported as an error below
            warnings.simplefilter("ignore", UserWarning)
            data = np.loadtxt(path, delimiter=",", dtype=np.float64, ndmin=2, comments="#")
    except (ValueError, UnicodeDecodeError):
        _diagnose(path)
        raise fail(path, "could not parse the CSV", LAYOUT_HINT) from None  # _diagnose found nothing specific
    if data.size == 0:
        raise fail(path, "no data rows (empty file)")
    if data.shape[1] != _NCOL:
        _diagnose(path)
        raise fail(path, f"expected {_NCOL} columns, got {data.shape[1]}", LAYOUT_HINT)
    if data.shape[0] < 2:
        raise fail(path, f"only {data.shape[0]} frame(s); a motion needs at least 2")
    bad = ~np.isfinite(data)
    if bad.any():
        row, col = (int(i) for i in np.argwhere(bad)[0])
        lineno = _line_of_row(path, row)
        raise fail(
            path,
            f"non-finite value {float(data[row, col])} at frame {row} (line {lineno}), column {col + 1} ({LAFAN_COLUMNS[col]}); "
            f"{int(bad.sum())} non-finite value(s) in total",
        )
    root_quat, qmeta = quat_to_wxyz_tensor(path, data[:, 3:7], "root quaternion (columns 4-7)", order="xyzw")
    meta.update(qmeta)
    return [
        make_raw(
            path=path,
            name=path.stem,
            source_format=SOURCE_FORMAT,
            fps=fps_val,
            root_pos=data[:, 0:3],
            root_quat=root_quat,
            joint_pos=data[:, 7:],
            meta=meta,
        )
    ]


def write_lafan_csv(raw: RawMotion, path: str | Path) -> Path:
    """Write ``raw`` as a LAFAN1-G1 CSV (36 columns, quaternion xyzw). The format stores no frame
    rate and readers assume 30 fps, so a motion at another rate is an error rather than a file
    that would replay at the wrong speed."""
    path = Path(path)
    if abs(raw.fps - LAFAN_FPS) > 1e-9:
        raise ValueError(f"{path}: a LAFAN1-G1 CSV is read at {LAFAN_FPS:g} fps, {raw.name} is at {raw.fps:g} fps; "
                         "resample it first (rgmt.motion.resample)")
    q = raw.root_quat.detach().cpu().double().numpy()
    data = np.concatenate([raw.root_pos.detach().cpu().double().numpy(), q[:, 1:], q[:, :1],
                           raw.joint_pos.detach().cpu().double().numpy()], axis=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, data, delimiter=",", fmt="%.9g")
    return path
