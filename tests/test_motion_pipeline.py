"""Forward kinematics, velocities on SO(3), the command frame, stored-body checks, the library."""

import math

import mujoco
import numpy as np
import pytest
import torch

from rgmt.math.quaternion import quat_apply, quat_exp, quat_normalize
from rgmt.motion import MotionFormatError, MotionLibrary, RawMotion, build_clip, load_motion, lowest_foot_point
from rgmt.motion.kinematics import ForwardKinematics
from rgmt.robot import g1


@pytest.fixture(scope="module")
def fk():
    return ForwardKinematics(g1.load_model())


def _raw(T=60, fps=50.0, root_pos=None, root_quat=None, joint_pos=None, name="synthetic"):
    dt = torch.float64
    rp = torch.zeros(T, 3, dtype=dt) + torch.tensor([0.0, 0.0, 0.76], dtype=dt) if root_pos is None else root_pos
    rq = torch.tensor([1.0, 0, 0, 0], dtype=dt).repeat(T, 1) if root_quat is None else root_quat
    jp = torch.as_tensor(g1.DEFAULT_JOINT_POS, dtype=dt).repeat(T, 1) if joint_pos is None else joint_pos
    return RawMotion(name, "synthetic", f"<{name}>", fps, rp, rq, jp)


def test_fk_matches_mujoco(fk):
    model = g1.load_model()
    data = mujoco.MjData(model)
    gen = torch.Generator().manual_seed(0)
    T = 16
    rp = torch.randn(T, 3, dtype=torch.float64, generator=gen)
    rq = quat_normalize(torch.randn(T, 4, dtype=torch.float64, generator=gen))
    jp = torch.randn(T, 29, dtype=torch.float64, generator=gen)
    bp, bq = fk(rp, rq, jp)
    assert bp.shape == (T, 30, 3) and bq.shape == (T, 30, 4)
    for t in range(T):
        data.qpos[:] = np.concatenate([rp[t], rq[t], jp[t]])
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(bp[t].numpy(), data.xpos[1:], atol=1e-9)
        same = np.minimum(np.abs(bq[t].numpy() - data.xquat[1:]).max(-1), np.abs(bq[t].numpy() + data.xquat[1:]).max(-1))
        assert same.max() < 1e-9


def test_constant_rate_spin_recovered_on_so3():
    fps, T = 50.0, 100
    omega = torch.tensor([0.4, -1.1, 2.5], dtype=torch.float64)  # world-frame rate, |w| = 2.76 rad/s
    t = torch.arange(T, dtype=torch.float64) / fps
    q0 = quat_normalize(torch.tensor([0.9, 0.1, 0.3, -0.2], dtype=torch.float64))
    from rgmt.math.quaternion import quat_mul

    rq = quat_mul(quat_exp(omega * t[:, None]), q0.expand(T, 4))
    rq[1::2] *= -1.0  # sign flips in the source must not matter
    clip = build_clip(_raw(T, fps, root_quat=rq), fps=fps)
    np.testing.assert_allclose(clip.body_ang_vel_w[:, 0].numpy(), omega.expand(T, 3).numpy(), atol=1e-5)
    # in the base frame: R(q)^T w
    w_b = quat_apply(quat_normalize(torch.cat([rq[:, :1], -rq[:, 1:]], -1)), omega.expand(T, 3))
    np.testing.assert_allclose(clip.root_ang_vel_b.numpy(), w_b.numpy(), atol=1e-5)
    # every rigidly attached body spins at the same rate
    np.testing.assert_allclose(clip.body_ang_vel_w[:, g1.BODY_NAMES.index("torso_link")].numpy(), clip.body_ang_vel_w[:, 0].numpy(), atol=1e-5)


def test_command_frame_layout():
    T, fps = 40, 50.0
    v = torch.tensor([0.8, -0.2, 0.05], dtype=torch.float64)
    t = torch.arange(T, dtype=torch.float64)[:, None] / fps
    yaw = math.pi / 2
    rq = torch.tensor([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)], dtype=torch.float64).repeat(T, 1)
    clip = build_clip(_raw(T, fps, root_pos=torch.tensor([0, 0, 0.76], dtype=torch.float64) + v * t, root_quat=rq), fps=fps)
    assert clip.command.shape == (T, 38)
    # world velocity (0.8, -0.2, 0.05) seen from a base yawed by +90 deg: (-0.2, -0.8, 0.05)
    np.testing.assert_allclose(clip.command[:, :3].numpy(), np.tile([-0.2, -0.8, 0.05], (T, 1)), atol=1e-5)
    np.testing.assert_allclose(clip.command[:, 3:6].numpy(), 0.0, atol=1e-6)
    np.testing.assert_allclose(clip.command[:, 6:9].numpy(), np.tile([0, 0, -1.0], (T, 1)), atol=1e-6)
    np.testing.assert_allclose(clip.command[:, 9:].numpy(), clip.joint_pos.numpy())
    np.testing.assert_allclose(clip.joint_vel.numpy(), 0.0, atol=1e-6)
    assert clip.root_quat.shape == (T, 4) and clip.body_pos_w.shape == (T, 30, 3)


def test_resampling_to_control_rate():
    raw = _raw(T=91, fps=30.0)  # 3 s
    clip = build_clip(raw, fps=50.0)
    assert clip.fps == 50.0 and clip.num_frames == 151 and clip.source_fps == 30.0
    assert clip.duration == pytest.approx(3.0)


