"""benchmarks/crouch_style.py: torso lean and pelvis offset on low frames, and the coverage of one
set's low frames by another's."""

from __future__ import annotations

import copy
import math

import pytest
import torch

from rgmt.math.quaternion import quat_from_axis_angle, quat_mul
from rgmt.motion.library import MotionLibrary
from rgmt.robot import g1
from tests.scripts import REPO, load_script

style = load_script(REPO / "benchmarks" / "crouch_style.py")
BELOW = 0.55  # the bundled squat bottoms out at 0.557 m: only the posed frames are low


@pytest.fixture(scope="module")
def library() -> MotionLibrary:
    return MotionLibrary.bundled()


def _posed(library, frames, lean_deg, ahead_m, yaw_rad, height_m=0.5):
    """A copy whose ``frames`` have the torso leaning ``lean_deg`` forward, the pelvis facing
    ``yaw_rad`` at ``height_m`` and ``ahead_m`` in front of the ankles' midpoint."""
    out = copy.deepcopy(library)
    pos, quat = out.frames["body_pos_w"], out.frames["body_quat_w"]
    pelvis, torso, left, right = (int(i) for i in library.body_index(
        [g1.ROOT_BODY, "torso_link", "left_ankle_roll_link", "right_ankle_roll_link"]))
    z = torch.tensor([0.0, 0.0, 1.0])
    heading = quat_from_axis_angle(z, torch.tensor(yaw_rad))
    side = torch.tensor([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])  # the heading frame's y axis
    pitch = quat_from_axis_angle(side, torch.tensor(math.radians(lean_deg)))
    for f in frames:
        quat[f, pelvis] = heading
        quat[f, torso] = quat_mul(pitch, heading)
        mid = 0.5 * (pos[f, left, :2] + pos[f, right, :2])
        pos[f, pelvis, :2] = mid + ahead_m * torch.tensor([math.cos(yaw_rad), math.sin(yaw_rad)])
        pos[f, pelvis, 2] = height_m
    return out


def test_lean_and_offset_are_measured_in_the_heading_frame(library):
    s = int(library.clip_start[0])  # "stand"
    assert len(style.low_frame_style(library, BELOW)["lean"]) == 0
    posed = _posed(library, range(s + 10, s + 20), lean_deg=70.0, ahead_m=0.25, yaw_rad=2.0)
    got = style.low_frame_style(posed, BELOW)
    assert len(got["lean"]) == 10 and (got["clip"] == 0).all()
    torch.testing.assert_close(got["lean"], torch.full((10,), 70.0), atol=1e-3, rtol=0)
    torch.testing.assert_close(got["ahead"], torch.full((10,), 0.25), atol=1e-5, rtol=0)  # facing 2 rad, still ahead
    behind = style.low_frame_style(_posed(library, [s + 10], 20.0, -0.1, -1.0), BELOW)
    assert float(behind["ahead"][0]) == pytest.approx(-0.1, abs=1e-5)
    assert float(behind["lean"][0]) == pytest.approx(20.0, abs=1e-3)


def test_near_share_counts_frames_within_range_on_every_axis(library):
    s = int(library.clip_start[0])
    stoop = style.low_frame_style(_posed(library, range(s, s + 8), 75.0, 0.3, 0.5), BELOW)
    squat = style.low_frame_style(_posed(library, range(s, s + 8), 30.0, 0.3, 0.5), BELOW)
    near = (10.0, 0.05, 0.05)
    assert style.near_share(stoop, stoop, near) == 1.0
    assert style.near_share(stoop, squat, near) == 0.0  # the same height and offset, 45 deg less lean
    both = {k: torch.cat([stoop[k][:4], squat[k][:4]]) for k in ("lean", "ahead", "height")}
    assert style.near_share(both, squat, near) == 0.5
    none = {k: v[:0] for k, v in stoop.items()}
    assert math.isnan(style.near_share(none, squat, near)) and style.near_share(stoop, none, near) == 0.0
