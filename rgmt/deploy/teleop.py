"""Network teleoperation source: reference poses over UDP into a :class:`ReferenceStream`.

Message format, version 1 (one pose per UDP datagram, little-endian, exactly 164 bytes)::

    offset size type       field
         0    4 bytes      magic b"RGMT"
         4    1 uint8      version (1)
         5    1 uint8      message type (1: pose)
         6    2 uint16     flags (0; reserved)
         8    4 uint32     sequence number (sender's counter; informational)
        12    8 float64    timestamp, seconds on the sender's clock (monotonic, any origin)
        20   12 float32×3  root (pelvis) position in the world frame, m
        32   16 float32×4  root quaternion, wxyz, world frame
        48  116 float32×29 joint positions, rad, in rgmt's joint order (rgmt.deploy.unitree.G1_MOTOR_JOINTS)

The receiver (:class:`PoseReceiver`) binds ``127.0.0.1`` unless told otherwise, never blocks,
reads at most ``max_per_poll`` datagrams per call, and counts and drops what it cannot use:
``truncated`` (shorter than 164 bytes), ``oversized`` (longer), ``bad_magic``, ``wrong_version``
(or an unknown message type), ``malformed`` (non-finite numbers, a zero quaternion) and
``overflow`` (more than ``max_frames`` frames buffered). The stream's own counters (``late``,
``duplicate``, ``reordered``) say what happened to the well-formed ones. Memory is bounded by the
stream's ``buffer_s`` and ``max_frames``; the socket's receive buffer is the kernel's.

Timestamps: the stream holds the sender's timestamps; the offset between the sender's clock and
this machine's ``time.monotonic()`` is the smallest ``arrival - timestamp`` seen (the least
delayed message), and the controller plays back ``delay_s`` behind now on the sender's clock
(``playback_time``), which absorbs latency and jitter.
"""

from __future__ import annotations

import socket
import struct
import time
from dataclasses import asdict, dataclass

import numpy as np

from rgmt.deploy.streaming import NUM_JOINTS, ReferenceStream

__all__ = ["MAGIC", "VERSION", "MESSAGE_SIZE", "DEFAULT_PORT", "encode_pose", "decode_pose", "PoseReceiver", "ReceiverStats", "MessageError"]

MAGIC = b"RGMT"
VERSION = 1
TYPE_POSE = 1
DEFAULT_PORT = 15025
_HEADER = struct.Struct("<4sBBHId")
_BODY = struct.Struct(f"<{3 + 4 + NUM_JOINTS}f")
MESSAGE_SIZE = _HEADER.size + _BODY.size  # 164


class MessageError(ValueError):
    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind


def encode_pose(seq: int, timestamp: float, root_pos, root_quat, joint_pos, version: int = VERSION) -> bytes:
    body = np.concatenate([np.asarray(root_pos, np.float64).reshape(3), np.asarray(root_quat, np.float64).reshape(4),
                           np.asarray(joint_pos, np.float64).reshape(NUM_JOINTS)])
    return _HEADER.pack(MAGIC, version, TYPE_POSE, 0, int(seq) & 0xFFFFFFFF, float(timestamp)) + _BODY.pack(*body)


def decode_pose(data: bytes) -> tuple[int, float, np.ndarray, np.ndarray, np.ndarray]:
    """``(seq, timestamp, root_pos, root_quat, joint_pos)``; :class:`MessageError` with ``kind`` otherwise."""
    n = len(data)
    if n < MESSAGE_SIZE:
        if n >= 5 and data[:4] == MAGIC and data[4] != VERSION:
            raise MessageError("wrong_version", f"version {data[4]}, this receiver reads {VERSION}")
        raise MessageError("truncated", f"{n} bytes, a pose message has {MESSAGE_SIZE}")
    if n > MESSAGE_SIZE:
        raise MessageError("oversized", f"{n} bytes, a pose message has {MESSAGE_SIZE}")
    magic, version, kind, _flags, seq, ts = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise MessageError("bad_magic", f"starts with {magic!r}")
    if version != VERSION or kind != TYPE_POSE:
        raise MessageError("wrong_version", f"version {version} type {kind}, this receiver reads version {VERSION} type {TYPE_POSE}")
    body = np.array(_BODY.unpack_from(data, _HEADER.size), dtype=np.float64)
    if not np.isfinite(ts) or not np.isfinite(body).all():
        raise MessageError("malformed", "NaN or inf in the timestamp or pose")
    quat = body[3:7]
    if np.linalg.norm(quat) < 1e-6:
        raise MessageError("malformed", "zero root quaternion")
    return seq, float(ts), body[:3], quat, body[7:]


@dataclass
class ReceiverStats:
    datagrams: int = 0
    truncated: int = 0
    oversized: int = 0
    bad_magic: int = 0
    wrong_version: int = 0
    malformed: int = 0
    overflow: int = 0

    @property
    def rejected(self) -> int:
        return self.truncated + self.oversized + self.bad_magic + self.wrong_version + self.malformed + self.overflow

    def as_dict(self) -> dict:
        return {**asdict(self), "rejected": self.rejected}


