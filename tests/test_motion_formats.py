"""Motion-file readers, bad-input errors and resampling."""

from __future__ import annotations

import math
import pickle

import joblib
import numpy as np
import pytest
import torch

from rgmt.math.quaternion import quat_error_magnitude, quat_from_axis_angle, quat_mul, quat_conjugate, quat_log
from rgmt.motion.clip import MotionFormatError, RawMotion
from rgmt.motion.formats import READERS, detect_format, read_motion_file, register_reader
from rgmt.motion.resample import resample
from rgmt.robot.g1 import BODY_NAMES, JOINT_NAMES, WRIST_JOINT_INDICES

# file -> (format, frames, fps, padded)
REAL_FILES = {
    "walk1_subject1.csv": ("lafan_csv", 7840, 30.0, ()),
    "dance1_subject2.csv": ("lafan_csv", 3945, 30.0, ()),
    "srb_ik_jump.npz": ("mjlab_npz", 263, 50.0, ()),
    "sub3_largebox_003_mj.npz": ("holosoma_npz", 325, 50.0, ()),
    "crouchwalk_stand.pkl": ("gmr_pkl", 227, 29.933774834437088, WRIST_JOINT_INDICES),
    "Horse-stance_punch.pkl": ("phc_joblib", 200, 30.0, WRIST_JOINT_INDICES),
}


# ------------------------------------------------------------------------------------------------
# Real files
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("fname", sorted(REAL_FILES))
def test_real_file_loads(shared_motions, fname):
    fmt, frames, fps, padded = REAL_FILES[fname]
    path = shared_motions / fname
    assert detect_format(path) == fmt
    motions = read_motion_file(path)
    assert len(motions) == 1
    m = motions[0]
    assert m.source_format == fmt
    assert m.source_path == str(path)
    assert m.num_frames == frames
    assert m.fps == pytest.approx(fps, abs=1e-9)
    assert m.padded_joints == tuple(padded)
    assert m.root_pos.shape == (frames, 3) and m.root_quat.shape == (frames, 4) and m.joint_pos.shape == (frames, 29)
    for t in (m.root_pos, m.root_quat, m.joint_pos):
        assert t.dtype == torch.float64
        assert torch.isfinite(t).all()
    assert torch.allclose(m.root_quat.norm(dim=-1), torch.ones(frames, dtype=torch.float64), atol=1e-12)
    # sign-continuous
    assert ((m.root_quat[1:] * m.root_quat[:-1]).sum(-1) >= 0).all()
    if padded:
        assert (m.joint_pos[:, list(padded)] == 0).all()
        assert m.meta["source_dof"] == 23
    assert m.joint_pos.abs().max() < 2 * math.pi


def test_lafan_first_frame_matches_csv(shared_motions):
    path = shared_motions / "walk1_subject1.csv"
    with open(path) as fh:
        first = [float(x) for x in fh.readline().strip().split(",")]
    m = read_motion_file(path)[0]
    assert m.meta.get("fps_assumed") is True
    assert torch.allclose(m.root_pos[0], torch.tensor(first[0:3], dtype=torch.float64), atol=1e-12)
    x, y, z, w = first[3:7]
    q = torch.tensor([w, x, y, z], dtype=torch.float64)
    q = q / q.norm()
    assert torch.allclose(m.root_quat[0], q, atol=1e-12)
    assert torch.allclose(m.joint_pos[0], torch.tensor(first[7:], dtype=torch.float64), atol=1e-12)


def test_lafan_fps_override(shared_motions):
    path = shared_motions / "walk1_subject1.csv"
    m = read_motion_file(path, fps=60)[0]
    assert m.fps == 60.0 and "fps_assumed" not in m.meta


def test_mjlab_root_is_pelvis_body(shared_motions):
    path = shared_motions / "srb_ik_jump.npz"
    d = np.load(path)
    m = read_motion_file(path)[0]
    assert m.meta["body_names_assumed"] is True
    assert m.stored_body_names == BODY_NAMES
    assert m.stored_body_pos.shape == (263, 30, 3)
    assert np.allclose(m.root_pos.numpy(), d["body_pos_w"][:, 0])
    assert np.allclose(m.joint_pos.numpy(), d["joint_pos"])


