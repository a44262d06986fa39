"""Getting up on the robot (rgmt.deploy.get_up): the exported segments give the training's command
windows, the switch engages at a fall and releases once up, and the controller feeds the policy
the get-up (no tilt damping meanwhile), resumes the user's clip where it paused, and damps a
robot that does not get up."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime")

from rgmt.deploy.controller import Controller, FileSource  # noqa: E402
from rgmt.deploy.get_up import GetUpReferences, GetUpSwitch, load_get_up, tilt_deg  # noqa: E402
from rgmt.deploy.reference import load_reference  # noqa: E402
from rgmt.deploy.safety import SafetyConfig  # noqa: E402
from rgmt.deploy.unitree import RobotState  # noqa: E402
from rgmt.errors import MotionFileError  # noqa: E402
from rgmt.motion import MotionLibrary  # noqa: E402
from rgmt.motion.get_up import GetUpSegments, export_get_up  # noqa: E402
from tests.test_get_up_reference import get_up_clip  # noqa: E402

UPRIGHT = np.array([1.0, 0.0, 0.0, 0.0])
ON_BACK = np.array([math.cos(-math.pi / 4), 0.0, math.sin(-math.pi / 4), 0.0])  # pitched -90 deg: forward axis up


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    back, _, _ = get_up_clip(lie_s=3.0)
    front, _, _ = get_up_clip("fallAndGetUp_front", face_down=True)
    lib = MotionLibrary.from_clips([back, front])
    seg = GetUpSegments.find(lib)
    path = export_get_up(lib, seg, tmp_path_factory.mktemp("get_up") / "get_up.npz", half_length=10)
    return lib, seg, path


def test_exported_windows_are_the_trainings(exported):
    lib, seg, path = exported
    refs = load_get_up(path)
    assert len(refs) == len(seg) and np.allclose(refs.posture, seg.posture.numpy())
    for k in (0, len(seg) // 2, len(seg) - 1):
        clip = int(seg.clip[k])
        for frame in (int(seg.start[k]), int(seg.end[k])):
            want, valid = lib.window(torch.tensor([clip]), torch.tensor([frame]), 10)
            got, mask = refs.window(k, frame, 10)
            assert np.allclose(got, want["command"][0].numpy(), atol=1e-6) and np.array_equal(mask, valid[0].numpy())
            row = refs.row(k, frame)
            assert np.allclose(refs.joint_pos[row], lib.get(torch.tensor([clip]), torch.tensor([frame]))["joint_pos"][0].numpy(), atol=1e-6)
    # the file holds the segments' frames, not the clips': the 3 s of lying before the reach of any segment are left out
    assert len(refs.command) < int(lib.clip_length.sum())


def test_a_broken_file_names_the_field(exported, tmp_path):
    _, _, path = exported
    data = dict(np.load(path))
    data.pop("posture")
    bad = tmp_path / "bad.npz"
    np.savez(bad, **data)
    with pytest.raises(MotionFileError, match="posture"):
        load_get_up(bad)


def test_the_switch_engages_at_a_fall_and_releases_once_up(exported):
    _, seg, path = exported
    sw = GetUpSwitch(load_get_up(path), 10, control_dt=0.02, up_hold_s=0.1, window_s=10.0)
    sw.update(UPRIGHT)
    assert not sw.active and tilt_deg(ON_BACK) == pytest.approx(90.0)
    sw.update(ON_BACK)
    assert sw.active and int(seg.clip[sw.segment]) == 0  # on its back: the back clip
    start, end = int(sw.refs.segment_start[sw.segment]), int(sw.refs.segment_end[sw.segment])
    frames = []
    for _ in range(end - start + 3):
        sw.update(UPRIGHT)  # upright already, but the segment has not played yet
        assert sw.active
        frames.append(sw.frame)
        sw.command()
    assert frames[:3] == [start, start + 1, start + 2] and sw.frame == end  # played, then holds its last frame
    for _ in range(5):
        sw.update(UPRIGHT)
    assert not sw.active and sw.events[-1]["outcome"] == "up"


def test_a_robot_that_stays_down_expires(exported):
    _, _, path = exported
    sw = GetUpSwitch(load_get_up(path), 10, control_dt=0.02, window_s=0.2)
    sw.update(ON_BACK)
    for _ in range(10):
        sw.command()
        sw.update(ON_BACK)
    assert sw.expired and not sw.active and sw.events[-1]["outcome"] == "expired"


class ScriptedLink:
    """A stand-in G1Link whose pelvis orientation follows a script (upright, fallen, upright) per
    command written; the joints stay at the reference's first pose."""

    def __init__(self, ref, script, stop_after: int = 90, stale=lambda w: False):
        self.q, self.script, self.writes, self.damping_writes = ref.joint_pos[0].copy(), script, 0, 0
        self.stop_after, self.stale, self.last = stop_after, stale, None  # stale(w): no new state after write w

    def wait_for_state(self, timeout_s):
        return self.read()

    def read(self):
        if self.last is not None and self.stale(self.writes):
            return self.last  # the robot's state did not arrive in time: the controller sees the old one again
        quat = self.script(self.writes)
        self.last = RobotState(quat.copy(), np.zeros(3), self.q.copy(), np.zeros_like(self.q), float(self.writes), 0)
        return self.last

    def write(self, q_target, kp, kd, dq_target=None, tau_ff=None):
        if not np.any(kp):
            self.damping_writes += 1
            return 0
        if self.writes >= self.stop_after:
            raise KeyboardInterrupt  # ends the run (in damping) after a number of steps, not of seconds: a loaded machine is slower
        self.writes += 1
        return 0


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    """Segments of about a second (the controller runs in real time)."""
    back, _, _ = get_up_clip(lie_s=3.0)
    lib = MotionLibrary.from_clips([back])
    seg = GetUpSegments.find(lib, max_rise_s=1.0, stand_s=0.1)
    return lib, seg, export_get_up(lib, seg, tmp_path_factory.mktemp("short") / "get_up.npz", half_length=10)


