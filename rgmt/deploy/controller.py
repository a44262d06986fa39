"""Run an exported rgmt policy on a Unitree G1 (real, or :mod:`rgmt.deploy.sim_robot`) over the SDK's DDS.

    python -m rgmt.deploy.controller --onnx export/policy.onnx --reference ref.npz --interface eth0
    python -m rgmt.deploy.controller --onnx export/policy.onnx --teleop-port 15025 --interface eth0

Every 20 ms (the policy's ``control_dt``) it reads the freshest LowState, builds the observation
with :meth:`OnnxTracker.step` (the same code as the plain-MuJoCo runner), and writes PD targets
with the policy's own kp/kd to all 29 motors. A :class:`~rgmt.deploy.safety.SafetySupervisor`
waits for state, ramps from the measured pose to the reference's first pose, checks every step
and latches damping on a fault; every way out ends in damping. Operator stop: Enter on the
terminal, SIGUSR1, or the wireless controller's ``select`` button. See docs/guides/robot.md.

Torch-free: numpy, onnxruntime, mujoco (joint ranges) and the Unitree SDK bindings.
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import signal
import sys
import threading
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from rgmt.deploy.mujoco_runner import OnnxTracker, default_model_path, offline_commands
from rgmt.deploy.reference import ReferenceClip, load_reference
from rgmt.deploy.safety import SafetyConfig, SafetySupervisor, ramp_targets
from rgmt.deploy.unitree import G1_MOTOR_JOINTS, RobotError, exit_without_sdk_teardown

log = logging.getLogger("rgmt.deploy.controller")

ROBOT_CONTROL_DT = 0.02  # what this controller runs; the policy's metadata must agree
ROBOT_STATE_HZ = 500.0


def check_policy_for_robot(meta, control_dt: float = ROBOT_CONTROL_DT) -> None:
    """Clear errors for a policy this robot cannot run (joint order, rates)."""
    if list(meta.joint_names) != list(G1_MOTOR_JOINTS):
        from rgmt.deploy.unitree import motor_order

        motor_order(meta.joint_names)  # raises, naming the joints, where it is no permutation
    if abs(meta.control_dt - control_dt) > 1e-9 or abs(meta.physics_dt * meta.decimation - meta.control_dt) > 1e-9:
        raise RobotError(f"policy rates do not match the robot loop: control_dt {meta.control_dt} s (robot loop {control_dt} s), "
                         f"physics_dt {meta.physics_dt} s x decimation {meta.decimation}")
    if len(meta.kp) != len(G1_MOTOR_JOINTS) or not (np.asarray(meta.kp) > 0).all():
        raise RobotError("policy metadata must give a positive kp for each of the 29 motors")


def joint_ranges(joint_names, model_path: str | Path | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Hard joint ranges of the G1 model in ``joint_names`` order."""
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(model_path or default_model_path()))
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joint_names]
    if min(ids) < 0:
        raise RobotError(f"the model has no joints {[j for j, i in zip(joint_names, ids) if i < 0]}")
    r = model.jnt_range[ids]
    return r[:, 0].copy(), r[:, 1].copy()


class FileSource:
    """Reference from a recorded clip (``.npz``, :mod:`rgmt.deploy.reference`), one frame per control step."""

    kind = "file"

    def __init__(self, reference: ReferenceClip, meta):
        self.reference, self.commands = reference, offline_commands(reference, meta)

    def poll(self) -> None:
        pass

    def ready(self) -> bool:
        return True

    def goal(self) -> np.ndarray:
        return self.reference.joint_pos[0]

    def command(self, k: int, now: float):
        return self.commands(k)

    def ended(self, k: int) -> bool:
        return k >= self.reference.num_frames - 1

    def lost(self, now: float, timeout_s: float) -> bool:
        return False

    def ever_received(self) -> bool:
        return True

    def counts(self) -> dict:
        return {}


