"""The clips rgmt generates itself: valid on the model, deterministic, fast, round-trip to files."""

from __future__ import annotations


import numpy as np
import pytest
import torch

from rgmt.math.quaternion import quat_apply
from rgmt.motion import bundled
from rgmt.motion.bundled import (
    bundled_clip_names,
    bundled_foot_contacts,
    bundled_library_clips,
    bundled_motions,
    generate_bundled,
    write_bundled,
)
from rgmt.motion.formats import read_motion_file
from rgmt.motion.qc import check_clips
from rgmt.robot import g1

NAMES = bundled_clip_names()
FEET = [g1.BODY_NAMES.index(b) for b in g1.FOOT_BODIES]


@pytest.fixture(scope="module")
def clips():
    return {c.name: c for c in bundled_library_clips()}


def per_foot_sole_z(clip) -> torch.Tensor:
    """[T, 2] lowest sole corner of each foot."""
    corners = torch.as_tensor(g1.FOOT_SOLE_CORNERS, dtype=clip.body_pos_w.dtype)
    out = []
    for f in FEET:
        p = clip.body_pos_w[:, f, None, :].expand(-1, 4, 3)
        q = clip.body_quat_w[:, f, None, :].expand(-1, 4, 4)
        out.append((p + quat_apply(q, corners.expand_as(p)))[..., 2].amin(dim=1))
    return torch.stack(out, dim=1)


def contact_phases(mask: torch.Tensor) -> list[torch.Tensor]:
    idx = torch.nonzero(mask).flatten()
    if idx.numel() == 0:
        return []
    cuts = (torch.nonzero(idx.diff() > 1).flatten() + 1).tolist()
    return list(torch.tensor_split(idx, cuts))


def test_names_and_basic_properties():
    assert len(NAMES) >= 5
    assert {"stand", "squat", "arm_swing", "weight_shift", "step_in_place"} <= set(NAMES)
    for raw in bundled_motions():
        assert raw.source_format == "rgmt_bundled"
        assert raw.fps == 50.0
        assert 4.0 <= (raw.num_frames - 1) / raw.fps <= 10.0
        assert raw.joint_pos.shape == (raw.num_frames, 29) and raw.padded_joints == ()
        assert torch.allclose(raw.root_quat.norm(dim=-1), torch.ones(raw.num_frames, dtype=torch.float64))
    with pytest.raises(KeyError, match="no bundled clip named"):
        generate_bundled("moonwalk")


@pytest.mark.parametrize("name", NAMES)
def test_feet_on_floor_and_no_sliding(clips, name):
    clip = clips[name]
    contact = bundled_foot_contacts(name)
    assert contact.shape == (clip.num_frames, 2)
    assert bool(contact.any(dim=1).all()), "some frame has no planted foot"
    sole = per_foot_sole_z(clip)
    # Planted feet: sole on the floor within 1 cm, by the sole corners and by the ankle - offset rule.
    assert float(sole[contact].abs().max()) < 0.01
    ankle_rule = clip.body_pos_w[:, FEET, 2] - g1.FOOT_SOLE_OFFSET
    assert float(ankle_rule[contact].abs().max()) < 0.01
    # No foot ever goes through the floor.
    assert float(sole.min()) > -0.01
    for k, f in enumerate(FEET):
        for phase in contact_phases(contact[:, k]):
            xy = clip.body_pos_w[phase, f, :2]
            slide = float((xy - xy[0]).norm(dim=-1).max())
            assert slide < 0.01, f"{name}: {g1.FOOT_BODIES[k]} slides {slide * 100:.1f} cm while planted"
    if not bool(contact.all()):  # stepping clips really lift the swing foot
        assert float(sole[~contact].max()) > 0.04


@pytest.mark.parametrize("name", NAMES)
def test_within_joint_limits_and_smooth(clips, name):
    clip = clips[name]
    q = clip.joint_pos.double()
    lo, hi = torch.as_tensor(g1.JOINT_RANGE[:, 0]), torch.as_tensor(g1.JOINT_RANGE[:, 1])
    assert bool(((q >= lo) & (q <= hi)).all())
    qd = clip.joint_vel.double()
    assert float(qd.abs().max()) < 5.0
    qdd = (qd[2:] - qd[:-2]) * clip.fps / 2
    assert float(qdd.abs().max()) < 60.0
    assert float(clip.body_lin_vel_w[:, 0].norm(dim=-1).max()) < 1.0
    # starts from (about) the default stance
    assert float((q[0] - torch.as_tensor(g1.DEFAULT_JOINT_POS)).abs().max()) < 0.15


def test_all_pass_qc(clips):
    reports = check_clips(list(clips.values()))
    for r in reports:
        assert r.passed and not r.issues, str(r)


def test_deterministic_copies_and_regeneration():
    a = generate_bundled("squat")
    a.joint_pos[:] = 0.0  # callers get copies; the cache is not affected
    b = generate_bundled("squat")
    assert float(b.joint_pos.abs().max()) > 0.1
    bundled._generate.cache_clear()  # regenerating gives the same clip (speed: not a test matter)
    again = bundled_motions()
    assert torch.equal(again[NAMES.index("squat")].joint_pos, b.joint_pos)


@pytest.mark.parametrize("fmt", ["npz", "csv"])
def test_write_and_read_back(tmp_path, fmt):
    paths = write_bundled(tmp_path, format=fmt, names=("stand", "step_in_place"))
    assert [p.name for p in paths] == [f"stand.{fmt}", f"step_in_place.{fmt}"]
    for p in paths:
        (back,) = read_motion_file(p, fps=50.0 if fmt == "csv" else None)
        orig = generate_bundled(p.stem)
        assert back.fps == 50.0
        assert torch.allclose(back.joint_pos, orig.joint_pos, atol=1e-7)
        assert torch.allclose(back.root_pos, orig.root_pos, atol=1e-7)
        assert torch.allclose(back.root_quat, orig.root_quat, atol=1e-7)
    if fmt == "csv":
        rows = np.loadtxt(paths[0], delimiter=",")
        assert rows.shape[1] == 36
        # LAFAN1 column order: quaternion x y z w (the bundled stand is nearly upright: w ~ 1)
        assert np.all(rows[:, 6] > 0.99)