def test_holosoma_bodies_by_name(shared_motions):
    path = shared_motions / "sub3_largebox_003_mj.npz"
    d = np.load(path)
    m = read_motion_file(path)[0]
    names = list(d["body_names"])
    assert m.stored_body_names == BODY_NAMES
    for k in (0, 7, len(BODY_NAMES) - 1):
        assert np.allclose(m.stored_body_pos[:, k].numpy(), d["body_pos_w"][:, names.index(BODY_NAMES[k])])
    assert np.allclose(m.root_pos.numpy(), d["joint_pos"][:, :3])
    assert np.allclose(m.joint_pos.numpy(), d["joint_pos"][:, 7:])
    assert "world" in m.meta["extra_bodies_ignored"]


def test_gmr_quaternion_renormalisation_recorded(shared_motions):
    m = read_motion_file(shared_motions / "crouchwalk_stand.pkl")[0]
    # This file stores root_rot with norms ~0.95-0.99; we renormalise and say so.
    info = m.meta["root_quat_renormalised"]
    assert info["norm_min"] < 0.99


# ------------------------------------------------------------------------------------------------
# Synthetic files: helpers
# ------------------------------------------------------------------------------------------------
def _csv_rows(T=5):
    rng = np.random.default_rng(0)
    rows = np.zeros((T, 36))
    rows[:, 2] = 0.79
    rows[:, 6] = 1.0  # w (xyzw order)
    rows[:, 7:] = rng.uniform(-0.5, 0.5, (T, 29))
    return rows


def _write_csv(path, rows, newline="\n"):
    path.write_text(newline.join(",".join(f"{v:.6f}" for v in r) for r in rows) + newline)
    return path


def _mjlab_dict(T=6, nb=30):
    rng = np.random.default_rng(1)
    q = np.zeros((T, nb, 4))
    q[..., 0] = 1.0
    return {
        "fps": np.array([50.0]),
        "joint_pos": rng.uniform(-0.5, 0.5, (T, 29)),
        "joint_vel": np.zeros((T, 29)),
        "body_pos_w": rng.normal(size=(T, nb, 3)),
        "body_quat_w": q,
        "body_lin_vel_w": np.zeros((T, nb, 3)),
        "body_ang_vel_w": np.zeros((T, nb, 3)),
    }


def _gmr_dict(T=6, dof=23):
    rng = np.random.default_rng(2)
    return {
        "fps": 30.0,
        "root_pos": rng.normal(size=(T, 3)),
        "root_rot": np.tile([0.0, 0.0, 0.0, 1.0], (T, 1)),
        "dof_pos": rng.uniform(-0.5, 0.5, (T, dof)),
    }


def _phc_clip(T=6, dof_shape=None):
    rng = np.random.default_rng(3)
    return {
        "root_trans_offset": rng.normal(size=(T, 3)),
        "root_rot": np.tile([0.0, 0.0, 0.0, 1.0], (T, 1)),
        "dof": rng.uniform(-0.5, 0.5, dof_shape or (T, 23)),
        "fps": 30,
    }


def _raises(path, *needles, **kw):
    with pytest.raises(MotionFormatError) as ei:
        read_motion_file(path, **kw)
    msg = str(ei.value)
    assert path.name in msg, msg
    for n in needles:
        assert n.lower() in msg.lower(), msg
    return msg


# ------------------------------------------------------------------------------------------------
# Synthetic files that load
# ------------------------------------------------------------------------------------------------
def test_csv_crlf_and_blank_lines(tmp_path):
    rows = _csv_rows()
    p = _write_csv(tmp_path / "crlf.csv", rows, newline="\r\n")
    p.write_bytes(p.read_bytes() + b"\r\n")
    m = read_motion_file(p)[0]
    assert m.num_frames == 5
    assert np.allclose(m.joint_pos.numpy(), rows[:, 7:], atol=1e-6)


def test_csv_quaternion_sign_made_continuous(tmp_path):
    rows = _csv_rows(4)
    rows[2, 3:7] *= -1  # same rotation, flipped sign
    m = read_motion_file(_write_csv(tmp_path / "flip.csv", rows))[0]
    assert torch.allclose(m.root_quat, m.root_quat[:1].expand(4, 4))


def test_phc_multi_clip_and_trailing_singleton(tmp_path):
    p = tmp_path / "multi.pkl"
    joblib.dump({"a": _phc_clip(), "/some/dir/b": _phc_clip(T=7, dof_shape=(7, 23, 1))}, p)
    ms = read_motion_file(p)
    assert [m.name for m in ms] == ["multi/a", "multi/b"]
    assert ms[1].meta["clip_key"] == "/some/dir/b"
    assert ms[1].num_frames == 7 and ms[1].padded_joints == WRIST_JOINT_INDICES
    assert all(m.source_format == "phc_joblib" for m in ms)


