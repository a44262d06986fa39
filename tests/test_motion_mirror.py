"""Left-right mirror images of motions: exact by forward kinematics, an involution, wired into training."""

import pytest
import torch

from rgmt.envs.tracking_env import make_library
from rgmt.motion.bundled import generate_bundled
from rgmt.motion.mirror import MIRROR_SUFFIX, mirror_joint_pos, mirror_raw, mirrored_name
from rgmt.motion.preprocess import build_clip, default_fk
from rgmt.robot.g1 import BODY_NAMES, JOINT_NAMES
from rgmt.training import parse_config

REFLECT = torch.tensor([1.0, -1.0, 1.0])


@pytest.fixture(scope="module")
def turn():
    """The bundled turn in place: it yaws, steps and swings, so every sign shows."""
    raw = generate_bundled("turn_in_place")
    return raw, build_clip(raw), build_clip(mirror_raw(raw))


def test_every_body_lies_where_its_reflected_twin_lies(turn):
    _, clip, mirrored = turn
    twin = [BODY_NAMES.index(mirrored_name(n)) for n in BODY_NAMES]
    assert twin != list(range(len(BODY_NAMES)))  # left and right bodies really swap
    expected = clip.body_pos_w[:, twin] * REFLECT
    assert (expected - mirrored.body_pos_w).norm(dim=-1).max() < 1e-4
    assert (clip.body_pos_w[:, 0] * REFLECT - clip.body_pos_w[:, 0]).abs().max() > 1e-3  # not a trivial case


def test_commands_turn_the_other_way(turn):
    _, clip, mirrored = turn
    assert clip.root_ang_vel_b[:, 2].abs().max() > 0.3
    torch.testing.assert_close(mirrored.root_ang_vel_b[:, 2], -clip.root_ang_vel_b[:, 2], atol=1e-4, rtol=0)
    torch.testing.assert_close(mirrored.root_ang_vel_b[:, 1], clip.root_ang_vel_b[:, 1], atol=1e-4, rtol=0)
    torch.testing.assert_close(mirrored.root_lin_vel_b * REFLECT, clip.root_lin_vel_b, atol=1e-4, rtol=0)


def test_mirroring_twice_gives_the_motion_back(turn):
    raw, _, _ = turn
    twice = mirror_raw(mirror_raw(raw))
    for key in ("root_pos", "root_quat", "joint_pos"):
        torch.testing.assert_close(getattr(twice, key), getattr(raw, key), atol=0, rtol=0)
    assert twice.name == raw.name + MIRROR_SUFFIX * 2


def test_joint_table():
    q = torch.zeros(len(JOINT_NAMES), dtype=torch.float64)
    q[JOINT_NAMES.index("left_hip_roll_joint")] = 0.3
    q[JOINT_NAMES.index("left_knee_joint")] = 0.8
    q[JOINT_NAMES.index("waist_yaw_joint")] = 0.2
    m = mirror_joint_pos(q)
    assert m[JOINT_NAMES.index("right_hip_roll_joint")] == -0.3
    assert m[JOINT_NAMES.index("right_knee_joint")] == 0.8
    assert m[JOINT_NAMES.index("waist_yaw_joint")] == -0.2
    assert m[JOINT_NAMES.index("left_hip_roll_joint")] == 0.0


def test_stored_bodies_are_mirrored_and_still_pass_the_fk_check(turn):
    raw, _, _ = turn
    body_pos, _ = default_fk()(raw.root_pos, raw.root_quat, raw.joint_pos)
    names = ("pelvis", "right_ankle_roll_link", "left_ankle_roll_link")
    idx = [BODY_NAMES.index(n) for n in names]
    stored = raw.__class__(**{**raw.__dict__, "stored_body_pos": body_pos[:, idx], "stored_body_names": names})
    m = mirror_raw(stored)
    assert m.stored_body_names == names
    clip = build_clip(m)  # raises MotionFormatError if the stored bodies disagree with FK
    assert clip.meta["stored_body_max_error_m"] < 1e-6
    # a stored body without its twin: the mirror keeps no stored bodies rather than fail the check
    lone = raw.__class__(**{**raw.__dict__, "stored_body_pos": body_pos[:, idx[:2]], "stored_body_names": names[:2]})
    assert mirror_raw(lone).stored_body_pos is None


def test_library_and_training_config(tmp_path):
    lib = make_library(None, "cpu", mirror=True)
    plain = make_library(None, "cpu")
    assert lib.num_clips == 2 * plain.num_clips
    assert lib.clip_names[:2] == (plain.clip_names[0], plain.clip_names[0] + MIRROR_SUFFIX)
    saved = plain.save(tmp_path / "lib.pt")
    with pytest.raises(ValueError, match="mirror"):
        make_library([str(saved)], "cpu", mirror=True)
    import recipes.train_full as train_full

    cfg, _ = parse_config(["--run.mirror_motions", "true"], train_full.defaults())
    assert cfg.run.mirror_motions is True and cfg.to_dict()["run"]["mirror_motions"] is True
