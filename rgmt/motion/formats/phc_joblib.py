"""PHC / ASAP / PBHC ``motion_lib`` joblib pickle.

A dict ``{clip_key: clip}`` (possibly many clips per file), each clip a dict with
``root_trans_offset`` [T, 3], ``root_rot`` [T, 4] quaternion **x y z w**, ``dof`` [T, 23] (G1 order
without the six wrist joints; some files store [T, 23, 1]) or [T, 29], ``fps``, and optionally
``pose_aa``, ``smpl_joints``, ``contact_mask`` ... (not used). A file whose top level is itself one
clip dict is read as a single clip.

Each clip becomes a ``RawMotion`` named ``<file stem>/<clip>``, where ``<clip>`` is the key, or its
last path component when keys are file paths (as in ASAP exports) and those are unique within the
file; the original key is kept in ``meta["clip_key"]``.
"""

from __future__ import annotations

from pathlib import Path, PurePosixPath
from typing import Any

from rgmt.motion.clip import MotionFormatError, RawMotion
from rgmt.motion.formats._common import (
    as_array,
    check_finite,
    check_frames,
    check_shape,
    dof_column_names,
    fail,
    joints_to_29,
    load_pickle_any,
    make_raw,
    quat_to_wxyz_tensor,
    require_keys,
    resolve_fps,
)

__all__ = ["read_phc_joblib", "is_phc_object"]

SOURCE_FORMAT = "phc_joblib"
REQUIRED_KEYS = ("root_trans_offset", "root_rot", "dof", "fps")
_MARKERS = ("root_trans_offset", "dof")


def _is_clip(d: Any) -> bool:
    return isinstance(d, dict) and any(k in d for k in _MARKERS)


def is_phc_object(obj: Any) -> bool:
    if _is_clip(obj):
        return True
    return isinstance(obj, dict) and len(obj) > 0 and all(_is_clip(v) for v in obj.values())


def _short_names(keys: list[str]) -> list[str]:
    short = []
    for k in keys:
        s = str(k).replace("\\", "/").rstrip("/")
        short.append(PurePosixPath(s).name if "/" in s else s)
    if len(set(short)) != len(short) or any(not s for s in short):
        return [str(k).strip("/") for k in keys]
    return short


def _clip(path: Path, key: str, name: str, d: dict, fps: float | None) -> RawMotion:
    where = f"clip {key!r}"
    if not isinstance(d, dict):
        raise fail(path, f"{where} is a {type(d).__name__}, expected a dict")
    require_keys(path, d, [k for k in REQUIRED_KEYS if not (k == "fps" and fps is not None)], where)

    try:
        fps_val, meta = resolve_fps(path, d.get("fps"), fps)
        root_pos = as_array(path, d["root_trans_offset"], "root_trans_offset")
        root_rot = as_array(path, d["root_rot"], "root_rot")
        dof = as_array(path, d["dof"], "dof")
        check_shape(path, root_pos, "root_trans_offset", (None, 3))
        check_shape(path, root_rot, "root_rot", (None, 4))
        joint_pos, padded = joints_to_29(path, dof, "dof")
        check_frames(path, {"root_trans_offset": root_pos, "root_rot": root_rot, "dof": joint_pos})
        check_finite(path, root_pos, "root_trans_offset", ("x", "y", "z"))
        check_finite(path, root_rot, "root_rot", ("x", "y", "z", "w"))
        dof2 = dof.reshape(dof.shape[0], -1)
        check_finite(path, dof2, "dof", dof_column_names(dof2.shape[1]))
        root_quat, qmeta = quat_to_wxyz_tensor(path, root_rot, "root_rot", order="xyzw")
    except MotionFormatError as exc:  # say which clip of a multi-clip file is bad
        raise fail(path, f"{where}: {exc.problem}") from None
    meta.update(qmeta)
    meta["clip_key"] = key
    extra = sorted(str(k) for k in d.keys() if k not in REQUIRED_KEYS)
    if extra:
        meta["unused_keys"] = tuple(extra)
    return make_raw(
        path=path,
        name=name,
        source_format=SOURCE_FORMAT,
        fps=fps_val,
        root_pos=root_pos,
        root_quat=root_quat,
        joint_pos=joint_pos,
        padded_joints=padded,
        meta=meta,
    )


def phc_from_object(path: str | Path, obj: Any, fps: float | None = None) -> list[RawMotion]:
    path = Path(path)
    if _is_clip(obj):
        return [_clip(path, path.stem, path.stem, obj, fps)]
    if not isinstance(obj, dict) or not obj:
        raise fail(path, f"expected a dict of PHC clips, got {type(obj).__name__}{' (empty)' if isinstance(obj, dict) else ''}")
    keys = list(obj.keys())
    non_clips = [str(k) for k in keys if not _is_clip(obj[k])]
    if non_clips:
        raise fail(path, f"entries that are not PHC clip dicts (need 'root_trans_offset' and 'dof'): {', '.join(non_clips[:10])}")
    names = _short_names([str(k) for k in keys])
    return [_clip(path, str(k), f"{path.stem}/{n}", obj[k], fps) for k, n in zip(keys, names)]


def read_phc_joblib(path: str | Path, fps: float | None = None) -> list[RawMotion]:
    return phc_from_object(path, load_pickle_any(path), fps)