def test_plain_pickle_gmr_29dof(tmp_path):
    p = tmp_path / "g29.pickle"
    with open(p, "wb") as fh:
        pickle.dump(_gmr_dict(dof=29), fh)
    m = read_motion_file(p)[0]
    assert m.source_format == "gmr_pkl" and m.padded_joints == ()


def test_mjlab_with_names_reorders(tmp_path):
    d = _mjlab_dict(nb=32)
    perm = np.random.default_rng(4).permutation(29)
    jn = np.array(JOINT_NAMES)[perm]
    d["joint_pos"] = d["joint_pos"][:, perm]
    bn = ["extra_a"] + list(BODY_NAMES[::-1]) + ["extra_b"]
    d["joint_names"], d["body_names"] = jn, np.array(bn)
    p = tmp_path / "named.npz"
    np.savez(p, **d)
    m = read_motion_file(p)[0]
    assert m.stored_body_names == BODY_NAMES
    inv = np.argsort(perm)
    assert np.allclose(m.joint_pos.numpy(), d["joint_pos"][:, inv])
    assert np.allclose(m.root_pos.numpy(), d["body_pos_w"][:, bn.index("pelvis")])
    assert np.allclose(m.stored_body_pos[:, 3].numpy(), d["body_pos_w"][:, bn.index(BODY_NAMES[3])])


def test_forced_format_and_custom_reader(tmp_path):
    p = _write_csv(tmp_path / "x.txt", _csv_rows())
    assert read_motion_file(p, format="lafan_csv")[0].num_frames == 5
    calls = []

    def my_reader(path, fps=None):
        calls.append(path)
        return READERS["lafan_csv"](path, fps=fps)

    register_reader("my_fmt", my_reader, extensions=(".mycsv",))
    try:
        q = _write_csv(tmp_path / "y.mycsv", _csv_rows())
        assert read_motion_file(q)[0].num_frames == 5 and calls
    finally:
        READERS.pop("my_fmt")
        from rgmt.motion import formats

        formats._USER_EXTENSIONS.pop(".mycsv")


# ------------------------------------------------------------------------------------------------
# Bad files
# ------------------------------------------------------------------------------------------------
def test_csv_wrong_column_count(tmp_path):
    rows = _csv_rows()
    p = _write_csv(tmp_path / "cols.csv", rows)
    lines = p.read_text().splitlines()
    lines[2] = ",".join(lines[2].split(",")[:35])
    p.write_text("\n".join(lines) + "\n")
    _raises(p, "expected 36", "got 35", "line 3")
    q = _write_csv(tmp_path / "cols30.csv", rows[:, :30])
    _raises(q, "expected 36", "got 30")


def test_csv_nan_cell(tmp_path):
    p = tmp_path / "nan.csv"
    rows = _csv_rows()
    lines = [",".join(f"{v:.6f}" for v in r) for r in rows]
    cells = lines[3].split(",")
    cells[10] = "nan"
    lines[3] = ",".join(cells)
    p.write_text("\n".join(lines) + "\n")
    msg = _raises(p, "non-finite", "frame 3", "column 11", JOINT_NAMES[3])
    assert "line 4" in msg


def test_csv_non_numeric_and_header(tmp_path):
    p = _write_csv(tmp_path / "txt.csv", _csv_rows())
    lines = p.read_text().splitlines()
    cells = lines[1].split(",")
    cells[0] = "abc"
    lines[1] = ",".join(cells)
    p.write_text("\n".join(lines) + "\n")
    _raises(p, "line 2", "column 1", "non-numeric", "abc")
    h = tmp_path / "hdr.csv"
    h.write_text(",".join(["c"] * 36) + "\n" + _write_csv(tmp_path / "tmp.csv", _csv_rows()).read_text())
    _raises(h, "line 1", "header")


def test_csv_single_frame_and_empty(tmp_path):
    _raises(_write_csv(tmp_path / "one.csv", _csv_rows(1)), "at least 2")
    e = tmp_path / "empty.csv"
    e.write_text("")
    _raises(e, "empty")


def test_csv_zero_norm_quaternion(tmp_path):
    rows = _csv_rows()
    rows[2, 3:7] = 0.0
    _raises(_write_csv(tmp_path / "zq.csv", rows), "zero-norm", "frame(s) 2")