def test_stored_body_order_is_verified(fk):
    raw = _raw(T=20)
    bp, _ = fk(raw.root_pos, raw.root_quat, raw.joint_pos)
    raw.stored_body_pos = bp.clone()
    build_clip(raw)  # consistent: accepted
    perm = list(range(30))
    a, b = g1.BODY_NAMES.index("left_knee_link"), g1.BODY_NAMES.index("right_knee_link")
    perm[a], perm[b] = b, a
    raw.stored_body_pos = bp[:, perm].clone()
    with pytest.raises(MotionFormatError, match=r"left_knee_link.*no body names.*<synthetic>"):
        build_clip(raw)


def test_real_formats_through_the_pipeline(shared_motions):
    walk = load_motion(shared_motions / "walk1_subject1.csv")
    assert walk.fps == 50.0 and walk.source_fps == 30.0 and walk.padded_joints == ()
    z = lowest_foot_point(walk.body_pos_w, walk.body_quat_w)
    assert z.abs().max() < 0.03  # the LAFAN1-G1 walk keeps its feet on the floor (±1.4 cm measured)
    jump = load_motion(shared_motions / "srb_ik_jump.npz")  # stored bodies checked against FK
    assert jump.meta["stored_body_max_error_m"] < 1e-5
    gmr = load_motion(shared_motions / "crouchwalk_stand.pkl")
    assert gmr.padded_joints == g1.WRIST_JOINT_INDICES
    assert torch.all(gmr.joint_pos[:, list(g1.WRIST_JOINT_INDICES)] == 0)


# ---------------------------------------------------------------------------------- library
@pytest.fixture(scope="module")
def two_clip_library():
    T1, T2 = 30, 45
    jp1 = torch.as_tensor(g1.DEFAULT_JOINT_POS, dtype=torch.float64).repeat(T1, 1)
    jp1[:, 3] += torch.linspace(0, 0.3, T1, dtype=torch.float64)
    jp2 = torch.as_tensor(g1.DEFAULT_JOINT_POS, dtype=torch.float64).repeat(T2, 1)
    jp2[:, 18] += torch.linspace(0, 0.5, T2, dtype=torch.float64)
    clips = [build_clip(_raw(T1, joint_pos=jp1, name="a")), build_clip(_raw(T2, joint_pos=jp2, name="b"))]
    return MotionLibrary.from_clips(clips), clips


def test_library_gather_and_window_clamp(two_clip_library):
    lib, clips = two_clip_library
    assert lib.num_clips == 2 and lib.num_frames == 75
    clip = torch.tensor([0, 1, 1, 0])
    frame = torch.tensor([0, 0, 44, 29])
    win, mask = lib.window(clip, frame, half_length=10)
    cmd = win["command"]
    assert cmd.shape == (4, 21, 38) and mask.shape == (4, 21)
    # start of clip b: the 10 past frames repeat frame 0 of b (never frames of clip a) and are masked
    assert torch.equal(cmd[1, :10], clips[1].command[0].expand(10, 38))
    assert torch.equal(cmd[1, 10:], clips[1].command[:11])
    assert mask[1].tolist() == [False] * 10 + [True] * 11
    # end of clip b and end of clip a: future frames repeat the last frame and are masked
    assert torch.equal(cmd[2, 10:], clips[1].command[44].expand(11, 38))
    assert mask[2].tolist() == [True] * 11 + [False] * 10
    assert torch.equal(cmd[3, :11], clips[0].command[19:30])
    assert torch.equal(cmd[3, 11:], clips[0].command[29].expand(10, 38))
    got = lib.get(torch.tensor([1]), torch.tensor([100]))  # frames clamp to the clip
    assert torch.equal(got["joint_pos"][0], clips[1].joint_pos[44])


def test_library_sampling_is_uniform_over_time(two_clip_library):
    lib, _ = two_clip_library
    gen = torch.Generator().manual_seed(0)
    clip, frame = lib.sample(30000, generator=gen)
    share_b = (clip == 1).float().mean().item()
    assert share_b == pytest.approx(45 / 75, abs=0.01)
    assert frame[clip == 0].max() == 29 and frame[clip == 1].max() == 44 and frame.min() == 0


def test_library_save_load_roundtrip(two_clip_library, tmp_path):
    lib, _ = two_clip_library
    path = lib.save(tmp_path / "lib.pt")
    back = MotionLibrary.load(path)
    assert back.clip_names == ("a", "b") and back.fps == lib.fps
    for k in lib.frames.keys():
        assert torch.equal(back.frames[k], lib.frames[k])
    (tmp_path / "junk.pt").write_bytes(b"not a library")
    with pytest.raises(ValueError, match="junk.pt"):
        MotionLibrary.load(tmp_path / "junk.pt")


def test_library_body_subset(two_clip_library):
    _, clips = two_clip_library
    lib = MotionLibrary.from_clips(clips, body_names=g1.KEYPOINT_BODIES)
    assert lib.frames["body_pos_w"].shape[1:] == (14, 3)
    idx = lib.body_index([g1.ANCHOR_BODY])
    torso = g1.BODY_NAMES.index(g1.ANCHOR_BODY)
    assert torch.equal(lib.frames["body_pos_w"][:30, idx[0]], clips[0].body_pos_w[:, torso])
