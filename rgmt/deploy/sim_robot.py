"""A simulated Unitree G1 on the robot's own protocol: rgmt's MuJoCo G1 behind the Unitree SDK's DDS.

    python -m rgmt.deploy.sim_robot --interface lo --start ref.npz --seconds 20 --log robot.npz

It steps MuJoCo in real time at the model's ``timestep``; before every physics step it applies,
on each motor, the PD law of the last received ``LowCmd`` as the G1's motor drivers do::

    tau = clip(kp (q_target - q) + kd (dq_target - dq) + tau_ff, ±effort_limit)

(MuJoCo's position actuators with the command's gains, so the integrator treats the damping
exactly as the in-process runner's actuators; on a model whose actuators are torque motors, such
as TWIST2's ``g1_sim2sim_29dof.xml`` at 1 ms physics, the law is computed here before every
physics step and sent as the motors' torques, as the robot's motor drivers do), and publishes ``LowState`` (pelvis IMU
quaternion, gyro, accelerometer, rpy; joint q, dq, tau_est) at ``--state-hz`` (500 Hz, the G1's
rate; between two physics steps the content repeats and only the stamp changes). Until the first
command arrives the pelvis is held where it starts (a gantry; ``--gantry-s`` keeps it longer,
``--no-gantry`` drops it), so the robot does not fall while the controller starts. It has no
battery: ``motor.voltage`` carries its publication counter (the stamp latency is measured with, :mod:`rgmt.deploy.unitree`).

Faults for the safety tests (``--fault KIND@SECONDS[:ARG]``, seconds after the first command):
``stop`` (stop publishing), ``nan`` (NaN in motor ARG's position), ``tilt`` (rotate the robot
ARG degrees about its x axis), ``freeze`` (motor ARG's reading stops changing), ``button``
(press the wireless controller's select button).

``--log`` writes an ``.npz``: publication stamps and times, ground-truth body positions per
physics step, command arrivals (time, q_target CRC, damping or not), and fault times.
"""

from __future__ import annotations

import argparse
import json
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from rgmt.deploy.mujoco_runner import _actuator_order, default_model_path
from rgmt.deploy.npmath import quat_apply_inverse, quat_mul
from rgmt.deploy.reference import load_reference
from rgmt.deploy.unitree import G1_MOTOR_JOINTS, KEY_BITS, NUM_MOTORS, check_interface, command_crc, import_sdk

FAULTS = ("stop", "nan", "tilt", "freeze", "button")


@dataclass
class Fault:
    kind: str
    at_s: float
    arg: float | None = None

    @classmethod
    def parse(cls, text: str) -> "Fault":
        try:
            kind, rest = text.split("@", 1)
            at, _, arg = rest.partition(":")
            fault = cls(kind, float(at), float(arg) if arg else None)
        except ValueError:
            raise ValueError(f"fault {text!r}: expected KIND@SECONDS[:ARG], KIND one of {FAULTS}") from None
        if kind not in FAULTS:
            raise ValueError(f"fault {text!r}: unknown kind {kind!r}, one of {FAULTS}")
        return fault


def motor_effort(model: mujoco.MjModel, act: np.ndarray) -> np.ndarray:
    """Each motor's torque limit: the actuator's force range, else its joint's actuator force range
    (TWIST2's model), else its control range; infinite when none is set."""
    out = np.full(len(act), np.inf)
    for i, a in enumerate(act):
        j = int(model.actuator_trnid[a, 0])
        if model.actuator_forcelimited[a]:
            out[i] = model.actuator_forcerange[a, 1]
        elif model.jnt_actfrclimited[j]:
            out[i] = model.jnt_actfrcrange[j, 1]
        elif model.actuator_ctrllimited[a]:
            out[i] = model.actuator_ctrlrange[a, 1] * abs(model.actuator_gear[a, 0])
    return out