def test_non_positive_fps(tmp_path):
    p = _write_csv(tmp_path / "f.csv", _csv_rows())
    _raises(p, "positive", fps=0)
    q = tmp_path / "g.pkl"
    d = _gmr_dict()
    d["fps"] = -30.0
    joblib.dump(d, q)
    _raises(q, "fps", "positive")


def test_truncated_pickle(tmp_path):
    p = tmp_path / "trunc.pkl"
    joblib.dump(_gmr_dict(T=50), p)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    _raises(p, "truncated or corrupt pickle")


def test_corrupt_npz(tmp_path):
    p = tmp_path / "bad.npz"
    np.savez(p, **_mjlab_dict())
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 3])
    _raises(p, "corrupt")


def test_unknown_joint_names_npz(tmp_path):
    d = _mjlab_dict()
    names = list(JOINT_NAMES)
    names[4] = "left_ankle_pitch"
    names[20] = "my_wrist"
    d["joint_names"] = np.array(names)
    p = tmp_path / "jn.npz"
    np.savez(p, **d)
    _raises(p, "unknown joint name", "left_ankle_pitch", "my_wrist")


def test_unknown_joint_names_holosoma(tmp_path):
    T = 5
    qpos = np.zeros((T, 36))
    qpos[:, 3] = 1.0
    names = list(JOINT_NAMES)
    names[0] = "hip"
    p = tmp_path / "holo.npz"
    np.savez(p, fps=np.array([50]), joint_pos=qpos, joint_names=np.array(names))
    assert detect_format(p) == "holosoma_npz"
    _raises(p, "unknown joint name", "hip")


def test_wrong_dof(tmp_path):
    p = tmp_path / "dof25.pkl"
    joblib.dump(_gmr_dict(dof=25), p)
    _raises(p, "25 DoF", "23", "29")
    q = tmp_path / "phc25.pkl"
    joblib.dump({"clip": _phc_clip(dof_shape=(6, 25))}, q)
    _raises(q, "25 DoF", "clip")
    r = tmp_path / "mj25.npz"
    d = _mjlab_dict()
    d["joint_pos"] = d["joint_pos"][:, :25]
    np.savez(r, **d)
    _raises(r, "25 DoF")


def test_missing_keys(tmp_path):
    p = tmp_path / "nokey.pkl"
    d = _gmr_dict()
    del d["fps"]
    del d["root_rot"]
    joblib.dump(d, p)
    _raises(p, "missing", "fps", "root_rot")
    q = tmp_path / "nokey.npz"
    d = _mjlab_dict()
    del d["body_quat_w"]
    np.savez(q, **d)
    _raises(q, "missing", "body_quat_w")
    r = tmp_path / "phcnokey.pkl"
    c = _phc_clip()
    del c["root_rot"]
    joblib.dump({"c0": c}, r)
    _raises(r, "missing", "root_rot", "c0")


def test_nan_in_pickle_reports_frame(tmp_path):
    p = tmp_path / "nanpk.pkl"
    d = _gmr_dict()
    d["dof_pos"][4, 7] = np.inf
    joblib.dump(d, p)
    _raises(p, "non-finite", "dof_pos", "frame 4", "column 7")


def test_npz_without_names_needs_30_bodies(tmp_path):
    p = tmp_path / "b31.npz"
    np.savez(p, **_mjlab_dict(nb=31))
    _raises(p, "31 bodies", "body_names")


def test_npz_names_without_pelvis(tmp_path):
    d = _mjlab_dict()
    d["body_names"] = np.array(["base"] + list(BODY_NAMES[1:]))
    p = tmp_path / "nopelvis.npz"
    np.savez(p, **d)
    _raises(p, "pelvis")


def test_unknown_extension_and_unknown_pickle(tmp_path):
    p = tmp_path / "m.bvh"
    p.write_text("HIERARCHY\n")
    _raises(p, "unknown extension", ".bvh")
    q = tmp_path / "other.pkl"
    joblib.dump({"foo": 1, "bar": 2}, q)
    _raises(q, "neither", "foo")
    _raises(tmp_path / "missing.csv", "not found")
    _raises(p, "unknown format", format="nope")


