"""The Unitree G1's low-level protocol through the Unitree SDK2 (``far-unitree-sdk``, ``import unitree_interface``).

Both ends of the wire use the SDK's own message types over DDS: the controller
(:mod:`rgmt.deploy.controller`) reads ``LowState`` and writes ``LowCmd`` (``MotorCommand``), the
simulated G1 (:mod:`rgmt.deploy.sim_robot`) publishes ``LowState`` and reads the commands. So a
real G1 on a network interface speaks exactly what the simulated one speaks on ``lo``.

Install with ``pip install "rgmt[robot]"``. Facts about the bindings this module relies on
(``far-unitree-sdk`` 0.1.8, checked on loopback):

* ``read_low_state()`` never blocks and returns the latest received state (zeros before any
  arrived); the ``tick`` field is not carried to the reader, so a state's freshness is judged by
  its content (a live robot's gyro and joint readings change at every 2 ms message).
* ``write_low_command()`` hands the command to the SDK's writer, which publishes it (with CRC).
* ``read_incoming_command()`` (robot side) returns the last received command.
* ``motor.ddq`` is not carried; ``motor.voltage`` is. The *simulated* robot (it has no battery)
  writes its publication counter into ``motor.voltage`` so latency can be measured per message;
  the controller only logs that value.

Motor ``i`` of the G1 (29 DoF, HG messages) is joint ``G1_MOTOR_JOINTS[i]``; a policy's
``joint_names`` must be a permutation of them (:func:`motor_order`).
"""

from __future__ import annotations

import logging
import os
import socket
import sys
import time
import zlib
from dataclasses import dataclass

import numpy as np

__all__ = [
    "G1_MOTOR_JOINTS", "KEY_BITS", "RobotError", "RobotState", "G1Link", "command_crc", "set_realtime", "pin_cpus", "import_sdk", "check_interface", "motor_order",
]

# The G1's motor index order (Unitree's G1 29-DoF joint indices).
G1_MOTOR_JOINTS = (
    "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", "left_knee_joint",
    "left_ankle_pitch_joint", "left_ankle_roll_joint",
    "right_hip_pitch_joint", "right_hip_roll_joint", "right_hip_yaw_joint", "right_knee_joint",
    "right_ankle_pitch_joint", "right_ankle_roll_joint",
    "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint",
    "left_shoulder_pitch_joint", "left_shoulder_roll_joint", "left_shoulder_yaw_joint", "left_elbow_joint",
    "left_wrist_roll_joint", "left_wrist_pitch_joint", "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint", "right_shoulder_roll_joint", "right_shoulder_yaw_joint", "right_elbow_joint",
    "right_wrist_roll_joint", "right_wrist_pitch_joint", "right_wrist_yaw_joint",
)
NUM_MOTORS = len(G1_MOTOR_JOINTS)

# Bits of the wireless controller's ``keys`` field (Unitree's key map).
KEY_BITS = {"R1": 0, "L1": 1, "start": 2, "select": 3, "R2": 4, "L2": 5, "F1": 6, "F2": 7,
            "A": 8, "B": 9, "X": 10, "Y": 11, "up": 12, "right": 13, "down": 14, "left": 15}


class RobotError(RuntimeError):
    """A problem talking to the robot (missing SDK, bad interface, no robot answering, mismatch)."""


def import_sdk():
    """The ``unitree_interface`` module, or a :class:`RobotError` saying how to install it."""
    try:
        import unitree_interface
    except ImportError as err:
        raise RobotError(f"the Unitree SDK bindings are not installed ({err}); pip install 'rgmt[robot]' "
                         "(package far-unitree-sdk, CPython 3.8-3.11 on Linux)") from None
    return unitree_interface


def check_interface(name: str) -> None:
    """Fail with the list of this machine's interfaces when ``name`` is not one of them."""
    names = sorted(n for _, n in socket.if_nameindex())
    if name not in names:
        raise RobotError(f"network interface {name!r} does not exist on this machine (have: {', '.join(names)}); "
                         "use the interface on the robot's network (192.168.123.x), or lo for the simulated robot")


def set_realtime(priority: int) -> str:
    """Run this process, and the threads it starts afterwards (the SDK's DDS threads), under
    ``SCHED_FIFO`` at ``priority`` (1-99; needs root or CAP_SYS_NICE); 0 leaves scheduling alone.
    On a loaded computer this is what keeps the state-to-command latency in the low milliseconds.
    Returns a line saying what happened."""
    if not priority:
        return "normal scheduling"
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (AttributeError, OSError) as err:
        raise RobotError(f"cannot run under SCHED_FIFO priority {priority} ({err}); run as root / with CAP_SYS_NICE, "
                         "or without --realtime") from None
    return f"SCHED_FIFO priority {priority}"


def realtime_available(priority: int = 10) -> bool:
    """Whether this machine lets a process run under ``SCHED_FIFO`` at ``priority`` (tried in a
    child process, so this one's scheduling stays as it is)."""
    import subprocess
    import sys

    code = f"import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({int(priority)}))"
    try:
        return subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=30).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def pin_cpus(cpus: str | None) -> str:
    """Pin the calling thread, and the threads it starts afterwards, to the CPUs in ``cpus``
    (``"1"``, ``"2,3"``, ``"0-3"``; None or "" leaves them alone). Linux affinity is per thread:
    called before the SDK starts its DDS threads it pins those too, called after it leaves them
    free. A controller sharing its cores with a busy process waits for them: on this project's
    2-core machine the simulated robot and the controller get one each (docs/guides/robot.md)."""
    if not cpus:
        return "any CPU"
    import os

    chosen: set[int] = set()
    try:
        for part in str(cpus).split(","):
            lo, _, hi = part.strip().partition("-")
            chosen.update(range(int(lo), int(hi or lo) + 1))
        os.sched_setaffinity(0, chosen)
    except ValueError:
        raise RobotError(f"--cpus {cpus!r}: expected CPU numbers such as 1, 2,3 or 0-3") from None
    except (AttributeError, OSError) as err:
        raise RobotError(f"cannot pin to CPUs {cpus!r} ({err}); this machine has {os.cpu_count()} CPUs") from None
    return "CPUs " + ",".join(map(str, sorted(chosen)))