class NetworkSource:
    """Reference poses from the network (:class:`rgmt.deploy.teleop.PoseReceiver`), played back ``delay_s`` late."""

    kind = "network"

    def __init__(self, receiver, delay_s: float):
        self.receiver, self.delay_s = receiver, float(delay_s)

    def poll(self) -> None:
        self.receiver.poll()

    def _t(self) -> float:
        return self.receiver.playback_time(self.delay_s)

    def ready(self) -> bool:
        st = self.receiver.stream
        return len(st) > 0 and st.oldest_time <= self._t() <= st.newest_time

    def goal(self) -> np.ndarray:
        return self.receiver.stream.window(self._t())[2].astype(np.float64)

    def command(self, k: int, now: float):
        window, mask, q_ref = self.receiver.stream.window(self._t())
        return window, mask, q_ref, self.receiver.stream.root_quat

    def ended(self, k: int) -> bool:
        return False

    def lost(self, now: float, timeout_s: float) -> bool:
        last = self.receiver.last_accepted
        return last is None or now - last > timeout_s

    def ever_received(self) -> bool:
        return self.receiver.last_accepted is not None

    def counts(self) -> dict:
        return self.receiver.counts()


class Controller:
    """The robot loop (``run``), its supervisor and its log. ``link``: :class:`rgmt.deploy.unitree.G1Link`."""

    def __init__(self, tracker: OnnxTracker, link, source, safety: SafetyConfig | None = None,
                 model_path: str | Path | None = None, state_timeout_s: float = 2.0, fresh_wait_s: float = 0.0025,
                 source_wait_s: float = 10.0, fresh_poll_s: float = 0.0001, warm_up: bool = True, get_up=None):
        """``get_up``: a :class:`rgmt.deploy.get_up.GetUpSwitch` for a policy trained with a get-up
        reference; at a fall the policy tracks a get-up, then the user's motion resumes."""
        self.tracker, self.link, self.source = tracker, link, source
        self.get_up = get_up
        self.meta = tracker.meta
        check_policy_for_robot(self.meta)
        self.safety = safety or SafetyConfig()
        lo, hi = joint_ranges(self.meta.joint_names, model_path)
        self.supervisor = SafetySupervisor(self.safety, lo, hi)
        self.kp = np.asarray(self.meta.kp, dtype=np.float64)
        self.kd = np.asarray(self.meta.kd, dtype=np.float64)
        kd = self.safety.damping_kd
        self.damping_kd = self.kd.copy() if kd is None else np.broadcast_to(np.asarray(kd, dtype=np.float64), self.kd.shape).copy()
        if not (self.damping_kd > 0).all():
            raise ValueError("damping needs kd > 0 on every motor")
        self.state_timeout_s, self.fresh_wait_s = float(state_timeout_s), float(fresh_wait_s)
        self.fresh_poll_s, self.warm_up = float(fresh_poll_s), bool(warm_up)
        self.source_wait_s = float(source_wait_s)  # how long to wait for a network source's first pose
        self.stop_requested = threading.Event()  # operator stop (Enter, SIGUSR1)
        self.steps: list[dict] = []
        self.track_steps = 0
        self._last_q = None

    # ------------------------------------------------------------------ helpers
    def _read_fresh(self):
        """The next LowState to arrive (so the policy sees a state at most one DDS hop old), or the
        latest one after ``fresh_wait_s`` (a stale robot: the supervisor's timeout decides)."""
        end = time.monotonic() + self.fresh_wait_s
        st = self.link.read()
        sig = st.signature()
        while time.monotonic() < end:
            if self.fresh_poll_s > 0:
                time.sleep(self.fresh_poll_s)
            nxt = self.link.read()
            if nxt.signature() != sig:
                return nxt
        return st

    def _damp(self) -> int:
        q = self._last_q if self._last_q is not None else np.zeros(len(self.kp))
        return self.link.write(q, np.zeros_like(self.kp), self.damping_kd)

    def _log(self, now, st, mode, frame, crc, sent=None) -> None:
        """One control step: time, the state's stamp, the mode, the reference frame tracked (None
        outside ``track`` and while a get-up plays), the CRC of the command sent
        (:func:`rgmt.deploy.unitree.command_crc`) and the get-up segment playing (None: none)."""
        g = self.get_up
        self.steps.append({"t": now, "stamp": st.stamp, "mode": mode, "frame": frame, "crc": crc, "sent": sent,
                           "get_up": g.segment if g is not None and g.active else None})

    # ------------------------------------------------------------------ loop
    def run(self, seconds: float | None = None, damping_hold_s: float = 0.2) -> dict:
        sup, dt = self.supervisor, self.meta.control_dt
        main_thread = threading.current_thread() is threading.main_thread()
        prev = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)} if main_thread else {}
        if main_thread:  # SIGINT and SIGTERM end the run in damping; SIGUSR1 is an operator stop
            # SIGINT explicitly: a process started with `&` by a script inherits it ignored, and Python
            # then installs no KeyboardInterrupt handler of its own
            signal.signal(signal.SIGINT, _raise_interrupt)
            signal.signal(signal.SIGTERM, _raise_interrupt)
            signal.signal(signal.SIGUSR1, lambda *_: self.stop_requested.set())
        exit_reason = "run ended"
        gc_was_enabled = gc.isenabled()
        gc.collect()
        gc.disable()  # a collection inside a step is a millisecond late; the loop makes no reference cycles
        try:
            st = self.link.wait_for_state(self.state_timeout_s)
            start = time.monotonic()
            sup.transition("ramp", "state received", start, f"ramping over {self.safety.ramp_s:g} s")
            q_start, ramp_t0, k = st.q.copy(), None, 0
            next_tick = start
            while True:
                # the reference side of this step depends on no measurement: prepare it before the
                # state arrives, so the state-to-command time is the policy's alone
                self.source.poll()
                command = (self.source.command(k, next_tick) if sup.mode == "track" and not self.source.ended(k)
                           and not self.source.lost(time.monotonic(), self.safety.source_timeout_s) else None)
                if command is not None and self.warm_up:
                    self.tracker.warm_up()
                st = self._read_fresh()
                now = time.monotonic()
                fresh = sup.fresh(st.signature(), now)
                if self.get_up is not None and sup.mode == "track" and fresh and not sup.damping:
                    self.get_up.update(st.quat)  # a fall engages a get-up reference; up again releases it
                    if self.get_up.expired:
                        sup.trip("get_up_failed", now, f"not up {self.get_up.window_steps} steps after the fall")
                # a stale state changes nothing: a get-up under way goes on
                getting_up = self.get_up is not None and self.get_up.active and sup.mode == "track"
                if fresh and not sup.damping:
                    sup.check_state(st.quat, st.gyro, st.q, st.dq, now, tilt_allowed=getting_up)
                if np.isfinite(st.q).all():
                    self._last_q = st.q
                if self.stop_requested.is_set() or sup.stop_pressed(st.keys):
                    sup.trip("operator_stop", now, "stop key" if self.stop_requested.is_set() else "wireless controller stop button")
                crc, frame, sent = None, None, None
                if sup.mode == "ramp":
                    never = not self.source.ever_received()
                    if never and now - start > self.source_wait_s:
                        sup.trip("source_lost", now, f"no reference pose received in {self.source_wait_s:g} s")
                    elif not never and self.source.lost(now, self.safety.source_timeout_s):
                        sup.trip("source_lost", now, f"no reference pose for > {self.safety.source_timeout_s:g} s")
                    elif not self.source.ready():
                        crc = self.link.write(q_start, self.kp, self.kd)  # hold while waiting for the source
                    elif self.safety.ramp_s <= 0:  # no ramp: the policy starts from the measured state
                        sup.transition("track", "no ramp", now)
                        self.tracker.reset()
                    else:
                        ramp_t0 = now if ramp_t0 is None else ramp_t0
                        q, done = ramp_targets(q_start, self.source.goal(), now - ramp_t0, self.safety.ramp_s)
                        crc = self.link.write(q, self.kp, self.kd)
                        if done:
                            sup.transition("track", "ramp done", now)
                            self.tracker.reset()
                if sup.mode == "track" and crc is None:
                    if self.source.lost(now, self.safety.source_timeout_s):
                        sup.trip("source_lost", now, f"no reference pose for > {self.safety.source_timeout_s:g} s")
                    elif self.source.ended(k):
                        sup.trip("reference_end", now, f"after {k} policy steps")
                    else:
                        if getting_up:  # the user's motion waits at k meanwhile
                            command = self.get_up.command()
                        elif command is None:  # the first step after the ramp, or the first after a get-up
                            command = self.source.command(k, now)
                        targets, action, obs = self.tracker.step(st.quat, st.gyro, st.q, st.dq, command)
                        if not (sup.check_finite("observation", obs, now) or sup.check_finite("action", action, now)
                                or sup.check_finite("joint targets", targets, now)):
                            crc = self.link.write(targets, self.kp, self.kd)
                            sent = time.monotonic()
                            if not getting_up:
                                frame = k
                                k += 1
                                self.track_steps = k
                if sup.damping and crc is None:
                    crc = self._damp()
                self._log(now, st, sup.mode, frame, crc, sent)
                if seconds is not None and now - start >= seconds:
                    exit_reason = f"--seconds {seconds:g} reached"
                    break
                next_tick += dt
                delay = next_tick - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                else:
                    next_tick = time.monotonic()  # overran: no catch-up burst
        except KeyboardInterrupt:
            exit_reason = "interrupted (Ctrl-C / SIGTERM)"
        except BaseException as err:
            exit_reason = f"error: {err!r}"
            raise
        finally:
            sup.trip("exit", time.monotonic(), exit_reason)
            end = time.monotonic() + damping_hold_s
            while True:  # leave the robot in damping: keep sending it briefly (SDK writer, lossy links)
                try:
                    self._damp()
                except Exception:  # noqa: BLE001 - the link itself failed; nothing more to send
                    break
                if time.monotonic() >= end:
                    break
                time.sleep(0.005)
            for sig, handler in prev.items():
                signal.signal(sig, handler)
            if gc_was_enabled:
                gc.enable()
        return self.report(exit_reason)

    def report(self, exit_reason: str = "") -> dict:
        return {"exit_reason": exit_reason, "safety_events": self.supervisor.report(), "track_steps": self.track_steps,
                "get_ups": list(self.get_up.events) if self.get_up is not None else [],
                "source": self.source.kind, "source_counts": self.source.counts(), "safety_config": asdict(self.safety),
                "steps": self.steps}