def _controller(bundle, exported, script, window_s=10.0, stale=lambda w: False):
    from rgmt.deploy.mujoco_runner import OnnxTracker

    onnx, ref_path = bundle
    ref = load_reference(ref_path)
    tracker = OnnxTracker(onnx)
    _, seg, path = exported
    assert int((seg.end - seg.start).max()) < 60  # under 60 steps, so a 90-step run sees the robot back up
    switch = GetUpSwitch(load_get_up(path), tracker.meta.window_half_length, tracker.meta.lookahead,
                         control_dt=tracker.meta.control_dt, up_hold_s=0.06, window_s=window_s)
    link = ScriptedLink(ref, script, stale=stale)
    safety = SafetyConfig(ramp_s=0.0, max_tilt_deg=60.0, frozen_joint_s=0)
    return Controller(tracker, link, FileSource(ref, tracker.meta), safety, get_up=switch), link


@pytest.mark.parametrize("stale", [False, True])
def test_the_controller_plays_a_get_up_at_a_fall_and_resumes_the_clip_where_it_paused(bundle, short, stale):
    """With ``stale``, every third state during the get-up does not arrive in time: the get-up
    goes on through it (one block of get-up steps, the clip never interleaved)."""
    ctl, link = _controller(bundle, short, lambda w: ON_BACK if 5 <= w < 10 else UPRIGHT,
                            stale=(lambda w: 6 <= w < 40 and w % 3 == 0) if stale else (lambda w: False))
    report = ctl.run(seconds=30.0, damping_hold_s=0.02)
    steps = [s for s in report["steps"] if s["mode"] == "track" and s["crc"] is not None]
    playing = [s["get_up"] is not None for s in steps]
    assert re.fullmatch("F+T+F+", "".join("T" if p else "F" for p in playing))
    first = playing.index(True)
    assert not any(playing[:first]) and [s["frame"] for s in steps[:first]] == list(range(first))
    after = [s for s, p in zip(steps, playing) if not p][first:]
    assert after and after[0]["frame"] == first  # the clip resumes at the frame it paused on
    assert all(s["frame"] is None for s, p in zip(steps, playing) if p)
    assert [e["outcome"] for e in report["get_ups"]] == ["up"]
    assert "tilt" not in [e["reason"] for e in report["safety_events"]]  # 90 deg, yet no tilt damping


def test_the_controller_damps_a_robot_that_does_not_get_up(bundle, short):
    ctl, link = _controller(bundle, short, lambda w: ON_BACK if w >= 5 else UPRIGHT, window_s=0.3)
    report = ctl.run(seconds=1.5, damping_hold_s=0.02)
    reasons = [e["reason"] for e in report["safety_events"]]
    assert "get_up_failed" in reasons and report["get_ups"][-1]["outcome"] == "expired" and link.damping_writes > 0


def test_without_a_switch_a_fall_is_a_tilt_fault(bundle, short):
    ctl, link = _controller(bundle, short, lambda w: ON_BACK if w >= 5 else UPRIGHT)
    ctl.get_up = None
    report = ctl.run(seconds=1.5, damping_hold_s=0.02)
    assert "tilt" in [e["reason"] for e in report["safety_events"]]


def test_references_choose_by_posture():
    refs = GetUpReferences(
        command=np.zeros((4, 38)), joint_pos=np.zeros((4, 29)), root_quat=np.tile(UPRIGHT, (4, 1)),
        piece_offset=np.array([0]), piece_first=np.array([0]), piece_clip_length=np.array([4]),
        segment_piece=np.array([0, 0]), segment_start=np.array([0, 1]), segment_end=np.array([2, 3]),
        posture=np.array([[-1.0, 0, 0], [1.0, 0, 0]]), nearest=1, fps=50.0)
    assert refs.choose(np.array([-0.9, 0.1, 0.0]), 0.5) == 0 and refs.choose(np.array([0.8, 0.0, -0.2]), 0.5) == 1


def test_a_release_of_a_get_up_policy_carries_its_segments(smoke_checkpoint, exported, tmp_path):
    """recipes/release.py writes get_up.npz for a policy trained with a get-up reference (none otherwise)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recipes"))
    import release

    lib, seg, _ = exported
    clips = tmp_path / "get_up_clips.pt"
    lib.save(clips)
    ckpt = torch.load(smoke_checkpoint, map_location="cpu", weights_only=False)
    assert release.write_get_up(smoke_checkpoint, tmp_path) is None  # trained without: nothing written
    fr = ckpt["config"]["env"]["fall_recovery"]
    fr.update(enabled=True, get_up_reference=True, get_up_motions=str(clips))
    policy = tmp_path / "policy.pt"
    torch.save(ckpt, policy)
    path = release.write_get_up(policy, tmp_path / "release")
    refs = load_get_up(path)
    assert len(refs) == len(seg) and np.allclose(refs.posture, seg.posture.numpy())
