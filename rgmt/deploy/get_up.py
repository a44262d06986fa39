"""Getting up on the robot: the get-up reference of a policy trained with one, from the IMU alone.

A policy trained with ``FallRecoveryConfig.get_up_reference`` learned to get up by tracking
recorded get-ups (:mod:`rgmt.envs.get_up_reference`); on the robot it needs the same reference
when it falls. :class:`GetUpSwitch` gives it: when the pelvis tilts beyond ``fall_tilt_deg`` it
picks a get-up segment by the fallen posture (gravity in the pelvis frame, as in training) and
the controller feeds the policy that segment's command window instead of the user's, frame by
frame, then its last, standing frame. Once the segment has played and the pelvis has stayed
within ``up_tilt_deg`` of upright for ``up_hold_s``, the user's motion resumes where it paused.
Not up within ``window_s`` (training's recovery window) → :attr:`GetUpSwitch.expired`, and the
controller goes to damping.

The segments' commands are in the body frame (velocities, gravity, joints), so nothing here
needs the robot's position; the reference root orientation (for policies that read it) is
turned about world z onto the robot at the fall. Training judges "up" against the user's frame
(heights and orientation); the robot has no height measurement, so here it is the pelvis tilt
and the segment's end.

The file is written by :func:`rgmt.motion.get_up.export_get_up` (the release does it); numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rgmt.deploy.npmath import projected_gravity, quat_conjugate, quat_mul, quat_normalize
from rgmt.deploy.reference import window_frames
from rgmt.errors import MotionFileError, brief, require_file

__all__ = ["GetUpReferences", "GetUpSwitch", "load_get_up", "tilt_deg"]

_FIELDS = ("command", "joint_pos", "root_quat", "piece_offset", "piece_first", "piece_clip_length", "segment_piece",
           "segment_start", "segment_end", "posture", "nearest", "fps")
_HINT = "write it with rgmt.motion.get_up.export_get_up (recipes/release.py does for a policy trained with a get-up reference)"


def tilt_deg(quat: np.ndarray) -> float:
    """Angle between the pelvis z axis and world z (degrees), quat wxyz."""
    g = projected_gravity(quat_normalize(np.asarray(quat, dtype=np.float64)))
    return float(np.degrees(np.arccos(np.clip(-g[2], -1.0, 1.0))))


@dataclass
class GetUpReferences:
    """The get-up segments and the frames their command windows reach (see the module docstring)."""

    command: np.ndarray  # [F, 38]
    joint_pos: np.ndarray  # [F, 29]
    root_quat: np.ndarray  # [F, 4]
    piece_offset: np.ndarray  # [P] first row of each piece
    piece_first: np.ndarray  # [P] its clip frame
    piece_clip_length: np.ndarray  # [P] frames of its clip (the window's edges)
    segment_piece: np.ndarray  # [K]
    segment_start: np.ndarray  # [K] clip frames
    segment_end: np.ndarray  # [K]
    posture: np.ndarray  # [K, 3] gravity in the pelvis frame at the start
    nearest: int
    fps: float

    def __len__(self) -> int:
        return len(self.segment_start)

    def choose(self, gravity: np.ndarray, u: float) -> int:
        """One of the ``nearest`` segments whose posture is closest to ``gravity`` (picked by ``u`` in [0, 1))."""
        d = np.linalg.norm(self.posture - np.asarray(gravity, dtype=np.float64), axis=1)
        k = max(1, min(int(self.nearest), len(d)))
        near = np.argsort(d, kind="stable")[:k]
        return int(near[min(int(u * k), k - 1)])

    def row(self, segment: int, frame: int | np.ndarray) -> np.ndarray:
        p = self.segment_piece[segment]
        return self.piece_offset[p] + np.clip(frame, 0, self.piece_clip_length[p] - 1) - self.piece_first[p]

    def window(self, segment: int, frame: int, half_length: int, lookahead: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Command frames ``frame - L .. frame + L`` of the segment's clip, with the training's
        convention (clamped to the clip, masked past its ends; ``CommandWindow``'s streaming rule)."""
        frames, valid = window_frames(frame, half_length, int(self.piece_clip_length[self.segment_piece[segment]]), lookahead)
        return self.command[self.row(segment, frames)].astype(np.float32), valid