def _raise_interrupt(*_):
    raise KeyboardInterrupt


def _stdin_stop(event: threading.Event) -> None:
    def wait():
        try:
            if sys.stdin.readline() != "":
                event.set()
        except Exception:  # noqa: BLE001
            pass

    threading.Thread(target=wait, daemon=True).start()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m rgmt.deploy.controller", description=__doc__.split("\n\n")[0])
    p.add_argument("--onnx", required=True, help="exported policy (recipes/export_onnx.py)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--reference", help="reference .npz (recipes/export_onnx.py --references, or MotionLibrary.export_reference)")
    src.add_argument("--teleop-port", type=int, help="UDP port of the network pose source (rgmt.deploy.teleop)")
    p.add_argument("--teleop-host", default="127.0.0.1", help="address to bind the pose source to (default 127.0.0.1)")
    p.add_argument("--teleop-delay", type=float, default=None, help="playback delay behind the newest pose (s; default lookahead + 0.1)")
    p.add_argument("--interface", default="lo", help="network interface on the robot's network (lo: the simulated robot)")
    p.add_argument("--seconds", type=float, default=None, help="stop (into damping) after this long; default: run until the end")
    p.add_argument("--ramp", type=float, default=SafetyConfig.ramp_s, help="start ramp duration (s)")
    p.add_argument("--state-timeout", type=float, default=2.0, help="how long to wait for the first LowState (s)")
    p.add_argument("--stale-timeout", type=float, default=SafetyConfig.stale_timeout_s)
    p.add_argument("--max-tilt", type=float, default=SafetyConfig.max_tilt_deg, help="degrees")
    p.add_argument("--joint-limit-margin", type=float, default=SafetyConfig.joint_limit_margin, help="rad beyond a joint's range")
    p.add_argument("--frozen-joint", type=float, default=SafetyConfig.frozen_joint_s,
                   help="s a joint's reading may stay bit-identical while the rest changes (0: no check)")
    p.add_argument("--no-wireless", action="store_true", help="do not read the wireless controller")
    p.add_argument("--realtime", type=int, default=0, metavar="PRIORITY",
                   help="run under SCHED_FIFO at this priority (1-99; needs root / CAP_SYS_NICE); 0: normal scheduling")
    p.add_argument("--fresh-poll", type=float, default=0.0001, help="s between reads while waiting for the next LowState (0: spin)")
    p.add_argument("--no-warm-up", action="store_true", help="do not rerun the network before each step (OnnxTracker.warm_up)")
    p.add_argument("--cpus", default=None, help="pin the control loop (not the SDK's threads) to these CPUs, e.g. 1 or 2,3")
    p.add_argument("--get-up", default=None, metavar="NPZ",
                   help="get-up references (a release's get_up.npz) for a policy trained with them: at a fall (pelvis "
                        "tilt above --get-up-tilt) it tracks a get-up, then the reference resumes; the tilt limit waits meanwhile")
    p.add_argument("--get-up-tilt", type=float, default=45.0, help="degrees of pelvis tilt that count as a fall (below --max-tilt)")
    p.add_argument("--log", default=None, help="write the run's report (events, per-step log) here as JSON")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO, format="%(asctime)s %(name)s: %(message)s")

    from rgmt.deploy.unitree import G1Link, pin_cpus, set_realtime

    tracker = OnnxTracker(args.onnx)
    meta = tracker.meta
    try:
        scheduling = set_realtime(args.realtime)
        check_policy_for_robot(meta)
        if args.reference:
            source = FileSource(load_reference(args.reference), meta)
            if abs(1.0 / source.reference.fps - meta.control_dt) > 1e-6:
                raise RobotError(f"reference at {source.reference.fps} fps, the policy runs at {1 / meta.control_dt:g} Hz")
        else:
            from rgmt.deploy.streaming import ReferenceStream
            from rgmt.deploy.teleop import PoseReceiver

            L = meta.window_half_length
            lookahead = L if meta.lookahead is None else meta.lookahead
            stream = ReferenceStream(meta.control_dt, L, lookahead=lookahead, buffer_s=max(2.0, 2 * (L + 1) * meta.control_dt))
            receiver = PoseReceiver(stream, args.teleop_port, args.teleop_host)
            delay = lookahead * meta.control_dt + 0.1 if args.teleop_delay is None else args.teleop_delay
            source = NetworkSource(receiver, delay)
        link = G1Link(args.interface, meta.joint_names, read_wireless=not args.no_wireless)
        # after the SDK started its threads: only the control loop is pinned, so a state arriving
        # while the loop computes is still delivered at once by a reader thread on another CPU
        scheduling += f", control loop on {pin_cpus(args.cpus)}"
        get_up = None
        if args.get_up:
            from rgmt.deploy.get_up import GetUpSwitch, load_get_up

            if args.get_up_tilt >= args.max_tilt:
                raise RobotError(f"--get-up-tilt {args.get_up_tilt:g} must be below --max-tilt {args.max_tilt:g}: a fall "
                                 "must engage the get-up before the tilt limit damps the robot")
            get_up = GetUpSwitch(load_get_up(args.get_up), meta.window_half_length, meta.lookahead,
                                 control_dt=meta.control_dt, fall_tilt_deg=args.get_up_tilt)
    except RobotError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    safety = SafetyConfig(ramp_s=args.ramp, stale_timeout_s=args.stale_timeout, max_tilt_deg=args.max_tilt,
                          joint_limit_margin=args.joint_limit_margin,
                          frozen_joint_s=args.frozen_joint)
    xml = Path(args.onnx).with_name(meta.model_file)
    ctl = Controller(tracker, link, source, safety, model_path=xml if xml.is_file() else None, state_timeout_s=args.state_timeout,
                     fresh_poll_s=args.fresh_poll, warm_up=not args.no_warm_up, get_up=get_up)
    if sys.stdin is not None and sys.stdin.isatty():
        _stdin_stop(ctl.stop_requested)
        print("press Enter to stop (damping)", file=sys.stderr)
    rc = 0
    try:
        report = ctl.run(args.seconds)
        report["scheduling"] = scheduling
    except RobotError as err:
        print(f"error: {err}", file=sys.stderr)
        report, rc = ctl.report(f"error: {err}"), 2
    if args.log:
        Path(args.log).parent.mkdir(parents=True, exist_ok=True)
        Path(args.log).write_text(json.dumps(report))
    for e in report["safety_events"]:
        print(f"[{e['t']:8.3f} s] {e['mode_from']} -> {e['mode_to']}: {e['reason']} {e['detail']}", file=sys.stderr)
    return rc


if __name__ == "__main__":
    exit_without_sdk_teardown(main())
