"""Checks and conversions shared by the motion-file readers.

Every problem is raised as :class:`~rgmt.motion.clip.MotionFormatError` naming the file and what is
wrong with it; nothing is repaired silently. What *is* changed on purpose (quaternion
renormalisation, 23→29 DoF padding, an assumed frame rate) is recorded on the ``RawMotion``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch

from rgmt.math.quaternion import quat_make_continuous, xyzw_to_wxyz
from rgmt.motion.clip import MotionFormatError, RawMotion
from rgmt.robot.g1 import BODY_NAMES, DOF23_JOINT_INDICES, JOINT_NAMES, NUM_JOINTS, WRIST_JOINT_INDICES

# A quaternion whose norm is below this is treated as "zero" (no rotation can be recovered from it).
ZERO_QUAT_NORM = 1e-6
# Norm deviations above this are recorded in ``meta`` after renormalising.
QUAT_NORM_RECORD_TOL = 1e-3


def fail(path: str | Path, problem: str, hint: str | None = None) -> MotionFormatError:
    """Build the error (callers ``raise fail(...)`` so the traceback points at the check);
    ``hint`` says what to do (default: :attr:`MotionFileError.default_hint <rgmt.errors.MotionFileError>`)."""
    return MotionFormatError(str(path), problem, hint)


def check_readable(path: str | Path) -> Path:
    """``path`` if it is a readable file, else the error a reader raises for it (never a bare
    OSError from deep inside numpy or joblib): missing, a folder, or no permission."""
    path = Path(path)
    if not path.exists():
        raise fail(path, "file not found", "check the path")
    if path.is_dir():
        raise fail(path, "is a folder, not a motion file", "give a file inside it")
    try:
        with path.open("rb"):
            pass
    except OSError as err:
        raise fail(path, f"cannot be read ({err.strerror or type(err).__name__})", "check its permissions") from None
    return path


def as_array(path: str | Path, value: Any, field: str) -> np.ndarray:
    """A numeric float64 array from a numpy array, list or (CPU/GPU) torch tensor."""
    if torch.is_tensor(value):
        value = value.detach().cpu().numpy()
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged lists and the like
        raise fail(path, f"field '{field}' is not an array ({type(exc).__name__}: {exc})") from None
    if arr.dtype.kind not in "fiub":
        raise fail(path, f"field '{field}' is not numeric (dtype {arr.dtype})")
    return arr.astype(np.float64, copy=False)


def require_keys(path: str | Path, data: Mapping, keys: Sequence[str], where: str = "") -> None:
    missing = [k for k in keys if k not in data]
    if missing:
        loc = f" in {where}" if where else ""
        raise fail(path, f"missing required key(s){loc}: {', '.join(missing)} (present: {', '.join(map(str, data.keys())) or 'none'})")


def check_shape(path: str | Path, arr: np.ndarray, field: str, shape: tuple) -> None:
    """``shape`` entries: an int (exact) or None (any)."""
    ok = arr.ndim == len(shape) and all(s is None or s == a for s, a in zip(shape, arr.shape))
    if not ok:
        want = "(" + ", ".join("T" if i == 0 and s is None else ("*" if s is None else str(s)) for i, s in enumerate(shape)) + ")"
        raise fail(path, f"field '{field}' has shape {tuple(arr.shape)}, expected {want}")


def check_frames(path: str | Path, arrays: Mapping[str, np.ndarray]) -> int:
    """All arrays share the frame count (dim 0) and have at least 2 frames; returns T."""
    counts = {k: int(v.shape[0]) for k, v in arrays.items()}
    if len(set(counts.values())) > 1:
        raise fail(path, "frame counts differ between fields: " + ", ".join(f"{k}={n}" for k, n in counts.items()))
    t = next(iter(counts.values()))
    if t < 2:
        raise fail(path, f"only {t} frame(s); a motion needs at least 2")
    return t


def check_finite(path: str | Path, arr: np.ndarray, field: str, column_names: Sequence[str] | None = None, frame_offset: int = 0) -> None:
    """Raise on the first NaN/inf, naming the frame and column (never fixed silently)."""
    bad = ~np.isfinite(arr)
    if not bad.any():
        return
    idx = np.argwhere(bad)
    first = tuple(int(i) for i in idx[0])
    frame = first[0] + frame_offset
    rest = first[1:]
    where = f"frame {frame}"
    if len(rest) == 1:
        where += f", column {rest[0]}"
        if column_names is not None and rest[0] < len(column_names):
            where += f" ({column_names[rest[0]]})"
    elif len(rest) == 2:
        where += f", body {rest[0]}"
        if column_names is not None and rest[0] < len(column_names):
            where += f" ({column_names[rest[0]]})"
        where += f", component {rest[1]}"
    elif rest:
        where += f", index {rest}"
    n = int(bad.sum())
    raise fail(path, f"non-finite value {float(arr[first])} in '{field}' at {where} ({n} non-finite value(s) in total)")


def parse_fps(path: str | Path, value: Any, field: str = "fps") -> float:
    try:
        arr = as_array(path, value, field).ravel()
    except MotionFormatError:
        raise
    if arr.size != 1:
        raise fail(path, f"'{field}' must be a single number, got {arr.size} values")
    fps = float(arr[0])
    if not math.isfinite(fps) or fps <= 0:
        raise fail(path, f"'{field}' must be positive and finite, got {fps}")
    return fps


def resolve_fps(path: str | Path, stored: Any | None, override: float | None, default: float | None = None) -> tuple[float, dict]:
    """Pick the frame rate: the caller's ``override`` wins, then the file's, then ``default``.

    Returns ``(fps, meta)`` where meta records where the rate came from.
    """
    meta: dict = {}
    stored_fps = parse_fps(path, stored) if stored is not None else None
    if stored_fps is not None:
        meta["stored_fps"] = stored_fps
    if override is not None:
        fps = parse_fps(path, override, "fps argument")
        if stored_fps is not None and abs(stored_fps - fps) > 1e-9:
            meta["fps_overridden"] = True
        return fps, meta
    if stored_fps is not None:
        return stored_fps, meta
    if default is None:
        raise fail(path, "the file stores no frame rate ('fps'); pass fps= explicitly")
    meta["fps_assumed"] = True
    return float(default), meta


def quat_to_wxyz_tensor(path: str | Path, q: np.ndarray, field: str, order: str) -> tuple[torch.Tensor, dict]:
    """[T, 4] quaternions (``order`` 'xyzw' or 'wxyz') → unit, sign-continuous wxyz float64 tensor."""
    norms = np.linalg.norm(q, axis=-1)
    zero = norms < ZERO_QUAT_NORM
    if zero.any():
        frames = np.flatnonzero(zero)
        shown = ", ".join(map(str, frames[:10])) + (" ..." if frames.size > 10 else "")
        raise fail(path, f"zero-norm quaternion in '{field}' at frame(s) {shown} ({frames.size} in total)")
    meta: dict = {}
    dev = float(np.abs(norms - 1.0).max())
    if dev > QUAT_NORM_RECORD_TOL:
        meta["root_quat_renormalised"] = {"field": field, "norm_min": float(norms.min()), "norm_max": float(norms.max())}
    t = torch.from_numpy(np.ascontiguousarray(q / norms[:, None], dtype=np.float64))
    if order == "xyzw":
        t = xyzw_to_wxyz(t)
    elif order != "wxyz":
        raise ValueError(f"unknown quaternion order {order!r}")
    return quat_make_continuous(t, dim=0).contiguous(), meta


def joints_to_29(path: str | Path, dof: np.ndarray, field: str) -> tuple[np.ndarray, tuple[int, ...]]:
    """[T, 29] as is, or [T, 23] (29 minus the wrists) padded with zeros at the wrist joints."""
    if dof.ndim == 3 and dof.shape[2] == 1:
        dof = dof[:, :, 0]
    if dof.ndim != 2:
        raise fail(path, f"field '{field}' has shape {tuple(dof.shape)}, expected (T, 23) or (T, 29)")
    n = dof.shape[1]
    if n == NUM_JOINTS:
        return dof, ()
    if n == len(DOF23_JOINT_INDICES):
        out = np.zeros((dof.shape[0], NUM_JOINTS), dtype=np.float64)
        out[:, list(DOF23_JOINT_INDICES)] = dof
        return out, tuple(WRIST_JOINT_INDICES)
    raise fail(path, f"field '{field}' has {n} DoF; expected 23 (G1 without wrists) or 29")


def dof_column_names(n: int) -> tuple[str, ...] | None:
    """Joint names of the columns of an n-DoF array (29 or 23), else None."""
    if n == NUM_JOINTS:
        return JOINT_NAMES
    if n == len(DOF23_JOINT_INDICES):
        return tuple(JOINT_NAMES[i] for i in DOF23_JOINT_INDICES)
    return None


def decode_names(path: str | Path, value: Any, field: str) -> list[str]:
    arr = np.asarray(value).ravel()
    out = []
    for x in arr.tolist():
        if isinstance(x, bytes):
            x = x.decode("utf-8", errors="replace")
        if not isinstance(x, str):
            raise fail(path, f"'{field}' must hold strings, found {type(x).__name__}")
        out.append(x.strip())
    return out


def map_joint_names(path: str | Path, names: Sequence[str], field: str = "joint_names") -> tuple[np.ndarray, tuple[int, ...]]:
    """Column index of each rgmt joint in the file (``-1`` for padded wrists) and the padded indices.

    Unknown names, duplicates and missing non-wrist joints are errors; a file lacking exactly the six
    wrist joints is accepted and the wrists are padded (recorded by the caller).
    """
    unknown = [n for n in names if n not in JOINT_NAMES]
    if unknown:
        raise fail(path, f"unknown joint name(s) in '{field}': {', '.join(unknown)}")
    dups = sorted({n for n in names if list(names).count(n) > 1})
    if dups:
        raise fail(path, f"duplicate joint name(s) in '{field}': {', '.join(dups)}")
    pos = {n: i for i, n in enumerate(names)}
    missing = [j for j, n in enumerate(JOINT_NAMES) if n not in pos]
    if missing and set(missing) != set(WRIST_JOINT_INDICES):
        raise fail(path, f"joint(s) missing from '{field}': {', '.join(JOINT_NAMES[j] for j in missing)}")
    cols = np.array([pos.get(n, -1) for n in JOINT_NAMES], dtype=np.int64)
    return cols, tuple(missing)


def reorder_joints(dof: np.ndarray, cols: np.ndarray) -> np.ndarray:
    out = np.zeros((dof.shape[0], NUM_JOINTS), dtype=np.float64)
    have = cols >= 0
    out[:, have] = dof[:, cols[have]]
    return out


def map_body_names(path: str | Path, names: Sequence[str], num_bodies: int, field: str = "body_names") -> tuple[list[int], tuple[str, ...], list[str]]:
    """Indices (into the file's bodies) of the rgmt bodies present, their names in BODY_NAMES order,
    and the rgmt bodies absent from the file. The pelvis must be present."""
    if len(names) != num_bodies:
        raise fail(path, f"'{field}' has {len(names)} names but body arrays have {num_bodies} bodies")
    dups = sorted({n for n in names if list(names).count(n) > 1})
    if dups:
        raise fail(path, f"duplicate body name(s) in '{field}': {', '.join(dups)}")
    pos = {n: i for i, n in enumerate(names)}
    if "pelvis" not in pos:
        raise fail(path, f"no body named 'pelvis' in '{field}' (names: {', '.join(names[:8])}{' ...' if len(names) > 8 else ''})")
    idx = [pos[n] for n in BODY_NAMES if n in pos]
    present = tuple(n for n in BODY_NAMES if n in pos)
    absent = [n for n in BODY_NAMES if n not in pos]
    return idx, present, absent


def f64(arr: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(arr, dtype=np.float64))


def make_raw(
    *,
    path: str | Path,
    name: str,
    source_format: str,
    fps: float,
    root_pos: np.ndarray,
    root_quat: torch.Tensor,
    joint_pos: np.ndarray,
    padded_joints: tuple[int, ...] = (),
    stored_body_pos: np.ndarray | None = None,
    stored_body_names: tuple[str, ...] | None = None,
    meta: dict | None = None,
) -> RawMotion:
    meta = dict(meta or {})
    if padded_joints:
        meta.setdefault("source_dof", NUM_JOINTS - len(padded_joints))
    else:
        meta.setdefault("source_dof", NUM_JOINTS)
    return RawMotion(
        name=name,
        source_format=source_format,
        source_path=str(path),
        fps=float(fps),
        root_pos=f64(root_pos),
        root_quat=root_quat.to(torch.float64).contiguous(),
        joint_pos=f64(joint_pos),
        padded_joints=tuple(int(i) for i in padded_joints),
        stored_body_pos=None if stored_body_pos is None else f64(stored_body_pos),
        stored_body_names=stored_body_names,
        meta=meta,
    )


def load_pickle_any(path: str | Path) -> Any:
    """joblib.load, then plain pickle; a truncated/corrupt file raises MotionFormatError."""
    import pickle

    import joblib

    path = Path(path)
    check_readable(path)
    errors = []
    try:
        return joblib.load(path)
    except Exception as exc:  # joblib raises a variety of types for bad files
        errors.append(f"joblib: {type(exc).__name__}: {exc}")
    try:
        with open(path, "rb") as fh:
            return pickle.load(fh)
    except Exception as exc:
        errors.append(f"pickle: {type(exc).__name__}: {exc}")
    raise fail(path, "truncated or corrupt pickle (" + "; ".join(errors) + ")")


def load_npz(path: str | Path) -> dict[str, np.ndarray]:
    """All arrays of an NPZ; string/object arrays of names are allowed, corrupt files are errors."""
    import zipfile

    path = Path(path)
    check_readable(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            keys = list(z.files)
            out = {}
            need_pickle = []
            for k in keys:
                try:
                    out[k] = z[k]
                except ValueError as exc:
                    if "allow_pickle" in str(exc):
                        need_pickle.append(k)
                    else:
                        raise
        if need_pickle:
            # Only object arrays (e.g. lists of names saved without dtype) need the pickle path.
            with np.load(path, allow_pickle=True) as z:
                for k in need_pickle:
                    out[k] = z[k]
    except MotionFormatError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise fail(path, f"truncated or corrupt NPZ ({type(exc).__name__}: {exc})") from None
    except Exception as exc:
        raise fail(path, f"truncated or corrupt NPZ ({type(exc).__name__}: {exc})") from None
    if not out:
        raise fail(path, "NPZ holds no arrays")
    return out


def npz_bodies(path: str | Path, data: Mapping[str, np.ndarray], need_quat: bool) -> dict:
    """The file's body positions mapped to rgmt bodies (BeyondMimic / holosoma NPZ).

    Returns dict with ``pos`` [T, B', 3] (rgmt bodies present, BODY_NAMES order), ``names`` (their
    names), ``pelvis`` (index of the pelvis in the *file's* bodies), ``quat`` (the file's
    body_quat_w, when ``need_quat``) and ``meta``. Without stored names the bodies are assumed to be
    rgmt's 30 in BODY_NAMES order (recorded as ``meta["body_names_assumed"]``; the pipeline checks
    this assumption by forward kinematics).
    """
    keys = ["body_pos_w"] + (["body_quat_w"] if need_quat else [])
    require_keys(path, data, keys)
    pos = as_array(path, data["body_pos_w"], "body_pos_w")
    check_shape(path, pos, "body_pos_w", (None, None, 3))
    quat = None
    if need_quat:
        quat = as_array(path, data["body_quat_w"], "body_quat_w")
        check_shape(path, quat, "body_quat_w", (None, pos.shape[1], 4))
    meta: dict = {}
    nb = pos.shape[1]
    if "body_names" in data:
        names = decode_names(path, data["body_names"], "body_names")
        idx, present, absent = map_body_names(path, names, nb)
        pelvis = names.index("pelvis")
        if absent:
            meta["bodies_not_in_file"] = tuple(absent)
        extra = [n for n in names if n not in BODY_NAMES]
        if extra:
            meta["extra_bodies_ignored"] = tuple(extra)
    else:
        if nb != len(BODY_NAMES):
            raise fail(
                path,
                f"body arrays have {nb} bodies and no 'body_names' are stored; without names only the "
                f"{len(BODY_NAMES)} rgmt bodies in BODY_NAMES order can be read",
            )
        idx, present, pelvis = list(range(nb)), tuple(BODY_NAMES), 0
        meta["body_names_assumed"] = True
    sub = pos[:, idx]
    check_finite(path, sub, "body_pos_w", present)
    return {"pos": sub, "names": present, "pelvis": pelvis, "quat": quat, "meta": meta, "all_pos": pos}
