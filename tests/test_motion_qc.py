"""Motion QC: planted defects on copies of bundled clips are caught, clean clips pass."""

from __future__ import annotations

import logging
import math

import pytest
import torch

from rgmt.math.quaternion import quat_from_euler_xyz, quat_mul
from rgmt.motion.bundled import bundled_library_clips, generate_bundled
from rgmt.motion.preprocess import build_clip
from rgmt.motion.qc import QCConfig, check_clip, check_clips, filter_clips, format_frames
from rgmt.robot import g1

J = g1.JOINT_NAMES.index


def smooth_bump(n: int, start: int, stop: int, ramp: int) -> torch.Tensor:
    """[n] 0 → 1 (over ramp frames) → 1 → 0, plateau on [start + ramp, stop - ramp)."""
    t = torch.arange(n, dtype=torch.float64)
    up = ((t - start) / ramp).clamp(0, 1)
    down = ((stop - t) / ramp).clamp(0, 1)
    s = lambda u: u**3 * (10 - 15 * u + 6 * u * u)  # noqa: E731
    return s(up) * s(down)




def codes(report, severity="fail"):
    return {i.code for i in report.issues if i.severity == severity}


def test_clean_bundled_clip_passes():
    raw = generate_bundled("step_in_place")
    rep = check_clip(build_clip(raw))
    assert rep.passed and rep.issues == [] and rep.verdict == "PASS"


def test_nan_is_caught():
    raw = generate_bundled("stand")
    raw.joint_pos[50, J("left_knee_joint")] = float("nan")
    rep = check_clip(build_clip(raw))
    assert not rep.passed
    assert codes(rep) == {"non_finite"}, str(rep)
    msg = next(i.message for i in rep.issues if i.details.get("field") == "joint_pos")
    assert "frame 50" in msg and "left_knee_joint" in msg


def test_joint_beyond_limit_is_caught():
    raw = generate_bundled("stand")
    j = J("left_shoulder_roll_joint")
    hi = g1.JOINT_RANGE[j, 1]
    bump = smooth_bump(raw.num_frames, 100, 200, 30)
    raw.joint_pos[:, j] += bump * (hi + 0.5 - raw.joint_pos[:, j])
    rep = check_clip(build_clip(raw))
    assert codes(rep) == {"joint_limit"}, str(rep)
    issue = rep.failures[0]
    assert "left_shoulder_roll_joint" in issue.message and "upper limit" in issue.message
    assert issue.details["excess"] == pytest.approx(0.5, abs=0.01)
    start, stop = issue.frames[0]
    assert 100 <= start < 150 and 150 < stop <= 200


def test_padded_joints_are_not_limit_checked():
    raw = generate_bundled("stand")
    raw.joint_pos[:, g1.WRIST_JOINT_INDICES[0]] = 5.0  # far beyond, but padded
    raw.padded_joints = tuple(g1.WRIST_JOINT_INDICES)
    assert check_clip(build_clip(raw)).passed


def test_lowered_root_is_ground_penetration():
    raw = generate_bundled("stand")
    raw.root_pos[:, 2] -= 0.10
    rep = check_clip(build_clip(raw))
    assert "ground_penetration" in codes(rep), str(rep)
    issue = next(i for i in rep.failures if i.code == "ground_penetration")
    assert issue.details["min_z"] == pytest.approx(-0.10, abs=0.01)
    assert issue.frames == ((0, raw.num_frames),)
    assert "floating" not in codes(rep)
    # the same clip is kept when the user downgrades the check
    rep2 = check_clip(build_clip(raw), QCConfig(downgrade=("ground_penetration",)))
    assert rep2.passed and "ground_penetration" in codes(rep2, "warn")


def test_raised_root_is_floating():
    raw = generate_bundled("stand")
    bump = smooth_bump(raw.num_frames, 50, 170, 10)  # 30 cm up for 2 s (+ ramps)
    raw.root_pos[:, 2] += 0.30 * bump
    rep = check_clip(build_clip(raw))
    assert codes(rep) == {"floating"}, str(rep)
    issue = rep.failures[0]
    assert 2.0 <= issue.details["longest_s"] <= 2.4
    assert issue.details["min_height"] > 0.10


def test_short_flight_is_not_floating():
    raw = generate_bundled("stand")
    bump = smooth_bump(raw.num_frames, 100, 125, 8)  # a 0.5 s hop, ~0.3 s of it above 10 cm
    raw.root_pos[:, 2] += 0.25 * bump
    rep = check_clip(build_clip(raw))
    assert rep.passed, str(rep)


