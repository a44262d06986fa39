"""Real-time reference streaming for teleoperation: irregular pose arrivals → the policy's window.

A teleoperation source (mocap, a retargeter, a VR rig) sends root poses and joint positions at
its own rate, with jitter, drops and reordering. The policy wants, at every 50 Hz control step,
exactly what it was trained on: the command window ``[2L+1, 38]`` and its mask ``[2L+1]`` of
:class:`rgmt.transforms.CommandWindow`, where slot ``j`` (``-L..L``, index ``j + L``) is the
reference at time ``t + j·dt`` and a command frame is ``[v_root (3), ω_root (3), gravity (3),
q_ref (29)]``, velocities and gravity in the root (body) frame.

:class:`ReferenceStream` buffers the frames in timestamp order and, for a playback time ``t``,
resamples the poses on the control grid and differentiates them exactly like the offline data
(``rgmt.motion.preprocess.build_clip``), so a stream of the library's own 50 Hz frames reproduces
the library's window. Semantics, chosen to mirror the offline padding convention:

* **slot time** ``s_j = t + j·dt`` is clamped to ``[oldest, newest]`` buffered timestamps: a slot
  outside holds the oldest / newest frame (its whole command frame, as the offline window repeats
  a clip's edge frame) and is masked ``False``. No extrapolation.
* **interpolation**: between two buffered frames positions and joints are lerped and the root
  quaternion slerped. If the two frames are more than ``max_gap_s`` apart the slot is still
  interpolated but masked ``False`` (a *gap slot*).
* **velocities**: central differences of the resampled poses at ``s ± dt``; one-sided where a
  neighbour is not usable (outside the buffered frames, e.g. not arrived yet, or bridged across a
  gap), zero when neither is — causal: nothing that has not arrived is ever used.
* **lookahead** ``k`` (``-L..L``): slots with offset ``> k`` hold slot ``k``'s command frame and
  are masked ``False`` (``CommandWindow(lookahead=k)``); ``q_ref`` is the current slot's joints.
* **late / duplicate**: a frame older than :attr:`ReferenceStream.horizon` cannot affect any
  future window and is dropped (``"late"``); a frame whose timestamp equals a buffered one (to
  1 µs) is dropped (``"duplicate"``, the first one wins). Anything else is inserted in order
  (``"accepted"``, or ``"reordered"`` when it arrived after a newer frame).

Only numpy and :mod:`rgmt.deploy.npmath` are used (the deploy package is torch-free).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from rgmt.deploy.npmath import (
    angular_velocity_world,
    projected_gravity,
    quat_apply_inverse,
    quat_normalize,
    quat_slerp,
)

__all__ = ["COMMAND_DIM", "NUM_JOINTS", "Arrival", "ReferenceStream", "SimulatedLink", "StreamStats", "streamed_commands"]

NUM_JOINTS = 29
COMMAND_DIM = 9 + NUM_JOINTS
TIME_EPS = 1e-6  # s; timestamps this close are the same instant (absorbs k·dt rounding)

# Layout of a buffered pose row: root position, root quaternion (wxyz), joint positions.
_POS, _QUAT, _JOINTS = slice(0, 3), slice(3, 7), slice(7, 7 + NUM_JOINTS)
_POSE_DIM = 7 + NUM_JOINTS


@dataclass
class StreamStats:
    """Counters for monitoring a link; slot counters only count slots the policy may see
    (offset ≤ lookahead), so a healthy stream keeps them at zero."""

    accepted: int = 0  # frames stored (in order or reordered)
    reordered: int = 0  # stored frames that arrived after a newer one
    late: int = 0  # dropped: older than the horizon
    duplicate: int = 0  # dropped: timestamp already buffered
    gaps: int = 0  # stored frames that came > max_gap_s after the previous newest frame
    windows: int = 0  # window() calls
    gap_slots: int = 0  # visible slots masked because they bridge a gap > max_gap_s
    held_slots: int = 0  # visible slots masked because they lie outside the buffered frames

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


def _vector(name: str, value, size: int) -> np.ndarray:
    """float64 copy of ``value`` with shape ``(size,)``, finite; the errors name the argument."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be numeric, got {type(value).__name__} ({err})") from err
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} contains non-finite values (NaN or inf): {arr}")
    return arr


