"""Tests for rgmt.deploy.streaming: streamed teleoperation frames → the policy's command window."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from rgmt.deploy.streaming import ReferenceStream, SimulatedLink
from rgmt.math.quaternion import angular_velocity_from_quats, quat_apply_inverse
from rgmt.motion.bundled import generate_bundled
from rgmt.motion.library import MotionLibrary
from rgmt.motion.preprocess import build_clip, finite_difference
from rgmt.transforms import CommandWindow

L, DT = 10, 0.02
CLIPS = [0, 5]  # stand (nearly still) and turn_in_place (fast root rotation, stepping)


@pytest.fixture(scope="module")
def lib():
    return MotionLibrary.bundled()


def clip_arrays(lib, clip: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """root_pos [T,3], root_quat [T,4], joint_pos [T,29] of one library clip, via lib.get."""
    frames = torch.arange(int(lib.clip_length[clip]))
    td = lib.get(torch.full_like(frames, clip), frames)
    return td["root_pos"].numpy(), td["root_quat"].numpy(), td["joint_pos"].numpy()


def offline(lib, clip: int, frame: int, lookahead: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    window, mask = CommandWindow(lib, L, lookahead=lookahead).gather(torch.tensor(clip), torch.tensor(frame))
    return window.numpy(), mask.numpy()


def push_all(stream: ReferenceStream, pos, quat, joints, stamps, order=None) -> list[str]:
    order = range(len(stamps)) if order is None else order
    return [stream.push(pos[i], quat[i], joints[i], float(stamps[i])) for i in order]


def filled(lib, clip: int, **kwargs) -> tuple[ReferenceStream, tuple]:
    """A stream holding all of ``clip`` at 50 Hz (buffer long enough to query anywhere)."""
    arrays = clip_arrays(lib, clip)
    stream = ReferenceStream(buffer_s=100.0, **kwargs)
    push_all(stream, *arrays, np.arange(len(arrays[0])) * DT)
    return stream, arrays


# ------------------------------------------------------------------ consistency with offline data
@pytest.mark.parametrize("clip", CLIPS)
@pytest.mark.parametrize("lookahead", [L, 0, 3, -2])
def test_matches_offline_command_window(lib, clip, lookahead):
    stream, (_, _, joints) = filled(lib, clip, lookahead=lookahead)
    T = len(joints)
    # interior and the clip ends (held, masked slots must match the library's padding too)
    for k in [0, L + 1, T // 2, T - L - 2, T - 1]:  # playback time moves forward
        window, mask, q_ref = stream.window(k * DT)
        ref, ref_mask = offline(lib, clip, k, None if lookahead == L else lookahead)
        assert window.shape == (2 * L + 1, 38) and window.dtype == np.float32 and mask.dtype == bool
        np.testing.assert_allclose(window, ref, atol=1e-4)
        np.testing.assert_array_equal(mask, ref_mask)
        np.testing.assert_array_equal(q_ref, window[L, 9:])
        if lookahead >= 0:
            np.testing.assert_allclose(q_ref, joints[k], atol=1e-6)


def test_full_and_causal_window_at_interior_frame(lib):
    k = 150
    full, full_mask, _ = filled(lib, 0, lookahead=L)[0].window(k * DT)
    assert full_mask.all()
    causal, causal_mask, _ = filled(lib, 0, lookahead=0)[0].window(k * DT)
    np.testing.assert_allclose(causal[: L + 1], full[: L + 1], atol=1e-6)
    np.testing.assert_array_equal(causal[L + 1:], np.broadcast_to(causal[L], (L, 38)))
    np.testing.assert_array_equal(causal_mask, np.arange(-L, L + 1) <= 0)


@pytest.mark.parametrize("clip", CLIPS)
@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_other_source_rates_resample_close_to_50hz(lib, clip, fps):
    src = build_clip(generate_bundled(lib.clip_names[clip]), fps=fps)
    stream = ReferenceStream(lookahead=L, buffer_s=100.0)
    push_all(stream, src.root_pos.numpy(), src.root_quat.numpy(), src.joint_pos.numpy(), np.arange(src.num_frames) / fps)
    for k in range(L + 2, int(lib.clip_length[clip]) - L - 2, 23):
        window, mask, _ = stream.window(k * DT)
        ref, _ = offline(lib, clip, k)
        assert mask.all()
        err = np.abs(window - ref)
        assert err[:, :6].max() < 0.03  # velocities (m/s, rad/s): finite differences of interpolants
        assert err[:, 6:9].max() < 1e-3  # gravity direction
        assert err[:, 9:].max() < 0.01  # joints (rad)


# ------------------------------------------------------------------ ordering, late, duplicates
def test_out_of_order_within_horizon_gives_same_windows(lib):
    pos, quat, joints = clip_arrays(lib, 5)
    stamps = np.arange(len(pos)) * DT
    order = np.argsort(np.arange(len(pos)) + np.random.default_rng(0).uniform(0, 4, len(pos)))  # displaced ≤ 4 frames
    assert not np.array_equal(order, np.arange(len(pos)))
    in_order, shuffled = ReferenceStream(lookahead=L), ReferenceStream(lookahead=L)
    push_all(in_order, pos, quat, joints, stamps)
    statuses = push_all(shuffled, pos, quat, joints, stamps, order)
    assert "reordered" in statuses and set(statuses) <= {"accepted", "reordered"}
    assert shuffled.stats.accepted == len(pos) and shuffled.stats.late == 0
    t = stamps[-1] - (L + 1) * DT
    for a, b in zip(in_order.window(t), shuffled.window(t)):
        np.testing.assert_array_equal(a, b)


def test_late_and_duplicate_frames_are_dropped_and_counted(lib):
    pos, quat, joints = clip_arrays(lib, 5)
    stream = ReferenceStream(lookahead=0)
    push_all(stream, pos, quat, joints, np.arange(60) * DT)
    before = stream.window(50 * DT)
    assert stream.horizon == pytest.approx(50 * DT - (L + 1) * DT - stream.max_gap_s)
    late_stamp = stream.horizon - 0.005
    assert stream.push(pos[0], quat[0], joints[0], late_stamp) == "late"
    assert stream.push(pos[0], quat[0], joints[0], 55 * DT) == "duplicate"  # new content, first wins
    assert stream.push(pos[0], quat[0], joints[0], 55 * DT + 1e-9) == "duplicate"
    assert (stream.stats.late, stream.stats.duplicate, stream.stats.accepted) == (1, 2, 60)
    for a, b in zip(before, stream.window(50 * DT)):
        np.testing.assert_array_equal(a, b)


def test_buffer_is_bounded_and_old_frames_are_late_without_window_calls(lib):
    pos, quat, joints = clip_arrays(lib, 5)
    stream = ReferenceStream(buffer_s=0.5)
    push_all(stream, pos, quat, joints, np.arange(len(pos)) * DT)
    assert len(stream) <= 0.5 / DT + 2
    assert stream.push(pos[0], quat[0], joints[0], 1.0) == "late"
    # window calls bound it tighter: (L+1)·dt + max_gap_s behind the playback time
    stream = ReferenceStream()
    for i in range(len(pos)):
        stream.push(pos[i], quat[i], joints[i], i * DT)
        stream.window(i * DT)
    assert len(stream) <= ((L + 1) * DT + stream.max_gap_s) / DT + 2


# ------------------------------------------------------------------ missing frames, holding
def test_single_missing_frame_is_interpolated(lib):
    pos, quat, joints = clip_arrays(lib, 5)
    k0 = 200
    keep = [i for i in range(len(pos)) if i != k0]
    stream = ReferenceStream(lookahead=L, buffer_s=100.0)
    push_all(stream, pos, quat, joints, np.arange(len(pos)) * DT, keep)
    window, mask, q_ref = stream.window(k0 * DT)
    ref, _ = offline(lib, 5, k0)
    assert mask.all() and stream.stats.gaps == 0
    np.testing.assert_allclose(window, ref, atol=0.02)
    np.testing.assert_allclose(q_ref, joints[k0], atol=0.01)


def test_gap_longer_than_max_gap_is_masked(lib):
    pos, quat, joints = clip_arrays(lib, 5)
    k0 = 200
    keep = [i for i in range(len(pos)) if abs(i - k0) > 3]  # frames k0±4 are 0.16 s apart
    stream = ReferenceStream(lookahead=L, max_gap_s=0.1, buffer_s=100.0)
    push_all(stream, pos, quat, joints, np.arange(len(pos)) * DT, keep)
    window, mask, _ = stream.window(k0 * DT)
    np.testing.assert_array_equal(mask, np.abs(np.arange(-L, L + 1)) > 3)
    assert stream.stats.gaps == 1 and stream.stats.gap_slots == 7
    assert np.isfinite(window).all()
    ref, _ = offline(lib, 5, k0)
    np.testing.assert_allclose(window[mask], ref[mask], atol=0.05)  # one-sided next to the gap


def test_query_beyond_newest_holds_it_and_masks(lib):
    pos, quat, joints = clip_arrays(lib, 5)
    k = 100
    stream = ReferenceStream(lookahead=L)
    push_all(stream, pos, quat, joints, np.arange(len(pos)) * DT, range(k + 1))
    window, mask, q_ref = stream.window((k + 3) * DT)
    np.testing.assert_array_equal(mask, np.arange(-L, L + 1) <= -3)
    np.testing.assert_array_equal(window[L - 3:], np.broadcast_to(window[L - 3], (L + 4, 38)))
    np.testing.assert_allclose(q_ref, joints[k], atol=1e-6)
    assert stream.stats.held_slots == L + 3
    ref, _ = offline(lib, 5, k)
    np.testing.assert_allclose(window[: L - 3], ref[3:L], atol=1e-4)  # frames k-7 .. k-1
    # the newest frame itself: one-sided differences, as at the end of an offline clip
    p, q = torch.from_numpy(pos[: k + 1]).double(), torch.from_numpy(quat[: k + 1]).double()
    v = quat_apply_inverse(q[-1], finite_difference(p, DT)[-1])
    w = quat_apply_inverse(q[-1], angular_velocity_from_quats(q, DT)[-1])
    np.testing.assert_allclose(window[L - 3, :6], torch.cat([v, w]).numpy(), atol=1e-4)


def test_query_before_oldest_holds_it_and_default_time_is_newest(lib):
    pos, quat, joints = clip_arrays(lib, 5)
    stream = ReferenceStream(lookahead=0)
    push_all(stream, pos, quat, joints, np.arange(len(pos)) * DT, range(30, 60))
    window, mask, _ = stream.window(33 * DT)
    np.testing.assert_array_equal(mask, (np.arange(-L, L + 1) >= -3) & (np.arange(-L, L + 1) <= 0))
    np.testing.assert_array_equal(window[: L - 3], np.broadcast_to(window[L - 3], (L - 3, 38)))
    window, mask, q_ref = stream.window()  # t = newest − lookahead·dt
    np.testing.assert_array_equal(mask, np.arange(-L, L + 1) <= 0)
    np.testing.assert_allclose(q_ref, joints[59], atol=1e-6)


# ------------------------------------------------------------------ input validation
GOOD = {"root_pos": np.zeros(3), "root_quat": np.array([1.0, 0, 0, 0]), "joint_pos": np.zeros(29)}


@pytest.mark.parametrize(
    "change, match",
    [
        ({"root_pos": np.zeros(4)}, r"root_pos must have shape \(3,\)"),
        ({"root_quat": np.zeros((1, 4))}, r"root_quat must have shape \(4,\)"),
        ({"joint_pos": np.zeros(28)}, r"joint_pos must have shape \(29,\)"),
        ({"joint_pos": np.r_[np.zeros(28), np.nan]}, "joint_pos contains non-finite"),
        ({"root_pos": np.array([0.0, np.inf, 0.0])}, "root_pos contains non-finite"),
        ({"root_quat": np.zeros(4)}, "root_quat must be a non-zero quaternion"),
        ({"root_pos": "abc"}, "root_pos must be numeric"),
        ({"timestamp": float("nan")}, "timestamp must be finite"),
        ({"timestamp": None}, "needs source_dt"),
    ],
)
def test_bad_input_raises_naming_the_problem(change, match):
    stream = ReferenceStream()
    with pytest.raises(ValueError, match=match):
        stream.push(**{**GOOD, "timestamp": 0.0, **change})
    assert len(stream) == 0 and stream.stats.accepted == 0
    with pytest.raises(RuntimeError, match="before any frame"):
        stream.window(0.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"lookahead": L + 1}, "lookahead"),
        ({"control_dt": 0.0}, "control_dt"),
        ({"max_gap_s": -1.0}, "max_gap_s"),
        ({"buffer_s": 0.1}, "buffer_s"),
        ({"source_dt": 0.0}, "source_dt"),
    ],
)
def test_bad_construction_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ReferenceStream(**kwargs)


def test_quaternion_is_normalised_and_source_dt_stamps_frames():
    stream = ReferenceStream(source_dt=1 / 30)
    for _ in range(3):
        assert stream.push(GOOD["root_pos"], [2.0, 0, 0, 0], GOOD["joint_pos"]) == "accepted"
    assert stream.newest_time == pytest.approx(2 / 30)
    window, _, _ = stream.window()
    np.testing.assert_allclose(window[:, 6:9], np.broadcast_to([0, 0, -1.0], (2 * L + 1, 3)), atol=1e-6)


# ------------------------------------------------------------------ simulated link
def _link(lib, clip=5, **kwargs) -> SimulatedLink:
    return SimulatedLink(*clip_arrays(lib, clip), fps=50.0, **kwargs)


def test_simulated_link_is_seeded_and_reorders_with_jitter(lib):
    a, b = _link(lib, latency_s=0.03, jitter_s=0.05, rng=1), _link(lib, latency_s=0.03, jitter_s=0.05, rng=1)
    stamps = np.array([e.timestamp for e in a.events])
    arrivals = np.array([e.arrival_time for e in a.events])
    assert stamps.tolist() == [e.timestamp for e in b.events]
    assert arrivals.tolist() == [e.arrival_time for e in b.events]
    assert arrivals.tolist() != [e.arrival_time for e in _link(lib, latency_s=0.03, jitter_s=0.05, rng=2).events]
    assert np.all(np.diff(arrivals) >= 0) and np.any(np.diff(stamps) < 0)  # out of order
    assert np.all(arrivals - stamps >= 0.03) and np.all(arrivals - stamps <= 0.08)
    assert np.all(np.diff([e.timestamp for e in _link(lib, jitter_s=0.01, rng=1).events]) > 0)
    lossy = _link(lib, drop_prob=0.2, rng=3)
    assert len(lossy.events) + lossy.dropped == int(lib.clip_length[5]) and 40 < lossy.dropped < 130


@pytest.mark.parametrize("drop_prob", [0.0, 0.1])
def test_control_loop_over_jittery_link_matches_offline(lib, drop_prob):
    """50 Hz loop, playback 5 frames (> latency + jitter) plus L+1 frames behind real time."""
    link = _link(lib, latency_s=0.03, jitter_s=0.05, drop_prob=drop_prob, rng=0)
    stream = ReferenceStream(lookahead=L)
    lag = 5 + L + 1
    errors, masks = [], []
    for step in range(int(lib.clip_length[5]) - L - 2 + lag):
        link.deliver(stream, step * DT)
        k = step - lag
        if k >= L + 1:
            window, mask, _ = stream.window(k * DT)
            errors.append(np.abs(window - offline(lib, 5, k)[0]).max())
            masks.append(mask.all())
    assert stream.stats.late == 0 and stream.stats.reordered > 0
    if drop_prob == 0:
        assert all(masks) and max(errors) < 1e-4 and stream.stats.accepted == len(link.events)
    else:  # single drops interpolate within max_gap_s; a run of > 4 drops may mask slots
        assert np.mean(masks) > 0.9 and np.median(errors) < 0.04 and max(errors) < 0.2


# ------------------------------------------------------------------ deployment constraint
def test_streaming_does_not_import_torch():
    code = "import rgmt.deploy.streaming, sys; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