def motor_order(joint_names) -> np.ndarray:
    """``idx`` with ``motor_values[idx] == policy-order values``; errors name the joints that do not match."""
    names = list(joint_names)
    unknown = [j for j in names if j not in G1_MOTOR_JOINTS]
    missing = [j for j in G1_MOTOR_JOINTS if j not in names]
    if unknown or missing or len(names) != NUM_MOTORS:
        raise RobotError(f"the policy's joint order does not match the G1's 29 motors: unknown joints {unknown}, "
                         f"motors without a policy joint {missing} ({len(names)} policy joints)")
    return np.array([G1_MOTOR_JOINTS.index(j) for j in names])


@dataclass
class RobotState:
    """One LowState in the policy's joint order (float64)."""

    quat: np.ndarray  # pelvis IMU orientation, wxyz
    gyro: np.ndarray  # pelvis IMU angular velocity, body frame (rad/s)
    q: np.ndarray  # joint positions [29]
    dq: np.ndarray  # joint velocities [29]
    stamp: float  # motor[0].voltage: the simulated robot's publication counter (see module docstring)
    keys: int  # wireless controller buttons (KEY_BITS); 0 when none is connected

    def signature(self) -> bytes:
        """What changes from one live LowState to the next (used to tell a new state from a stale one)."""
        return np.concatenate([self.quat, self.gyro, self.q, self.dq, [self.stamp]]).tobytes()


class G1Link:
    """The controller's end: ``read()`` the latest LowState, ``write()`` one command to all motors.

    ``joint_names`` is the policy's joint order; arrays passed in and returned are in that order.
    """

    def __init__(self, interface: str, joint_names, read_wireless: bool = True):
        check_interface(interface)
        self.idx = motor_order(joint_names)
        self.sdk = import_sdk()
        self.interface = interface
        self.robot = self.sdk.UnitreeInterface(interface, self.sdk.RobotType.G1, self.sdk.MessageType.HG)
        if self.robot.get_num_motors() != NUM_MOTORS:
            raise RobotError(f"the SDK reports {self.robot.get_num_motors()} motors, the policy drives {NUM_MOTORS}")
        self.read_wireless = read_wireless
        self.cmd = self.robot.create_zero_command()

    def read(self) -> RobotState:
        s = self.robot.read_low_state()
        m = s.motor
        keys = int(self.robot.read_wireless_controller().keys) if self.read_wireless else 0
        return RobotState(
            quat=np.asarray(s.imu.quat, dtype=np.float64), gyro=np.asarray(s.imu.omega, dtype=np.float64),
            q=np.asarray(m.q, dtype=np.float64)[self.idx], dq=np.asarray(m.dq, dtype=np.float64)[self.idx],
            stamp=float(m.voltage[0]), keys=keys,
        )

    def wait_for_state(self, timeout_s: float, poll_s: float = 0.01) -> RobotState:
        """The first live LowState (non-zero IMU quaternion), or :class:`RobotError` after ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while True:
            st = self.read()
            if np.linalg.norm(st.quat) > 0.5:
                return st
            if time.monotonic() > end:
                raise RobotError(f"no robot answered on interface {self.interface!r} within {timeout_s:g} s (no LowState "
                                 "received): is the robot on, in debug (low-level) mode, and on this interface's network?")
            time.sleep(poll_s)

    def write(self, q_target, kp, kd, dq_target=None, tau_ff=None) -> int:
        """Send one command (policy-order arrays); returns :func:`command_crc` of its ``q_target``."""
        def motor(x):
            out = np.zeros(NUM_MOTORS, dtype=np.float32)
            if x is not None:
                out[self.idx] = x
            return out

        q = motor(q_target)
        c = self.cmd
        c.q_target, c.kp, c.kd = q.tolist(), motor(kp).tolist(), motor(kd).tolist()
        c.dq_target, c.tau_ff = motor(dq_target).tolist(), motor(tau_ff).tolist()
        self.robot.write_low_command(c)
        return command_crc(q)


def command_crc(q_target_motor_order) -> int:
    """CRC-32 of a command's ``q_target`` as float32 in motor order: how a log names one command
    (the controller's log and the simulated robot's arrival log are matched by it)."""
    return zlib.crc32(np.asarray(q_target_motor_order, dtype=np.float32).tobytes())


def exit_without_sdk_teardown(rc: int) -> None:
    """Flush and leave without running the SDK's C++ destructors. Tearing down a DDS reader while
    its listener thread still runs a callback aborts in cyclonedds-cxx (``prevent_callbacks``:
    eclipse-cyclonedds/cyclonedds-cxx issues 81 and 103), which turned a finished run's status 0
    into SIGABRT about once in a full test suite here. Everything the run reports is written by now."""
    sys.stdout.flush()
    sys.stderr.flush()
    logging.shutdown()
    os._exit(rc)