class SimulatedG1:
    def __init__(self, interface: str = "lo", model_path: str | Path | None = None, start=None, start_frame: int = 0,
                 state_hz: float = 500.0, faults=(), gantry_s: float | None = 0.0, poll_s: float = 0.0005,
                 release_velocity: bool = False):
        check_interface(interface)
        self.sdk = import_sdk()
        self.model = mujoco.MjModel.from_xml_path(str(model_path or default_model_path()))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.model_path = str(model_path or default_model_path())
        self.act = _actuator_order(m, list(G1_MOTOR_JOINTS))  # actuator of motor i
        self.qadr = 7 + np.arange(NUM_MOTORS)
        # torque motors (no bias, fixed gain): the PD law runs here at physics rate; else position servos
        self.torque_motors = bool(np.all(m.actuator_biastype[self.act] == mujoco.mjtBias.mjBIAS_NONE))
        self.effort = motor_effort(m, self.act)
        self._command = None  # (kp, kd, q_target, dq_target, tau_ff) of torque motors; None: passive
        # zero command until one arrives: motors passive (as a G1 in debug mode)
        if not self.torque_motors:
            m.actuator_gainprm[self.act, 0] = 0.0
            m.actuator_biasprm[self.act, :3] = 0.0
        d = self.data
        self.release_qvel = None
        if start is not None:
            ref = load_reference(start) if isinstance(start, (str, Path)) else start
            f = int(start_frame)
            d.qpos[:3], d.qpos[3:7], d.qpos[7:] = ref.root_pos[f], ref.root_quat[f], ref.joint_pos[f]
            if release_velocity:  # the reference state's velocities, given at the gantry's release
                self.release_qvel = np.concatenate([ref.root_lin_vel_w[f], quat_apply_inverse(ref.root_quat[f], ref.root_ang_vel_w[f]),
                                                    ref.joint_vel[f]])
        else:
            d.qpos[2] = 0.8
        mujoco.mj_forward(m, d)
        # gantry: the pelvis is held until gantry_s after the first command (None: no gantry at all)
        self.hold_root = d.qpos[:7].copy() if gantry_s is not None else None
        self.gantry_s = gantry_s
        self.state_hz, self.poll_s = float(state_hz), float(poll_s)
        self.faults = list(faults)
        self.robot = self.sdk.UnitreeInterface(interface, self.sdk.RobotType.G1, self.sdk.MessageType.HG)
        self.robot.enable_motion_switcher_responder()  # SIM ONLY: answer the mode-switch service
        self.state = self.sdk.LowState(NUM_MOTORS)
        self.running = True

    # ------------------------------------------------------------------ pieces
    def _apply(self, cmd) -> None:
        m, a = self.model, self.act
        kp, kd = np.asarray(cmd.kp, dtype=np.float64), np.asarray(cmd.kd, dtype=np.float64)
        q_t, dq_t, tau = (np.asarray(x, dtype=np.float64) for x in (cmd.q_target, cmd.dq_target, cmd.tau_ff))
        if self.torque_motors:
            self._command = (kp, kd, q_t, dq_t, tau)
            return
        m.actuator_gainprm[a, 0] = kp
        m.actuator_biasprm[a, 0] = kd * dq_t + tau
        m.actuator_biasprm[a, 1] = -kp
        m.actuator_biasprm[a, 2] = -kd
        self.data.ctrl[a] = q_t

    def motor_torques(self) -> np.ndarray:
        """Torque motors: the drivers' PD law on the current state, clipped to the effort limits."""
        if self._command is None:
            return np.zeros(NUM_MOTORS)
        kp, kd, q_t, dq_t, tau = self._command
        d = self.data
        q, dq = d.qpos[self.qadr], d.qvel[6 + np.arange(NUM_MOTORS)]
        return np.clip(kp * (q_t - q) + kd * (dq_t - dq) + tau, -self.effort, self.effort)

    def _publish(self, seq: int, frozen: dict, nan_motor, stop: bool) -> float | None:
        """Publish the current state; the time of the publish call (None when stopped)."""
        if stop:
            return None
        d, s = self.data, self.state
        quat, gyro = d.qpos[3:7], d.qvel[3:6]
        q, dq = d.qpos[self.qadr].copy(), d.qvel[6 + np.arange(NUM_MOTORS)].copy()
        for j, (qj, dqj) in frozen.items():
            q[j], dq[j] = qj, dqj
        if nan_motor is not None:
            q[int(nan_motor)] = np.nan
        w, x, y, z = quat
        s.imu.quat = quat.tolist()
        s.imu.omega = gyro.tolist()
        s.imu.accel = quat_apply_inverse(quat, d.qacc[:3] - self.model.opt.gravity).tolist()
        s.imu.rpy = [float(np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))), float(np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))),
                     float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))]
        s.motor.q, s.motor.dq = q.tolist(), dq.tolist()
        s.motor.tau_est = d.actuator_force[self.act].tolist()
        s.motor.voltage = [float(seq)] * NUM_MOTORS
        t = time.monotonic()
        self.robot.publish_low_state(s)
        return t

    # ------------------------------------------------------------------ loop
    def run(self, seconds: float, log_path: str | Path | None = None) -> dict:
        m, d, dt = self.model, self.data, self.model.opt.timestep
        body_pos, root_pos, pub_t, pub_step, arrivals, fault_log = [], [], [], [], [], []
        pending = sorted(self.faults, key=lambda f: f.at_s)
        frozen, nan_motor, stop, first_cmd = {}, None, False, None
        last_sig, seq, step, overruns, released = None, 0, 0, 0, False
        t0 = time.monotonic()
        next_phys, next_pub, end = t0, t0, t0 + seconds
        controller = self.sdk.WirelessController()
        prev = signal.signal(signal.SIGTERM, lambda *_: setattr(self, "running", False))
        try:
            while self.running:
                now = time.monotonic()
                if now >= end:
                    break
                cmd = self.robot.read_incoming_command()
                sig = np.asarray([*cmd.q_target, *cmd.kp, *cmd.kd], dtype=np.float32).tobytes()
                if sig != last_sig:
                    last_sig = sig
                    kp = np.asarray(cmd.kp)
                    if np.any(kp != 0) or np.any(np.asarray(cmd.kd) != 0) or first_cmd is not None:
                        arrivals.append((now, command_crc(cmd.q_target), float(np.all(kp == 0))))
                        if first_cmd is None:
                            first_cmd = now
                            print("first command received", flush=True)
                        self._apply(cmd)
                while pending and first_cmd is not None and now - first_cmd >= pending[0].at_s:
                    f = pending.pop(0)
                    fault_log.append((f.kind, now, f.arg if f.arg is not None else np.nan))
                    if f.kind == "stop":
                        stop = True
                    elif f.kind == "nan":
                        nan_motor = 3 if f.arg is None else int(f.arg)
                    elif f.kind == "freeze":
                        j = 3 if f.arg is None else int(f.arg)
                        frozen[j] = (float(d.qpos[self.qadr[j]]), float(d.qvel[6 + j]))
                    elif f.kind == "tilt":
                        ang = np.radians(70.0 if f.arg is None else f.arg)
                        d.qpos[3:7] = quat_mul(np.array([np.cos(ang / 2), np.sin(ang / 2), 0.0, 0.0]), d.qpos[3:7])
                        if self.hold_root is not None:
                            self.hold_root[3:7] = d.qpos[3:7]  # the gantry tilts with it
                        mujoco.mj_forward(m, d)
                    elif f.kind == "button":
                        controller.keys = 1 << KEY_BITS["select"]
                        self.robot.publish_wireless_controller(controller)
                if now >= next_phys:
                    if self.hold_root is not None and (first_cmd is None or now - first_cmd < self.gantry_s):
                        d.qpos[:7], d.qvel[:6] = self.hold_root, 0.0
                    elif self.hold_root is not None and not released:
                        released = True
                        if self.release_qvel is not None:
                            d.qvel[:] = self.release_qvel
                    if self.torque_motors:
                        d.ctrl[self.act] = self.motor_torques() / m.actuator_gear[self.act, 0]
                    mujoco.mj_step(m, d)
                    step += 1
                    body_pos.append(d.xpos.astype(np.float32))
                    root_pos.append(d.qpos[:7].copy())
                    next_phys += dt
                    if now - next_phys > 0.05:  # fell behind real time by > 50 ms: do not burst
                        overruns += 1
                        next_phys = now
                if now >= next_pub:
                    seq += 1
                    t_pub = self._publish(seq, frozen, nan_motor, stop)
                    if t_pub is not None:
                        pub_t.append(t_pub)
                        pub_step.append((seq, step))
                    next_pub += 1.0 / self.state_hz
                    if now - next_pub > 0.05:
                        next_pub = now
                wake = min(next_phys, next_pub, time.monotonic() + self.poll_s)
                delay = wake - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
        except KeyboardInterrupt:  # Ctrl-C ends the simulation like SIGTERM: the log is still written
            pass
        finally:
            signal.signal(signal.SIGTERM, prev)
        summary = {"model": self.model_path, "physics_dt": float(dt),
                   "pd": "torque motors, PD at physics rate" if self.torque_motors else "MuJoCo position servos",
                   "physics_steps": step, "publications": seq, "commands_received": len(arrivals), "overruns": overruns,
                   "seconds": time.monotonic() - t0, "first_command_s": None if first_cmd is None else first_cmd - t0}
        if log_path:
            Path(log_path).parent.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(
                log_path,
                body_pos=np.asarray(body_pos, np.float32).reshape(-1, m.nbody, 3), root=np.asarray(root_pos).reshape(-1, 7),
                pub_time=np.asarray(pub_t), pub_seq_step=np.asarray(pub_step, dtype=np.int64).reshape(-1, 2),
                arrivals=np.asarray(arrivals, dtype=np.float64).reshape(-1, 3),
                fault_kind=np.array([f[0] for f in fault_log]), fault_time=np.array([f[1] for f in fault_log], dtype=np.float64),
                body_names=np.array([mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(m.nbody)]),
                summary=np.array(json.dumps(summary)),
            )
        return summary


