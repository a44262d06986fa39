"""Crouched copies (rgmt.motion.crouch): feet, balance and limits kept, the pelvis lower."""

import json
import math

import pytest
import torch

from rgmt.motion import bundled_motions, read_motion_file
from rgmt.motion.cli import main as motion_cli
from rgmt.motion.crouch import _LEGS, CROUCH_SUFFIX, CrouchConfig, center_of_mass, crouch_drop, crouch_raw
from rgmt.motion.formats.lafan_csv import write_lafan_csv
from rgmt.motion.kinematics import lowest_foot_point
from rgmt.motion.preprocess import default_fk
from rgmt.motion.resample import resample
from rgmt.robot import g1

FAST = CrouchConfig(depth=0.25, period_s=3.0, iterations=20, reach_rounds=6)


@pytest.fixture(scope="module")
def steps():
    """Stepping in place at 30 fps (8 s) and its crouched copy."""
    raw = resample(next(r for r in bundled_motions() if r.name == "step_in_place"), 30.0)
    return raw, crouch_raw(raw, FAST)


def test_drop_profile():
    t = torch.tensor([0.0, 1.5, 3.0, 1.5], dtype=torch.float64)
    height = torch.tensor([0.75, 0.75, 0.75, 0.5], dtype=torch.float64)
    drop = crouch_drop(height, t, FAST)
    # starts upright, deepest half-way through the period, never below min_height (0.4 m)
    assert drop.tolist() == pytest.approx([0.0, 0.25, 0.0, 0.1], abs=1e-9)


def test_feet_stay_and_the_pelvis_goes_down(steps):
    raw, copy = steps
    fk = default_fk()
    p0, q0 = fk(raw.root_pos, raw.root_quat, raw.joint_pos)
    p1, q1 = fk(copy.root_pos, copy.root_quat, copy.joint_pos)
    feet = [fk.body_names.index(f) for f in g1.FOOT_BODIES]
    assert (p1[:, feet] - p0[:, feet]).norm(dim=-1).max() < FAST.max_foot_error_m
    # the soles do not go into the floor (the foot may tilt a little where the ankle's limit binds)
    assert (lowest_foot_point(p1, q1) - lowest_foot_point(p0, q0)).min() > -0.005
    drop = raw.root_pos[:, 2] - copy.root_pos[:, 2]
    assert drop.min() > -1e-9 and drop.max() <= FAST.depth + 1e-9 and drop.max() > 0.15
    assert copy.root_pos[:, 2].min() >= FAST.min_height - 1e-9
    others = [i for i, b in enumerate(fk.body_names) if "ankle" not in b]
    assert (p1[:, others, 2].amin(-1) >= p0[:, others, 2].amin(-1).clamp(max=FAST.min_body_height) - 1e-3).all()
    # the centre of mass stays above where it was
    assert (center_of_mass(p1, q1)[:, :2] - center_of_mass(p0, q0)[:, :2]).norm(dim=-1).max() < 0.005
    lo, hi = torch.as_tensor(g1.JOINT_RANGE[:, 0]), torch.as_tensor(g1.JOINT_RANGE[:, 1])
    assert ((copy.joint_pos >= lo - 1e-9) & (copy.joint_pos <= hi + 1e-9)).all()
    # waist and arms are the original's; the knees bend more where the pelvis is lower
    assert torch.equal(copy.joint_pos[:, 12:], raw.joint_pos[:, 12:])
    deep = drop > 0.15
    knees = [g1.JOINT_NAMES.index("left_knee_joint"), g1.JOINT_NAMES.index("right_knee_joint")]
    assert (copy.joint_pos[deep][:, knees] > raw.joint_pos[deep][:, knees] + 0.3).all()
    assert copy.name == raw.name + CROUCH_SUFFIX and copy.meta["crouch"]["depth"] == FAST.depth


def test_the_pelvis_leans_forward_with_the_drop(steps):
    raw, copy = steps
    drop = raw.root_pos[:, 2] - copy.root_pos[:, 2]
    # the pelvis z axis tilts from the original by lean_per_m × drop
    z0 = g1_axis(raw.root_quat)
    z1 = g1_axis(copy.root_quat)
    tilt = torch.arccos((z0 * z1).sum(-1).clamp(-1, 1))
    assert torch.allclose(tilt, FAST.lean_per_m * drop, atol=1e-6)


