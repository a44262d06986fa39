"""holosoma motion NPZ (amazon-far/holosoma whole-body-tracking data).

Arrays: ``fps`` [1]; ``joint_pos`` [T, 36] = the full MuJoCo qpos (root x y z, root quaternion
**w x y z**, 29 joint angles); ``joint_vel`` [T, 35] = qvel; ``body_pos_w``/``body_quat_w``/
``body_lin_vel_w``/``body_ang_vel_w`` [T, 51, .] over holosoma's bodies (world, collision
spheres, hands ... included); ``joint_names`` [29]; ``body_names`` [51].

The root pose comes from qpos. Joints are validated and reordered by ``joint_names``. The bodies
whose names are rgmt bodies are kept, in :data:`~rgmt.robot.g1.BODY_NAMES` order, as
``stored_body_pos``/``stored_body_names`` (the rest are listed in ``meta["extra_bodies_ignored"]``).
"""

from __future__ import annotations

from pathlib import Path

from rgmt.motion.clip import RawMotion
from rgmt.motion.formats._common import (
    as_array,
    check_finite,
    check_frames,
    decode_names,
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
from rgmt.robot.g1 import JOINT_NAMES

__all__ = ["read_holosoma_npz"]

SOURCE_FORMAT = "holosoma_npz"
_QPOS_ROOT = ("root_x", "root_y", "root_z", "quat_w", "quat_x", "quat_y", "quat_z")


def read_holosoma_npz(path: str | Path, fps: float | None = None) -> list[RawMotion]:
    path = Path(path)
    data = load_npz(path)
    require_keys(path, data, ["joint_pos"] + (["fps"] if fps is None else []))
    fps_val, meta = resolve_fps(path, data.get("fps"), fps)

    qpos = as_array(path, data["joint_pos"], "joint_pos")
    if qpos.ndim != 2 or qpos.shape[1] < 8:
        raise fail(path, f"field 'joint_pos' has shape {tuple(qpos.shape)}, expected (T, 36) = qpos [xyz, quat wxyz, 29 joints]")
    if "joint_names" in data:
        names = decode_names(path, data["joint_names"], "joint_names")
        if len(names) + 7 != qpos.shape[1]:
            raise fail(path, f"'joint_names' has {len(names)} names but 'joint_pos' (qpos) has {qpos.shape[1]} columns; expected {len(names) + 7}")
        check_finite(path, qpos, "joint_pos", _QPOS_ROOT + tuple(names))
        cols, padded = map_joint_names(path, names)
        joint_pos = reorder_joints(qpos[:, 7:], cols)
        meta["joint_names_stored"] = True
    else:
        nj = qpos.shape[1] - 7
        check_finite(path, qpos, "joint_pos", _QPOS_ROOT + (JOINT_NAMES if nj == len(JOINT_NAMES) else ()))
        joint_pos, padded = joints_to_29(path, qpos[:, 7:], "joint_pos[:, 7:]")
        meta["joint_names_assumed"] = True

    stored_pos = stored_names = None
    if "body_pos_w" in data:
        bodies = npz_bodies(path, data, need_quat=False)
        meta.update(bodies["meta"])
        stored_pos, stored_names = bodies["pos"], bodies["names"]
        check_frames(path, {"joint_pos": qpos, "body_pos_w": stored_pos})
    else:
        meta["no_stored_bodies"] = True
    check_frames(path, {"joint_pos": qpos})
    root_quat, qmeta = quat_to_wxyz_tensor(path, qpos[:, 3:7], "joint_pos[:, 3:7] (root quaternion)", order="wxyz")
    meta.update(qmeta)
    return [
        make_raw(
            path=path,
            name=path.stem,
            source_format=SOURCE_FORMAT,
            fps=fps_val,
            root_pos=qpos[:, 0:3],
            root_quat=root_quat,
            joint_pos=joint_pos,
            padded_joints=padded,
            stored_body_pos=stored_pos,
            stored_body_names=stored_names,
            meta=meta,
        )
    ]