def analyze(controller_report: dict, robot_log, reference, meta, max_steps: int | None = None) -> dict:
    """Tracking and latency of one controller run against the simulated robot's ground truth.

    The controller's step ``i`` tracked reference frame ``f`` from the state stamped ``s_i``; the
    state it reads next (stamp ``s_{i+1}``) is the robot after that command, compared with frame
    ``f + 1`` — the in-process runner's pairing (:func:`rgmt.deploy.mujoco_runner.run_clip`). The
    metrics use the robot's ground-truth body positions at the physics step each stamp was
    published from. Latency: from a state's publication to the arrival at the robot of the
    command computed from it (matched by :func:`~rgmt.deploy.unitree.command_crc`).
    """
    from rgmt.deploy.mujoco_runner import TrackingMetrics

    log = np.load(robot_log) if isinstance(robot_log, (str, Path)) else robot_log
    pub = {int(q): (float(t), int(n)) for (q, n), t in zip(log["pub_seq_step"], log["pub_time"])}
    arrival: dict[int, float] = {}
    for t, crc, _ in log["arrivals"]:
        arrival.setdefault(int(crc), float(t))
    names = [str(b) for b in log["body_names"]]
    bids = np.array([names.index(b) for b in reference.body_names])
    body_pos, root = log["body_pos"], log["root"]
    steps = controller_report["steps"]
    latency, parts = [], []  # parts: (state publication -> read, read -> command sent, sent -> arrival) in ms
    for st in steps:
        if st["mode"] == "track" and st["frame"] is not None and st["crc"] in arrival and int(st["stamp"]) in pub:
            t_pub, t_arr = pub[int(st["stamp"])][0], arrival[st["crc"]]
            latency.append(1000.0 * (t_arr - t_pub))
            if st.get("sent") is not None:
                parts.append((1000.0 * (st["t"] - t_pub), 1000.0 * (st["sent"] - st["t"]), 1000.0 * (t_arr - st["sent"])))
    ridx = reference.body_names.index(meta.root_body)
    metrics = TrackingMetrics(ridx, np.array([reference.body_names.index(b) for b in meta.keypoint_bodies]))
    tracked, fell_at, started = 0, None, False

    def state_at(stamp):
        n = pub[int(stamp)][1]
        return body_pos[max(n - 1, 0)][bids].astype(np.float64), root[max(n - 1, 0)]

    for cur, nxt in zip(steps, steps[1:]):
        f = cur["frame"]
        if f is None or int(cur["stamp"]) not in pub or int(nxt["stamp"]) not in pub:
            continue
        if max_steps is not None and tracked >= max_steps:
            break
        if not started:
            bp, r = state_at(cur["stamp"])
            metrics.add(bp, reference.body_pos_w[f], r[3:7], reference.root_quat[f], count_position=False)
            started = True
        g = min(f + 1, reference.num_frames - 1)
        bp, r = state_at(nxt["stamp"])
        tracked += 1
        if not np.isfinite(bp).all() or abs(r[2] - reference.root_pos[g, 2]) > meta.fall_height_threshold:
            fell_at = tracked - 1
            break
        metrics.add(bp, reference.body_pos_w[g], r[3:7], reference.root_quat[g])
    faults = [e for e in controller_report["safety_events"] if e["mode_to"] == "damping" and e["reason"] not in ("reference_end", "exit")]
    lat = np.asarray(latency)
    return {
        "success": fell_at is None and not faults and tracked > 0,
        "fell_at_step": fell_at,
        "tracked_steps": tracked,
        **metrics.result(),
        "latency_ms": {"p50": float(np.percentile(lat, 50)) if len(lat) else None,
                       "p99": float(np.percentile(lat, 99)) if len(lat) else None,
                       "max": float(lat.max()) if len(lat) else None, "n": int(len(lat))},
        # where the latency goes: waiting for the state, the controller's step, the SDK writer and DDS
        "latency_parts_ms": {name: {"p50": float(np.percentile(col, 50)), "p99": float(np.percentile(col, 99))}
                             for name, col in zip(("publish_to_read", "read_to_sent", "sent_to_arrival"), np.asarray(parts).T)}
                            if parts else None,
    }