def load_get_up(path: str | Path) -> GetUpReferences:
    """Read and check a get-up file (errors name the file and the field)."""
    path = require_file(path, "get-up references")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as err:
        raise MotionFileError(path, f"not a readable .npz file ({brief(err)})", _HINT) from None
    missing = [k for k in _FIELDS if k not in data.files]
    if missing:
        raise MotionFileError(path, f"missing fields {missing}", _HINT)
    a = {k: np.asarray(data[k]) for k in _FIELDS}
    f, k = len(a["command"]), len(a["segment_start"])
    if a["command"].shape[1:] != (38,) or a["joint_pos"].shape != (f, 29) or a["root_quat"].shape != (f, 4):
        raise MotionFileError(path, f"frame fields of shapes {a['command'].shape}, {a['joint_pos'].shape}, "
                                    f"{a['root_quat'].shape}; expected [F, 38], [F, 29], [F, 4]", _HINT)
    if k == 0 or a["posture"].shape != (k, 3) or len(a["segment_end"]) != k or len(a["segment_piece"]) != k:
        raise MotionFileError(path, f"{k} segments with postures {a['posture'].shape} and {len(a['segment_end'])} ends", _HINT)
    for name in ("command", "joint_pos", "root_quat", "posture"):
        if not np.isfinite(a[name]).all():
            raise MotionFileError(path, f"field {name!r} contains NaN or inf", _HINT)
    return GetUpReferences(
        command=a["command"].astype(np.float64), joint_pos=a["joint_pos"].astype(np.float64),
        root_quat=a["root_quat"].astype(np.float64), piece_offset=a["piece_offset"].astype(np.int64),
        piece_first=a["piece_first"].astype(np.int64), piece_clip_length=a["piece_clip_length"].astype(np.int64),
        segment_piece=a["segment_piece"].astype(np.int64), segment_start=a["segment_start"].astype(np.int64),
        segment_end=a["segment_end"].astype(np.int64), posture=a["posture"].astype(np.float64),
        nearest=int(a["nearest"]), fps=float(a["fps"]))


def _twist_z(q: np.ndarray) -> np.ndarray:
    """The rotation about world z closest to ``q`` (wxyz)."""
    t = np.array([q[0], 0.0, 0.0, q[3]])
    n = np.linalg.norm(t)
    return t / n if n > 1e-9 else np.array([1.0, 0.0, 0.0, 0.0])


class GetUpSwitch:
    """Fall → get-up segment → the user's motion (module docstring). One robot, one step at a time."""

    def __init__(self, references: GetUpReferences, half_length: int, lookahead: int | None = None, *,
                 control_dt: float = 0.02, fall_tilt_deg: float = 45.0, up_tilt_deg: float = 20.0, up_hold_s: float = 0.2,
                 window_s: float = 3.0, seed: int = 0):
        if not 0 < up_tilt_deg < fall_tilt_deg < 180:
            raise ValueError(f"need 0 < up_tilt_deg ({up_tilt_deg}) < fall_tilt_deg ({fall_tilt_deg}) < 180")
        if abs(references.fps * control_dt - 1.0) > 1e-6:
            raise ValueError(f"get-up references at {references.fps:g} fps for a {control_dt:g} s control step")
        self.refs, self.half_length, self.lookahead = references, int(half_length), lookahead
        self.fall_tilt_deg, self.up_tilt_deg = float(fall_tilt_deg), float(up_tilt_deg)
        self.up_hold_steps = max(1, int(round(up_hold_s / control_dt)))
        self.window_steps = max(1, int(round(window_s / control_dt)))
        self.rng = np.random.default_rng(seed)
        self.active, self.expired = False, False
        self.segment, self.frame, self.steps, self.up_steps = -1, 0, 0, 0
        self.events: list[dict] = []  # one per get-up: segment, steps, outcome
        self._turn = np.array([1.0, 0.0, 0.0, 0.0])

    def update(self, quat: np.ndarray) -> None:
        """Before a control step, with the IMU's pelvis quaternion: engage at a fall, release once up."""
        tilt = tilt_deg(quat)
        if not self.active:
            if tilt > self.fall_tilt_deg:
                g = projected_gravity(quat_normalize(np.asarray(quat, dtype=np.float64)))
                self.segment = self.refs.choose(g, float(self.rng.random()))
                self.frame = int(self.refs.segment_start[self.segment])
                first = self.refs.root_quat[self.refs.row(self.segment, self.frame)]
                self._turn = _twist_z(quat_mul(np.asarray(quat, dtype=np.float64), quat_conjugate(first)))
                self.active, self.steps, self.up_steps = True, 0, 0
            return
        done = self.frame >= self.refs.segment_end[self.segment]
        self.up_steps = self.up_steps + 1 if done and tilt < self.up_tilt_deg else 0
        if self.up_steps >= self.up_hold_steps:
            self.events.append({"segment": self.segment, "steps": self.steps, "outcome": "up"})
            self.active = False
        elif self.steps >= self.window_steps:
            self.events.append({"segment": self.segment, "steps": self.steps, "outcome": "expired"})
            self.active, self.expired = False, True

    def command(self):
        """The policy's command now ``(window, mask, q_ref, ref_root_quat)``; then one frame on
        (holding the segment's last)."""
        r = self.refs
        window, mask = r.window(self.segment, self.frame, self.half_length, self.lookahead)
        row = r.row(self.segment, self.frame)
        out = window, mask, r.joint_pos[row], quat_mul(self._turn, r.root_quat[row])
        self.frame = min(self.frame + 1, int(r.segment_end[self.segment]))
        self.steps += 1
        return out
