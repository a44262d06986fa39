"""GMR-style motion pickle (General Motion Retargeting; also GMT's assets).

One dict per file: ``fps`` (float), ``root_pos`` [T, 3], ``root_rot`` [T, 4] quaternion **x y z w**,
``dof_pos`` [T, 29] or [T, 23] (G1 order without the six wrist joints), and optionally
``local_body_pos`` [T, K, 3] and ``link_body_list`` [K] (not used: positions in the root frame of
another model's bodies). 23-DoF data is padded with zeros at
:data:`~rgmt.robot.g1.WRIST_JOINT_INDICES`, recorded in ``padded_joints``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rgmt.motion.clip import RawMotion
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

__all__ = ["read_gmr_pickle", "is_gmr_object"]

SOURCE_FORMAT = "gmr_pkl"
REQUIRED_KEYS = ("fps", "root_pos", "root_rot", "dof_pos")


def is_gmr_object(obj: Any) -> bool:
    return isinstance(obj, dict) and "root_pos" in obj and "dof_pos" in obj


def gmr_from_object(path: str | Path, obj: Any, fps: float | None = None) -> list[RawMotion]:
    path = Path(path)
    if not isinstance(obj, dict):
        raise fail(path, f"expected a GMR dict at the top level, got {type(obj).__name__}")
    require_keys(path, obj, [k for k in REQUIRED_KEYS if not (k == "fps" and fps is not None)])
    fps_val, meta = resolve_fps(path, obj.get("fps"), fps)
    root_pos = as_array(path, obj["root_pos"], "root_pos")
    root_rot = as_array(path, obj["root_rot"], "root_rot")
    dof = as_array(path, obj["dof_pos"], "dof_pos")
    check_shape(path, root_pos, "root_pos", (None, 3))
    check_shape(path, root_rot, "root_rot", (None, 4))
    joint_pos, padded = joints_to_29(path, dof, "dof_pos")
    check_frames(path, {"root_pos": root_pos, "root_rot": root_rot, "dof_pos": joint_pos})
    check_finite(path, root_pos, "root_pos", ("x", "y", "z"))
    check_finite(path, root_rot, "root_rot", ("x", "y", "z", "w"))
    dof2 = dof.reshape(dof.shape[0], -1)
    check_finite(path, dof2, "dof_pos", dof_column_names(dof2.shape[1]))
    root_quat, qmeta = quat_to_wxyz_tensor(path, root_rot, "root_rot", order="xyzw")
    meta.update(qmeta)
    extra = sorted(str(k) for k in obj.keys() if k not in REQUIRED_KEYS)
    if extra:
        meta["unused_keys"] = tuple(extra)
    return [
        make_raw(
            path=path,
            name=path.stem,
            source_format=SOURCE_FORMAT,
            fps=fps_val,
            root_pos=root_pos,
            root_quat=root_quat,
            joint_pos=joint_pos,
            padded_joints=padded,
            meta=meta,
        )
    ]


def read_gmr_pickle(path: str | Path, fps: float | None = None) -> list[RawMotion]:
    return gmr_from_object(path, load_pickle_any(path), fps)