class ReferenceStream:
    """Timestamp-ordered buffer of streamed reference frames, resampled into command windows.

    Args:
        control_dt: policy period (s); the window's slot spacing (0.02 s, 50 Hz, as in training).
        half_length: L; windows have 2L+1 slots.
        lookahead: newest offset shown to the policy (``-L..L``); 0 is causal teleoperation.
        max_gap_s: largest spacing of two frames that still interpolates into a valid slot.
        buffer_s: frames older than ``newest − buffer_s`` are dropped even without window calls,
            which bounds memory and is how far playback may lag the newest frame.
        source_dt: period used to timestamp frames pushed without a timestamp
            (``k·source_dt`` for the k-th push, counting from 0).
    """

    def __init__(
        self,
        control_dt: float = 0.02,
        half_length: int = 10,
        lookahead: int = 0,
        max_gap_s: float = 0.1,
        buffer_s: float = 1.0,
        source_dt: float | None = None,
    ):
        if not control_dt > 0:
            raise ValueError(f"control_dt must be > 0, got {control_dt}")
        if int(half_length) != half_length or half_length < 0:
            raise ValueError(f"half_length must be an integer >= 0, got {half_length}")
        L = int(half_length)
        if int(lookahead) != lookahead or not -L <= lookahead <= L:
            raise ValueError(f"lookahead must be an integer in [-{L}, {L}], got {lookahead}")
        if not max_gap_s > 0:
            raise ValueError(f"max_gap_s must be > 0, got {max_gap_s}")
        if not buffer_s >= 2 * (L + 1) * control_dt:
            raise ValueError(f"buffer_s must be >= 2·(L+1)·control_dt = {2 * (L + 1) * control_dt:g} s to hold a window, got {buffer_s}")
        if source_dt is not None and not source_dt > 0:
            raise ValueError(f"source_dt must be > 0 or None, got {source_dt}")
        self.control_dt = float(control_dt)
        self.half_length = L
        self.lookahead = int(lookahead)
        self.max_gap_s = float(max_gap_s)
        self.buffer_s = float(buffer_s)
        self.source_dt = None if source_dt is None else float(source_dt)
        self.offsets = np.arange(-L, L + 1)
        self.reset()

    def reset(self) -> None:
        """Forget all frames, the horizon and the counters (a new teleoperation session)."""
        self._t = np.empty(0)
        self._x = np.empty((0, _POSE_DIM))
        self._pushes = 0
        self._horizon = -np.inf
        self.stats = StreamStats()
        # root quaternion (wxyz) of the frame the last window's q_ref comes from, for policies that
        # read the reference root orientation (rgmt.deploy.mujoco_runner)
        self.root_quat: np.ndarray | None = None

    # ------------------------------------------------------------------ buffer facts
    def __len__(self) -> int:
        return len(self._t)

    @property
    def oldest_time(self) -> float | None:
        return float(self._t[0]) if len(self._t) else None

    @property
    def newest_time(self) -> float | None:
        return float(self._t[-1]) if len(self._t) else None

    @property
    def horizon(self) -> float:
        """Oldest timestamp still accepted; only moves forward. It is the later of
        ``newest − buffer_s`` and ``t − (L+1)·dt − max_gap_s`` of the latest window(t): a frame
        older than that could only ever fill a masked slot."""
        return float(self._horizon)

    # ------------------------------------------------------------------ input
    def push(self, root_pos, root_quat, joint_pos, timestamp: float | None = None) -> str:
        """Insert one frame; returns ``"accepted"``, ``"reordered"``, ``"late"`` or ``"duplicate"``.

        Raises ``ValueError`` for wrong shapes, non-finite values or a zero quaternion, before
        anything is stored or counted.
        """
        pos = _vector("root_pos", root_pos, 3)
        quat = _vector("root_quat", root_quat, 4)
        joints = _vector("joint_pos", joint_pos, NUM_JOINTS)
        if np.linalg.norm(quat) < 1e-6:
            raise ValueError(f"root_quat must be a non-zero quaternion (wxyz), got {quat}")
        ts = self._timestamp(timestamp)
        self._pushes += 1
        return self._insert(ts, np.concatenate([pos, quat_normalize(quat), joints]))

    def _timestamp(self, timestamp: float | None) -> float:
        if timestamp is None:
            if self.source_dt is None:
                raise ValueError("push() without a timestamp needs source_dt at construction")
            return self._pushes * self.source_dt
        try:
            ts = float(timestamp)
        except (TypeError, ValueError) as err:
            raise ValueError(f"timestamp must be a float (s), got {timestamp!r}") from err
        if not np.isfinite(ts):
            raise ValueError(f"timestamp must be finite, got {ts}")
        return ts

    def _insert(self, ts: float, row: np.ndarray) -> str:
        if ts < self._horizon:
            self.stats.late += 1
            return "late"
        i = int(np.searchsorted(self._t, ts))
        near = self._t[max(i - 1, 0): i + 1]
        if np.any(np.abs(near - ts) <= TIME_EPS):
            self.stats.duplicate += 1
            return "duplicate"
        newest = self.newest_time
        self._t = np.insert(self._t, i, ts)
        self._x = np.insert(self._x, i, row, axis=0)
        self.stats.accepted += 1
        reordered = newest is not None and ts < newest
        self.stats.reordered += reordered
        self.stats.gaps += newest is not None and ts - newest > self.max_gap_s + TIME_EPS
        self._advance_horizon(self._t[-1] - self.buffer_s)
        return "reordered" if reordered else "accepted"

    def _advance_horizon(self, horizon: float) -> None:
        """Move the horizon forward and drop frames before it, keeping the last one at or before
        it: that frame still brackets (interpolates) the slot times just after the horizon."""
        self._horizon = max(self._horizon, horizon)
        keep = int(np.searchsorted(self._t, self._horizon, side="right")) - 1
        if keep > 0:
            self._t, self._x = self._t[keep:], self._x[keep:]

    # ------------------------------------------------------------------ output
    def window(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(command_window float32 [2L+1, 38], mask bool [2L+1], q_ref float32 [29])`` at
        playback time ``t`` (default ``newest − lookahead·dt``: the freshest window whose
        lookahead slots are all real data).

        Playback time should not go backwards: each call moves the horizon to
        ``t − (L+1)·dt − max_gap_s`` and frames before it are dropped.
        """
        if not len(self._t):
            raise RuntimeError("window() before any frame was pushed")
        dt, L, k = self.control_dt, self.half_length, self.lookahead
        t = self._t[-1] - k * dt if t is None else float(t)
        if not np.isfinite(t):
            raise ValueError(f"t must be finite, got {t}")
        wanted = t + self.offsets * dt
        slot_t = np.clip(wanted, self._t[0], self._t[-1])
        inside = np.abs(wanted - slot_t) <= TIME_EPS
        pose, covered, bridged = self._resample(np.concatenate([slot_t - dt, slot_t, slot_t + dt]))
        prev, cur, nxt = np.split(pose, 3)
        (c_prev, _, c_next), (b_prev, gap, b_next) = np.split(covered, 3), np.split(bridged, 3)
        # A neighbour across a gap is only used by a slot that bridges the gap itself (masked).
        command = _commands(prev, cur, nxt, c_prev & (~b_prev | gap), c_next & (~b_next | gap), dt)
        valid = inside & ~gap
        visible = self.offsets <= k
        command = np.where(visible[:, None], command, command[L + k])
        mask = valid & visible
        self._count(visible, inside, gap)
        self._advance_horizon(t - (L + 1) * dt - self.max_gap_s)
        command = command.astype(np.float32)
        self.root_quat = cur[L + min(k, 0), _QUAT].copy()  # the root orientation of q_ref's slot
        return command, mask, command[L, 9:].copy()

    def _count(self, visible: np.ndarray, inside: np.ndarray, gap: np.ndarray) -> None:
        self.stats.windows += 1
        self.stats.held_slots += int((visible & ~inside).sum())
        self.stats.gap_slots += int((visible & inside & gap).sum())

    def _resample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poses [N, 36] at ``times`` (held outside the buffered frames), whether each time is
        ``covered`` by them (not held), and whether it is ``bridged`` across a gap > max_gap_s."""
        ts, n = self._t, len(self._t)
        i0 = np.searchsorted(ts, times + TIME_EPS, side="right") - 1  # last frame at or before
        before = i0 < 0
        i0 = np.clip(i0, 0, n - 1)
        i1 = np.minimum(i0 + 1, n - 1)
        exact = ~before & (np.abs(times - ts[i0]) <= TIME_EPS)
        after = ~before & ~exact & (i0 == n - 1)
        between = ~before & ~exact & ~after
        span = ts[i1] - ts[i0]
        w = np.where(between, (times - ts[i0]) / np.where(between, span, 1.0), 0.0).clip(0.0, 1.0)
        x0, x1 = self._x[i0], self._x[i1]
        pose = x0 + w[:, None] * (x1 - x0)
        pose[:, _QUAT] = quat_slerp(x0[:, _QUAT], x1[:, _QUAT], w)
        return pose, exact | between, between & (span > self.max_gap_s + TIME_EPS)


def _commands(prev, cur, nxt, ok_prev, ok_next, dt: float) -> np.ndarray:
    """Command frames [S, 38] from poses at ``s − dt``, ``s``, ``s + dt`` (``build_clip``'s
    formulas): central differences where both neighbours are usable, one-sided otherwise."""
    a = np.where(ok_next[:, None], nxt, cur)
    b = np.where(ok_prev[:, None], prev, cur)
    steps = (dt * (ok_next.astype(np.float64) + ok_prev))[:, None]
    steps = np.where(steps > 0, steps, 1.0)  # a == b then: zero velocity
    q = cur[:, _QUAT]
    lin_w = (a[:, _POS] - b[:, _POS]) / steps
    ang_w = angular_velocity_world(b[:, _QUAT], a[:, _QUAT], steps)
    return np.concatenate(
        [quat_apply_inverse(q, lin_w), quat_apply_inverse(q, ang_w), projected_gravity(q), cur[:, _JOINTS]], axis=-1
    )


# ---------------------------------------------------------------------------------------------
# Simulated network link (demos and tests)
# ---------------------------------------------------------------------------------------------
class Arrival(NamedTuple):
    arrival_time: float  # receiver clock (s)
    timestamp: float  # sender's frame time (s)
    root_pos: np.ndarray
    root_quat: np.ndarray
    joint_pos: np.ndarray


class SimulatedLink:
    """A recorded clip sent over a lossy link: the arrival events a live source would produce.

    Frame ``i`` is stamped ``start_time + i / fps`` and arrives ``latency_s + U(0, jitter_s)``
    later unless dropped (probability ``drop_prob``); ``jitter_s`` above the frame period makes
    arrivals out of order. ``rng`` (seed or ``numpy.random.Generator``) makes it reproducible.
    """

    def __init__(
        self,
        root_pos,
        root_quat,
        joint_pos,
        fps: float,
        latency_s: float = 0.0,
        jitter_s: float = 0.0,
        drop_prob: float = 0.0,
        rng: int | np.random.Generator | None = None,
        start_time: float = 0.0,
    ):
        pos, quat, joints = (np.asarray(a, dtype=np.float64) for a in (root_pos, root_quat, joint_pos))
        T = len(pos)
        for name, arr, d in (("root_pos", pos, 3), ("root_quat", quat, 4), ("joint_pos", joints, NUM_JOINTS)):
            if arr.shape != (T, d):
                raise ValueError(f"{name} must have shape ({T}, {d}), got {arr.shape}")
        if not fps > 0 or latency_s < 0 or jitter_s < 0 or not 0 <= drop_prob < 1:
            raise ValueError(f"need fps > 0, latency_s >= 0, jitter_s >= 0, 0 <= drop_prob < 1 (got {fps}, {latency_s}, {jitter_s}, {drop_prob})")
        rng = np.random.default_rng(rng)
        stamps = start_time + np.arange(T) / fps
        arrival = stamps + latency_s + rng.uniform(0.0, 1.0, T) * jitter_s
        sent = np.flatnonzero(rng.random(T) >= drop_prob)
        order = sent[np.argsort(arrival[sent], kind="stable")]
        self.events = [Arrival(float(arrival[i]), float(stamps[i]), pos[i], quat[i], joints[i]) for i in order]
        self.dropped = T - len(sent)
        self._cursor = 0

    def deliver(self, stream: ReferenceStream, now: float) -> list[str]:
        """Push every not yet delivered event that has arrived by ``now``; their statuses."""
        out = []
        while self._cursor < len(self.events) and self.events[self._cursor].arrival_time <= now:
            e = self.events[self._cursor]
            out.append(stream.push(e.root_pos, e.root_quat, e.joint_pos, e.timestamp))
            self._cursor += 1
        return out


def streamed_commands(link: SimulatedLink, stream: ReferenceStream, delay_s: float, start_time: float = 0.0):
    """A command source for :func:`rgmt.deploy.mujoco_runner.run_clip` fed by a live link.

    At control step ``k`` the robot tracks reference time ``start_time + k·dt`` while the wall
    clock reads ``delay_s`` later: every frame that has arrived by then is pushed, and the window
    is taken at the reference time. ``delay_s`` is the playback delay a teleoperation setup pays
    for latency, jitter and any look-ahead the policy wants.
    """
    dt = stream.control_dt

    def source(k: int):
        t = start_time + k * dt
        link.deliver(stream, now=t + delay_s)
        return (*stream.window(t), stream.root_quat)

    return source
