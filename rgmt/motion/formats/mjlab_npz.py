"""BeyondMimic / mjlab motion NPZ.

Arrays: ``fps`` [1], ``joint_pos`` [T, 29] (rad), ``joint_vel`` [T, 29], ``body_pos_w`` [T, B, 3],
``body_quat_w`` [T, B, 4] (wxyz), ``body_lin_vel_w``, ``body_ang_vel_w``; optionally
``joint_names`` and ``body_names``. The root pose is the pelvis body's world pose.

- With ``joint_names`` the columns are reordered by name (unknown names are an error; a file
  lacking exactly the six wrist joints is padded, and that is recorded in ``padded_joints``).
- With ``body_names`` the pelvis is found by name and the rgmt bodies present are kept, in
  :data:`~rgmt.robot.g1.BODY_NAMES` order, as ``stored_body_pos``/``stored_body_names``.
- Without ``body_names`` the file must hold exactly rgmt's 30 bodies, assumed in BODY_NAMES order
  (body 0 = pelvis); ``meta["body_names_assumed"]`` is set so the pipeline can confirm the order
  by forward kinematics against ``stored_body_pos``.
"""

from __future__ import annotations

from pathlib import Path

from rgmt.motion.clip import RawMotion
from rgmt.motion.formats._common import (
    as_array,
    check_finite,
    check_frames,
    check_shape,
    decode_names,
    dof_column_names,
    fail,
    joints_to_29,
    load_npz,
    make_raw,
    map_joint_names,
    npz_bodies,
    quat_to_wxyz_tensor,
    reorder_joints,
    require_keys,
    resolve_fps,
)

__all__ = ["read_mjlab_npz"]

SOURCE_FORMAT = "mjlab_npz"


def read_mjlab_npz(path: str | Path, fps: float | None = None) -> list[RawMotion]:
    path = Path(path)
    data = load_npz(path)
    required = ["joint_pos", "body_pos_w", "body_quat_w"] + (["fps"] if fps is None else [])
    require_keys(path, data, required)
    fps_val, meta = resolve_fps(path, data.get("fps"), fps)

    jp = as_array(path, data["joint_pos"], "joint_pos")
    if jp.ndim != 2:
        raise fail(path, f"field 'joint_pos' has shape {tuple(jp.shape)}, expected (T, 29)")
    if "joint_names" in data:
        names = decode_names(path, data["joint_names"], "joint_names")
        if len(names) != jp.shape[1]:
            raise fail(path, f"'joint_names' has {len(names)} names but 'joint_pos' has {jp.shape[1]} columns")
        check_finite(path, jp, "joint_pos", names)
        cols, padded = map_joint_names(path, names)
        joint_pos = reorder_joints(jp, cols)
        meta["joint_names_stored"] = True
    else:
        check_finite(path, jp, "joint_pos", dof_column_names(jp.shape[1]))
        joint_pos, padded = joints_to_29(path, jp, "joint_pos")

    bodies = npz_bodies(path, data, need_quat=True)
    meta.update(bodies["meta"])
    quat = bodies["quat"]
    pelvis = bodies["pelvis"]
    root_pos = bodies["all_pos"][:, pelvis]
    root_q = quat[:, pelvis]
    check_shape(path, root_q, "body_quat_w[:, pelvis]", (None, 4))
    check_finite(path, root_q, "body_quat_w (pelvis)", ("w", "x", "y", "z"))
    check_frames(path, {"joint_pos": joint_pos, "body_pos_w": root_pos, "body_quat_w": root_q})
    root_quat, qmeta = quat_to_wxyz_tensor(path, root_q, "body_quat_w (pelvis)", order="wxyz")
    meta.update(qmeta)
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
            stored_body_pos=bodies["pos"],
            stored_body_names=bodies["names"],
            meta=meta,
        )
    ]