# ------------------------------------------------------------------------------------------------
# Resampling
# ------------------------------------------------------------------------------------------------
def _synthetic(T, fps, root_quat=None, stored=False):
    t = torch.arange(T, dtype=torch.float64) / fps
    root_pos = torch.stack([torch.sin(math.pi * t), torch.cos(0.7 * t), 0.8 + 0.1 * torch.sin(2 * t)], -1)
    joint_pos = torch.sin(math.pi * t[:, None] * (0.3 + 0.02 * torch.arange(29, dtype=torch.float64)) + 0.1)
    if root_quat is None:
        root_quat = quat_from_axis_angle(torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(T, 3), 0.5 * torch.sin(t))
    return RawMotion(
        name="syn",
        source_format="test",
        source_path="syn",
        fps=fps,
        root_pos=root_pos,
        root_quat=root_quat,
        joint_pos=joint_pos,
        stored_body_pos=root_pos[:, None, :].repeat(1, 2, 1) if stored else None,
    )


def test_resample_round_trip():
    raw = _synthetic(61, 30.0, stored=True)
    up = resample(raw, 50.0)
    assert up.num_frames == 101 and up.fps == 50.0
    assert up.meta["source_fps"] == 30.0
    assert up.stored_body_pos.shape == (101, 2, 3)
    back = resample(up, 30.0)
    assert back.num_frames == 61 and back.meta["source_fps"] == 30.0
    assert torch.allclose(back.root_pos, raw.root_pos, atol=3e-3)
    assert torch.allclose(back.joint_pos, raw.joint_pos, atol=3e-3)
    assert quat_error_magnitude(back.root_quat, raw.root_quat).max() < 3e-3
    # sample points that coincide with source frames are exact
    assert torch.allclose(up.joint_pos[::5], raw.joint_pos[::3], atol=1e-12)


def test_resample_never_extrapolates():
    raw = _synthetic(10, 30.0)  # duration 0.3 s
    out = resample(raw, 50.0)  # t = 0, 0.02, ..., 0.3 -> 16 frames
    assert out.num_frames == 16
    assert torch.allclose(out.root_pos[-1], raw.root_pos[-1], atol=1e-12)
    out = resample(_synthetic(11, 30.0), 50.0)  # duration 1/3 s -> last at 0.32 s
    assert out.num_frames == 17


def test_slerp_midpoint_exact():
    z = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    q0 = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=torch.float64)
    q1 = quat_from_axis_angle(z, torch.tensor(math.pi / 2, dtype=torch.float64))
    raw = _synthetic(2, 1.0, root_quat=torch.stack([q0, -q1]))  # sign flip: same rotation
    out = resample(raw, 2.0)
    assert out.num_frames == 3
    expect = quat_from_axis_angle(z, torch.tensor(math.pi / 4, dtype=torch.float64))
    assert torch.allclose(out.root_quat[1], expect, atol=1e-12) or torch.allclose(out.root_quat[1], -expect, atol=1e-12)
    assert torch.allclose(out.root_quat.norm(dim=-1), torch.ones(3, dtype=torch.float64), atol=1e-12)


def test_constant_spin_stays_constant_rate():
    omega = 6.0  # rad/s: 0.2 rad per 30 Hz frame, large enough that lerp+normalise would be visibly off
    T = 31
    t = torch.arange(T, dtype=torch.float64) / 30.0
    axis = torch.nn.functional.normalize(torch.tensor([0.3, -0.5, 1.0], dtype=torch.float64), dim=0)
    q = quat_from_axis_angle(axis.expand(T, 3), omega * t)
    out = resample(_synthetic(T, 30.0, root_quat=q), 50.0)
    rel = quat_mul(quat_conjugate(out.root_quat[:-1]), out.root_quat[1:])
    rv = quat_log(rel)
    assert torch.allclose(rv, (axis * omega / 50.0).expand_as(rv), atol=1e-9)


def test_same_fps_identity():
    raw = _synthetic(20, 50.0, stored=True)
    out = resample(raw, 50.0 + 1e-8)
    assert out is not raw and out.fps == raw.fps
    for a, b in ((out.root_pos, raw.root_pos), (out.root_quat, raw.root_quat), (out.joint_pos, raw.joint_pos), (out.stored_body_pos, raw.stored_body_pos)):
        assert torch.equal(a, b) and a.data_ptr() != b.data_ptr()
    assert out.meta["source_fps"] == 50.0


def test_resample_real_23dof_keeps_padding_zero(shared_motions):
    m = read_motion_file(shared_motions / "crouchwalk_stand.pkl")[0]
    out = resample(m, 50.0)
    assert out.padded_joints == WRIST_JOINT_INDICES
    assert (out.joint_pos[:, list(WRIST_JOINT_INDICES)] == 0).all()
    assert out.num_frames == math.floor((m.num_frames - 1) / m.fps * 50.0 + 1e-9) + 1