def time_to_damping(robot_log) -> list[dict]:
    """For each injected fault: the time from the injection to the first damping command (kp = 0
    on every motor) arriving at the robot, in ms (None when none arrived)."""
    log = np.load(robot_log) if isinstance(robot_log, (str, Path)) else robot_log
    arr = log["arrivals"]
    damp = arr[arr[:, 2] > 0, 0] if len(arr) else np.empty(0)
    out = []
    for kind, t in zip(log["fault_kind"], log["fault_time"]):
        later = damp[damp >= t]
        out.append({"fault": str(kind), "time_to_damping_ms": float(1000.0 * (later[0] - t)) if len(later) else None})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m rgmt.deploy.sim_robot", description=__doc__.split("\n\n")[0])
    p.add_argument("--interface", default="lo")
    p.add_argument("--model", default=None, help="MuJoCo scene (default: rgmt's scene_g1.xml)")
    p.add_argument("--start", default=None, help="reference .npz whose first frame is the start pose (default: standing height, zero joints)")
    p.add_argument("--start-frame", type=int, default=0)
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--state-hz", type=float, default=500.0)
    p.add_argument("--fault", action="append", default=[], type=Fault.parse, help="KIND@SECONDS[:ARG], KIND in " + ", ".join(FAULTS))
    p.add_argument("--gantry-s", type=float, default=0.0, help="hold the pelvis until this long after the first command (default 0: release it then)")
    p.add_argument("--no-gantry", action="store_true", help="do not hold the pelvis at all (it falls until the first command)")
    p.add_argument("--release-velocity", action="store_true",
                   help="at the gantry's release give the robot the --start frame's velocities (the in-process runner's start)")
    p.add_argument("--realtime", type=int, default=0, metavar="PRIORITY", help="run under SCHED_FIFO at this priority (needs root)")
    p.add_argument("--cpus", default=None, help="pin the simulated robot (and the SDK's threads) to these CPUs, e.g. 0")
    p.add_argument("--poll", type=float, default=0.0005, help="s between two reads of the incoming command (sets how exactly arrivals are timed)")
    p.add_argument("--log", default=None, help=".npz log (ground truth, publications, command arrivals, faults)")
    args = p.parse_args(argv)
    from rgmt.deploy.unitree import pin_cpus, set_realtime

    print(f"{set_realtime(args.realtime)}, {pin_cpus(args.cpus)}", flush=True)
    robot = SimulatedG1(args.interface, args.model, args.start, args.start_frame, args.state_hz, args.fault,
                        gantry_s=None if args.no_gantry else args.gantry_s, poll_s=args.poll,
                        release_velocity=args.release_velocity)
    print("simulated G1 ready", flush=True)
    print(json.dumps(robot.run(args.seconds, args.log)), flush=True)
    return 0


if __name__ == "__main__":
    from rgmt.deploy.unitree import exit_without_sdk_teardown

    exit_without_sdk_teardown(main())  # the SDK's C++ teardown can abort a finished run (see there)