def g1_axis(q):
    from rgmt.math.quaternion import quat_apply

    return quat_apply(q, torch.tensor([0.0, 0.0, 1.0], dtype=q.dtype).expand(q.shape[:-1] + (3,)))


def test_an_unreachable_crouch_names_the_clip():
    raw = resample(next(r for r in bundled_motions() if r.name == "step_in_place"), 30.0)
    with pytest.raises(ValueError, match="step_in_place.*frame"):
        crouch_raw(raw, CrouchConfig(depth=0.35, period_s=3.0, iterations=5, reach_rounds=1, max_foot_tilt_rad=1e-4))


def test_joint_axes_give_the_jacobian():
    fk = default_fk()
    raw = next(r for r in bundled_motions() if r.name == "step_in_place")
    rp, rq, q = raw.root_pos[100:103], raw.root_quat[100:103], raw.joint_pos[100:103]
    pos, quat = fk(rp, rq, q)
    anchor, axis = fk.joint_axes(pos, quat)
    foot = fk.body_names.index("right_ankle_roll_link")
    for j in range(6, 12):  # the right leg
        q2 = q.clone()
        q2[:, j] += 1e-7
        numeric = (fk(rp, rq, q2)[0][:, foot] - pos[:, foot]) / 1e-7
        assert torch.allclose(torch.linalg.cross(axis[:, j], pos[:, foot] - anchor[:, j]), numeric, atol=1e-5)


def test_restricted_kinematics_equal_the_full_tree_on_the_kept_bodies():
    """The crouch solve walks only the pelvis and legs: those poses and joint axes must be the full
    tree's, bit for bit, and the joints it reports are exactly the legs'."""
    fk = default_fk()
    legs = fk.restricted(g1.FOOT_BODIES)
    assert len(legs.body_names) == 13 and legs.body_names[0] == fk.body_names[0]
    assert sorted(legs.joint_ids) == sorted(j for leg in _LEGS for j in leg)
    raw = next(r for r in bundled_motions() if r.name == "step_in_place")
    rp, rq, q = raw.root_pos[:50], raw.root_quat[:50], raw.joint_pos[:50]
    pos, quat = fk(rp, rq, q)
    sub_pos, sub_quat = legs(rp, rq, q)
    kept = [fk.body_names.index(b) for b in legs.body_names]
    assert torch.equal(sub_pos, pos[:, kept]) and torch.equal(sub_quat, quat[:, kept])
    anchor, axis = fk.joint_axes(pos, quat)
    sub_anchor, sub_axis = legs.joint_axes(sub_pos, sub_quat)
    assert torch.equal(sub_axis, axis[:, list(legs.joint_ids)]) and torch.equal(sub_anchor, anchor[:, list(legs.joint_ids)])


def test_csv_round_trip_and_rate_check(tmp_path, steps):
    _, copy = steps
    back = read_motion_file(write_lafan_csv(copy, tmp_path / "c.csv"))[0]
    assert torch.allclose(back.root_pos, copy.root_pos, atol=1e-8)
    assert torch.allclose(back.joint_pos, copy.joint_pos, atol=1e-8)
    assert torch.allclose(back.root_quat, copy.root_quat, atol=1e-8)
    with pytest.raises(ValueError, match="50 fps"):
        write_lafan_csv(resample(copy, 50.0), tmp_path / "d.csv")


def test_cli_writes_copies_and_a_report(tmp_path, capsys):
    raw = resample(next(r for r in bundled_motions() if r.name == "step_in_place"), 30.0)
    src = write_lafan_csv(raw, tmp_path / "in" / "steps.csv")
    args = ["crouch", str(src), "-o", str(tmp_path / "out"), "--depth", "0.2", "--period-s", "3", "--iterations", "20"]
    assert motion_cli(args) == 0
    report = json.loads((tmp_path / "out" / "crouch.json").read_text())
    assert report["config"]["depth"] == 0.2 and report["clips"][0]["file"] == "steps~crouch.csv"
    assert math.isclose(report["clips"][0]["max_drop_m"], 0.2, abs_tol=1e-6)
    copy = read_motion_file(tmp_path / "out" / "steps~crouch.csv")[0]
    assert (raw.root_pos[:, 2] - copy.root_pos[:, 2]).max() == pytest.approx(0.2, abs=1e-6)
    assert "wrote 1 crouched copy" in capsys.readouterr().out
    assert motion_cli(["crouch", str(tmp_path / "missing.csv"), "-o", str(tmp_path / "x")]) == 2
