"""The controller's safety supervisor: start ramp, fault checks, latched damping, an event log.

Modes, in order: ``wait`` (no live state yet) → ``ramp`` (PD from the measured pose to the
reference's first pose over ``ramp_s``) → ``track`` (the policy) → ``damping``. ``damping``
(kp = 0, kd > 0 on every motor: the joints go soft and brake, the robot sags) is latched: nothing
leaves it but a restart. Every path out of the controller (end of the reference, ``--seconds``,
an exception, Ctrl-C, SIGTERM, operator stop) goes through it.

Faults that trip damping (each one an event with its time and detail):

==================  ========================================================================
``stale_state``     no new LowState for longer than ``stale_timeout_s``
``non_finite``      NaN or inf in the state, the observation or the action
``joint_limit``     a joint beyond its range by more than ``joint_limit_margin`` rad
``tilt``            pelvis tilt (angle between its z axis and world z) above ``max_tilt_deg``
                    (not while a get-up reference plays: :mod:`rgmt.deploy.get_up`)
``get_up_failed``   a get-up reference played for its whole window and the robot is not up
``frozen_joint``    one joint's reading bit-identical for ``frozen_joint_s`` while the rest of
                    the state changes (a frozen encoder / motor driver)
``source_lost``     the network reference source sent nothing usable for ``source_timeout_s``
``operator_stop``   the stop key on the keyboard, or the wireless controller's stop button
``reference_end``   the reference clip ended (not a fault; ends the run the same way)
``exit``            the controller stopped for any other reason (``--seconds``, Ctrl-C, error)
==================  ========================================================================
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from rgmt.deploy.npmath import projected_gravity

log = logging.getLogger("rgmt.deploy.safety")

MODES = ("wait", "ramp", "track", "damping")


@dataclass
class SafetyConfig:
    ramp_s: float = 3.0  # start ramp from the measured pose to the reference's first pose
    stale_timeout_s: float = 0.1  # the G1 publishes LowState at 500 Hz: 50 messages missed
    joint_limit_margin: float = 0.1  # rad beyond the joint range
    max_tilt_deg: float = 60.0
    frozen_joint_s: float = 0.2  # 0 disables the check
    source_timeout_s: float = 0.5  # network reference source
    damping_kd: float | list[float] | None = None  # None: the policy's kd (metadata)
    stop_button: str = "select"  # wireless controller (rgmt.deploy.unitree.KEY_BITS); "" disables


@dataclass
class SafetyEvent:
    t: float  # seconds since the supervisor started
    mode_from: str
    mode_to: str
    reason: str
    detail: str = ""


@dataclass
class SafetySupervisor:
    """Fault checks and the mode machine. Time is passed in (``now``, ``time.monotonic()`` seconds)."""

    config: SafetyConfig
    joint_lower: np.ndarray
    joint_upper: np.ndarray
    t0: float = field(default_factory=time.monotonic)
    mode: str = "wait"
    events: list[SafetyEvent] = field(default_factory=list)

    def __post_init__(self):
        self.joint_lower = np.asarray(self.joint_lower, dtype=np.float64)
        self.joint_upper = np.asarray(self.joint_upper, dtype=np.float64)
        self._last_signature: bytes | None = None
        self._last_new = None
        self._joint_last = None
        self._joint_since = None
        self.damping_since: float | None = None

    # ------------------------------------------------------------------ transitions
    def transition(self, mode: str, reason: str, now: float, detail: str = "") -> bool:
        """Move to ``mode`` (damping is latched: afterwards this does nothing); True if it moved."""
        assert mode in MODES, mode
        if self.mode == "damping" or mode == self.mode:
            return False
        ev = SafetyEvent(round(now - self.t0, 4), self.mode, mode, reason, detail)
        self.events.append(ev)
        (log.warning if mode == "damping" else log.info)("%s -> %s (%s) %s", ev.mode_from, mode, reason, detail)
        self.mode = mode
        if mode == "damping":
            self.damping_since = now
        return True

    def trip(self, reason: str, now: float, detail: str = "") -> bool:
        return self.transition("damping", reason, now, detail)

    @property
    def damping(self) -> bool:
        return self.mode == "damping"

    def report(self) -> list[dict]:
        return [asdict(e) for e in self.events]

    # ------------------------------------------------------------------ checks
    def fresh(self, signature: bytes, now: float) -> bool:
        """Whether this state is new; trips ``stale_state`` when none has been for the timeout."""
        if signature != self._last_signature:
            self._last_signature, self._last_new = signature, now
            return True
        if self._last_new is not None and now - self._last_new > self.config.stale_timeout_s:
            self.trip("stale_state", now, f"no new LowState for {1000 * (now - self._last_new):.0f} ms")
        return False

    def check_state(self, quat: np.ndarray, gyro: np.ndarray, q: np.ndarray, dq: np.ndarray, now: float,
                    tilt_allowed: bool = False) -> str | None:
        """The first fault in a measured state (and trips damping for it), else None;
        ``tilt_allowed``: a get-up is under way, the tilt limit waits."""
        c = self.config
        for name, x in (("imu quaternion", quat), ("gyro", gyro), ("joint positions", q), ("joint velocities", dq)):
            if not np.isfinite(x).all():
                return self._fault("non_finite", now, f"{name} contains NaN/inf at {np.flatnonzero(~np.isfinite(x)).tolist()}")
        if np.linalg.norm(quat) < 0.5:
            return self._fault("non_finite", now, f"IMU quaternion {quat.tolist()} is not a rotation")
        over = np.maximum(self.joint_lower - c.joint_limit_margin - q, q - self.joint_upper - c.joint_limit_margin)
        if (over > 0).any():
            j = int(np.argmax(over))
            return self._fault("joint_limit", now, f"joint {j} at {q[j]:.3f} rad, range [{self.joint_lower[j]:.3f}, "
                                                   f"{self.joint_upper[j]:.3f}] + {c.joint_limit_margin} margin")
        g = projected_gravity(quat / np.linalg.norm(quat))
        tilt = float(np.degrees(np.arccos(np.clip(-g[2], -1.0, 1.0))))
        if tilt > c.max_tilt_deg and not tilt_allowed:
            return self._fault("tilt", now, f"pelvis tilt {tilt:.1f} deg > {c.max_tilt_deg:g}")
        if c.frozen_joint_s > 0:
            reading = np.stack([q, dq], axis=1)
            if self._joint_last is None or self._joint_last.shape != reading.shape:
                self._joint_since = np.full(len(q), now)
            else:
                changed = (reading != self._joint_last).any(axis=1)
                self._joint_since = np.where(changed, now, self._joint_since)
                frozen = now - self._joint_since > c.frozen_joint_s
                if frozen.any() and not frozen.all():  # all frozen at once is a stale state, not a joint
                    j = int(np.flatnonzero(frozen)[0])
                    self._joint_last = reading
                    return self._fault("frozen_joint", now, f"joint {j} reads {q[j]:.4f} rad, unchanged for "
                                                            f"{1000 * (now - self._joint_since[j]):.0f} ms")
            self._joint_last = reading
        return None

    def check_finite(self, name: str, x: np.ndarray, now: float) -> str | None:
        if not np.isfinite(x).all():
            return self._fault("non_finite", now, f"{name} contains NaN/inf")
        return None

    def _fault(self, reason: str, now: float, detail: str) -> str:
        self.trip(reason, now, detail)
        return reason

    def stop_pressed(self, keys: int) -> bool:
        from rgmt.deploy.unitree import KEY_BITS

        b = self.config.stop_button
        return bool(b) and bool(int(keys) >> KEY_BITS[b] & 1)


def ramp_targets(q_start: np.ndarray, q_goal: np.ndarray, elapsed_s: float, ramp_s: float) -> tuple[np.ndarray, bool]:
    """Joint targets of the start ramp (smoothstep from ``q_start`` to ``q_goal``) and whether it is done."""
    s = 1.0 if ramp_s <= 0 else float(np.clip(elapsed_s / ramp_s, 0.0, 1.0))
    w = s * s * (3.0 - 2.0 * s)
    return q_start + w * (q_goal - q_start), s >= 1.0