class PoseReceiver:
    """Non-blocking UDP receiver feeding ``stream`` with sender timestamps mapped to local time."""

    def __init__(self, stream: ReferenceStream, port: int = DEFAULT_PORT, host: str = "127.0.0.1",
                 max_per_poll: int = 256, max_frames: int = 4096, clock=time.monotonic):
        self.stream, self.max_per_poll, self.max_frames, self.clock = stream, int(max_per_poll), int(max_frames), clock
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, int(port)))
        self.sock.setblocking(False)
        self.address = self.sock.getsockname()
        self.stats = ReceiverStats()
        self.offset: float | None = None  # local time - sender time, fixed by the first accepted pose
        self.last_accepted: float | None = None  # local time of the last accepted pose

    def poll(self) -> int:
        """Read what has arrived (at most ``max_per_poll`` datagrams); the number of poses stored."""
        stored = 0
        for _ in range(self.max_per_poll):
            try:
                data = self.sock.recv(MESSAGE_SIZE + 1)  # one byte more shows an oversized datagram
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP errors surfaced on the socket: count nothing, keep going
                continue
            self.stats.datagrams += 1
            try:
                _, ts, pos, quat, joints = decode_pose(data)
            except MessageError as err:
                setattr(self.stats, err.kind, getattr(self.stats, err.kind) + 1)
                continue
            if len(self.stream) >= self.max_frames:
                self.stats.overflow += 1
                continue
            now = self.clock()
            try:
                status = self.stream.push(pos, quat, joints, ts)
            except ValueError:
                self.stats.malformed += 1
                continue
            if status in ("accepted", "reordered"):
                stored += 1
                self.last_accepted = now
                # local time - sender time: the least delayed message gives the best estimate (one
                # that waited in the socket's queue before the first poll must not delay playback)
                self.offset = now - ts if self.offset is None else min(self.offset, now - ts)
        return stored

    def playback_time(self, delay_s: float) -> float | None:
        """The sender's time ``delay_s`` behind now: where the stream (sender timestamps) is read
        (None before the first pose)."""
        return None if self.offset is None else self.clock() - self.offset - delay_s

    def close(self) -> None:
        self.sock.close()

    def counts(self) -> dict:
        return {"receiver": self.stats.as_dict(), "stream": self.stream.stats.as_dict()}


# ---------------------------------------------------------------------------------------------
# Sender side: replay a recorded clip as a live source (tests, demos, recipes/teleop_replay.py)
# ---------------------------------------------------------------------------------------------
BAD_KINDS = ("truncated", "oversized", "bad_magic", "wrong_version", "malformed")


def resample_poses(root_pos, root_quat, joint_pos, fps_in: float, fps_out: float):
    """``(times, root_pos, root_quat, joint_pos)`` of a clip resampled to ``fps_out`` (lerp / slerp)."""
    from rgmt.deploy.npmath import quat_slerp

    n = len(root_pos)
    times = np.arange(0.0, (n - 1) / fps_in + 1e-9, 1.0 / fps_out)
    x = times * fps_in
    i0 = np.minimum(np.floor(x).astype(int), n - 2)
    w = (x - i0)[:, None]
    lerp = lambda a: a[i0] + w * (a[i0 + 1] - a[i0])  # noqa: E731
    return times, lerp(root_pos), quat_slerp(root_quat[i0], root_quat[i0 + 1], w[:, 0]), lerp(joint_pos)


def bad_message(kind: str, good: bytes) -> bytes:
    """A message of one of the :data:`BAD_KINDS` made from a good one (what a receiver must drop)."""
    if kind == "truncated":
        return good[: len(good) // 2]
    if kind == "oversized":
        return good + b"\0" * 64
    if kind == "bad_magic":
        return b"XXXX" + good[4:]
    if kind == "wrong_version":
        return good[:4] + bytes([VERSION + 1]) + good[5:]
    if kind == "malformed":
        return good[:_HEADER.size] + struct.pack("<f", float("nan")) + good[_HEADER.size + 4:]
    raise ValueError(f"unknown bad message kind {kind!r}, one of {BAD_KINDS}")


def replay(root_pos, root_quat, joint_pos, fps_in: float, port: int = DEFAULT_PORT, host: str = "127.0.0.1",
           fps_out: float = 30.0, jitter_s: float = 0.0, drop_prob: float = 0.0, bad_every: int = 0,
           seed: int = 0, clock=time.monotonic, stop=None) -> dict:
    """Send a clip as pose messages at ``fps_out`` in real time, each ``U(0, jitter_s)`` late (more
    than a period reorders them), dropping each with ``drop_prob``, and after every ``bad_every``-th
    good message one bad message (cycling through :data:`BAD_KINDS`). Returns what was sent."""
    times, pos, quat, joints = resample_poses(np.asarray(root_pos), np.asarray(root_quat), np.asarray(joint_pos), fps_in, fps_out)
    rng = np.random.default_rng(seed)
    send_at = times + rng.uniform(0.0, 1.0, len(times)) * jitter_s
    keep = rng.random(len(times)) >= drop_prob
    order = np.argsort(send_at, kind="stable")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = {"poses": 0, "dropped": int((~keep).sum()), "reordered": 0, **dict.fromkeys(BAD_KINDS, 0)}
    t0, newest, n_good = clock(), -1, 0
    try:
        for i in order:
            if stop is not None and stop.is_set():
                break
            delay = t0 + send_at[i] - clock()
            if delay > 0:
                time.sleep(delay)
            if not keep[i]:
                continue
            msg = encode_pose(i, t0 + times[i], pos[i], quat[i], joints[i])
            sock.sendto(msg, (host, port))
            sent["last_send_time"] = clock()
            sent["poses"] += 1
            sent["reordered"] += int(i < newest)
            newest = max(newest, i)
            n_good += 1
            if bad_every and n_good % bad_every == 0:
                kind = BAD_KINDS[(n_good // bad_every - 1) % len(BAD_KINDS)]
                sock.sendto(bad_message(kind, msg), (host, port))
                sent[kind] += 1
    finally:
        sock.close()
    sent["bad"] = sum(sent[k] for k in BAD_KINDS)
    return sent