def test_velocity_spikes_are_caught():
    raw = generate_bundled("stand")
    raw.joint_pos[150, J("right_knee_joint")] += 1.5  # a one-frame glitch, within the joint range
    rep = check_clip(build_clip(raw))
    assert codes(rep) == {"joint_velocity"}, str(rep)
    issue = rep.failures[0]
    assert "right_knee_joint" in issue.message
    assert issue.frames[0][0] >= 149 and issue.frames[-1][1] <= 152

    raw = generate_bundled("stand")
    raw.root_pos[200, 0] += 0.5  # root teleports for one frame
    rep = check_clip(build_clip(raw))
    assert "root_velocity" in codes(rep), str(rep)
    assert "linear speed" in rep.failures[0].message


def test_short_clip_is_caught():
    raw = generate_bundled("squat")
    n = 26  # 0.5 s at 50 fps
    raw.root_pos, raw.root_quat, raw.joint_pos = raw.root_pos[:n], raw.root_quat[:n], raw.joint_pos[:n]
    rep = check_clip(build_clip(raw))
    assert codes(rep) == {"too_short"}
    assert "0.50 s" in rep.failures[0].message


def _perturbed_copy(raw, crop: int, noise: float, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    out = generate_bundled(raw.name)
    sl = slice(crop, out.num_frames - crop)
    yaw = torch.tensor(math.pi / 2, dtype=torch.float64)
    qz = quat_from_euler_xyz(torch.zeros(()), torch.zeros(()), yaw).to(torch.float64)
    rp = out.root_pos[sl].clone()
    rp[:, :2] = torch.stack([-rp[:, 1], rp[:, 0]], dim=-1) + torch.tensor([1.0, 2.0], dtype=torch.float64)
    out.root_pos = rp
    out.root_quat = quat_mul(qz.expand(rp.shape[0], 4), out.root_quat[sl])
    out.joint_pos = out.joint_pos[sl] + noise * torch.randn(rp.shape[0], 29, generator=gen, dtype=torch.float64)
    out.name = raw.name + "_copy"
    return out


def test_duplicates_are_found():
    lib = bundled_library_clips()
    names = [c.name for c in lib]
    exact = build_clip(generate_bundled("squat"))
    exact.name = "squat_again"
    near = build_clip(_perturbed_copy(generate_bundled("arm_swing"), crop=12, noise=0.005))
    reports = check_clips(lib + [exact, near])
    by_name = {r.name: r for r in reports}
    for n in names:
        assert by_name[n].passed, str(by_name[n])
    r_exact, r_near = by_name["squat_again"], by_name["arm_swing_copy"]
    assert codes(r_exact) == {"duplicate"}
    assert r_exact.failures[0].details["duplicate_of"] == "squat"
    assert r_exact.failures[0].details["rms"] == pytest.approx(0.0, abs=1e-6)
    assert codes(r_near) == {"duplicate"}, str(r_near)
    issue = r_near.failures[0]
    assert issue.details["duplicate_of"] == "arm_swing" and issue.details["shift"] == 12
    assert "'arm_swing'" in issue.message
    # A different motion, or the same one perturbed beyond the tolerance, is not a duplicate.
    far = build_clip(_perturbed_copy(generate_bundled("arm_swing"), crop=12, noise=0.08))
    assert all(r.passed for r in check_clips(lib + [far])), [r.verdict for r in check_clips(lib + [far])]


def test_filter_clips_logs_every_drop(caplog):
    lib = bundled_library_clips()[:3]
    bad = generate_bundled("stand")
    bad.root_pos[:, 2] -= 0.10
    bad.name = "sunken_stand"
    clips = lib + [build_clip(bad)]
    with caplog.at_level(logging.WARNING, logger="rgmt.motion"):
        kept, reports = filter_clips(clips)
    assert [c.name for c in kept] == [c.name for c in lib]
    assert len(reports) == 4 and not reports[-1].passed
    dropped = [r for r in caplog.records if "sunken_stand" in r.getMessage()]
    assert dropped and "ground_penetration" in dropped[0].getMessage()
    assert reports[-1].verdict.startswith("FAIL: ground_penetration")


def test_config_and_formatting():
    cfg = QCConfig().replace(min_duration=10.0)
    assert cfg.min_duration == 10.0
    with pytest.raises(KeyError, match="unknown QC setting"):
        QCConfig().replace(nonsense=1)
    rep = check_clip(bundled_library_clips()[0], cfg)
    assert codes(rep) == {"too_short"}
    assert format_frames([(3, 8), (20, 21)]) == "frames 3-7, 20"
    assert format_frames([(0, 1)]) == "frame 0"
