"""Deployment on the robot's protocol: the controller and its safety supervisor, the simulated G1
over DDS (two processes on loopback), fault injection, and the UDP teleoperation source.

Tests marked ``dds`` need the Unitree SDK bindings (``far-unitree-sdk``, the ``robot`` extra) and
skip with the reason where they are not importable."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
import pytest

pytest.importorskip("onnxruntime")

from rgmt.deploy import teleop  # noqa: E402
from rgmt.deploy.controller import Controller, FileSource, check_policy_for_robot  # noqa: E402
from rgmt.deploy.metadata import read_metadata  # noqa: E402
from rgmt.deploy.mujoco_runner import OnnxTracker, TrackingMetrics, default_model_path, run_clip  # noqa: E402
from rgmt.deploy.reference import ReferenceClip, load_reference  # noqa: E402
from rgmt.deploy.safety import SafetyConfig, SafetySupervisor, ramp_targets  # noqa: E402
from rgmt.deploy.streaming import ReferenceStream  # noqa: E402
from rgmt.deploy.unitree import G1_MOTOR_JOINTS, KEY_BITS, RobotError, RobotState, check_interface, motor_order  # noqa: E402
from rgmt.robot import g1  # noqa: E402

HAVE_SDK = importlib.util.find_spec("unitree_interface") is not None
dds = pytest.mark.skipif(not HAVE_SDK, reason="Unitree SDK bindings not installed (pip install 'rgmt[robot]': far-unitree-sdk)")


@pytest.fixture(scope="module")
def realtime() -> int:
    """SCHED_FIFO priority for the timed DDS runs where the machine grants it (root), else 0. The
    limits below are the loop's own (a command within milliseconds, damping within 80-350 ms); a
    training run beside the suite must not decide them, and under SCHED_FIFO it does not."""
    from rgmt.deploy.unitree import realtime_available

    return 10 if realtime_available(10) else 0


@pytest.fixture()
def cpu_hog():
    """One busy process per core at normal priority for the length of a test: a training run."""
    import multiprocessing as mp

    procs = [mp.get_context("spawn").Process(target=_spin, daemon=True) for _ in range(os.cpu_count() or 1)]
    for p in procs:
        p.start()
    yield procs
    for p in procs:
        p.terminate()
        p.join(5)


def _spin() -> None:
    x = 0
    while True:
        x = (x * 1103515245 + 12345) % 2147483648


def truncated(ref: ReferenceClip, frames: int) -> ReferenceClip:
    return replace(ref, **{k: getattr(ref, k)[:frames] for k in ("root_pos", "root_quat", "root_lin_vel_w", "root_ang_vel_w",
                                                                 "joint_pos", "joint_vel", "command", "body_pos_w")})


# ------------------------------------------------------------------ protocol glue, no SDK needed
def test_g1_motor_order_is_rgmt_joint_order_and_mismatches_are_named():
    assert G1_MOTOR_JOINTS == tuple(g1.JOINT_NAMES)
    assert (motor_order(reversed(G1_MOTOR_JOINTS)) == np.arange(29)[::-1]).all()
    with pytest.raises(RobotError, match="unknown joints \\['elbow'\\]"):
        motor_order(list(G1_MOTOR_JOINTS[:-1]) + ["elbow"])


def test_interface_and_policy_errors(bundle):
    with pytest.raises(RobotError, match="'nonexistent0' does not exist.*lo"):
        check_interface("nonexistent0")
    meta = read_metadata(bundle[0])
    check_policy_for_robot(meta)
    with pytest.raises(RobotError, match="control_dt 0.01"):
        check_policy_for_robot(replace(meta, control_dt=0.01))
    with pytest.raises(RobotError, match="joint order"):
        check_policy_for_robot(replace(meta, joint_names=meta.joint_names[:28]))


def test_controller_cli_reports_a_missing_interface(bundle):
    r = subprocess.run([sys.executable, "-m", "rgmt.deploy.controller", "--onnx", str(bundle[0]), "--reference", str(bundle[1]),
                        "--interface", "nonexistent0"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "network interface 'nonexistent0' does not exist" in r.stderr


def test_safety_checks_latch_damping():
    lo, hi = -np.ones(29), np.ones(29)
    cfg = SafetyConfig(stale_timeout_s=0.1, frozen_joint_s=0.1)
    upright, q, dq = np.array([1.0, 0, 0, 0]), np.zeros(29), np.zeros(29)

    def sup():
        s = SafetySupervisor(cfg, lo, hi, t0=0.0)
        s.transition("ramp", "test", 0.0)
        return s

    s = sup()
    assert s.check_state(upright, np.zeros(3), q, dq, 0.0) is None and s.mode == "ramp"
    assert s.fresh(b"a", 0.0) and not s.fresh(b"a", 0.05) and s.mode == "ramp"
    s.fresh(b"a", 0.15)
    assert s.mode == "damping" and s.events[-1].reason == "stale_state"
    assert not s.transition("track", "x", 0.2) and s.mode == "damping"  # latched
    s = sup()
    assert s.check_state(upright, np.zeros(3), np.where(np.arange(29) == 4, np.nan, 0.0), dq, 0.0) == "non_finite"
    s = sup()
    assert s.check_state(upright, np.zeros(3), np.where(np.arange(29) == 4, 1.2, 0.0), dq, 0.0) == "joint_limit"
    assert s.events[-1].detail.startswith("joint 4")
    a = np.radians(70)
    s = sup()
    assert s.check_state(np.array([np.cos(a / 2), np.sin(a / 2), 0, 0]), np.zeros(3), q, dq, 0.0) == "tilt"
    s = sup()
    moving = lambda t: np.where(np.arange(29) == 7, 0.3, 0.01 * t)  # noqa: E731  joint 7 never changes
    for t in np.arange(0.0, 0.2, 0.02):
        r = s.check_state(upright, np.zeros(3), moving(t), dq, t)
    assert r == "frozen_joint" and "joint 7" in s.events[-1].detail
    s = sup()
    assert s.stop_pressed(1 << KEY_BITS["select"]) and not s.stop_pressed(1 << KEY_BITS["A"])
    target, done = ramp_targets(np.zeros(3), np.ones(3), 0.5, 1.0)
    assert np.allclose(target, 0.5) and not done and ramp_targets(np.zeros(3), np.ones(3), 1.5, 1.0)[1]


class LockstepLink:
    """A G1Link stand-in that is plain MuJoCo: each policy command steps the physics one control
    period, so the controller must reproduce the in-process runner exactly."""

    def __init__(self, tracker, ref: ReferenceClip, fail_at: int | None = None, exc=KeyboardInterrupt):
        from rgmt.deploy.mujoco_runner import _actuator_order

        self.model = mujoco.MjModel.from_xml_path(str(default_model_path()))
        self.data = mujoco.MjData(self.model)
        self.act = _actuator_order(self.model, tracker.meta.joint_names)
        self.meta, self.ref, self.fail_at, self.exc = tracker.meta, ref, fail_at, exc
        d = self.data
        d.qpos[:3], d.qpos[3:7], d.qpos[7:] = ref.root_pos[0], ref.root_quat[0], ref.joint_pos[0]
        d.qpos[7:] = np.clip(d.qpos[7:], self.meta.start_joint_lower, self.meta.start_joint_upper)
        from rgmt.deploy.npmath import quat_apply_inverse

        d.qvel[:3], d.qvel[3:6] = ref.root_lin_vel_w[0], quat_apply_inverse(ref.root_quat[0], ref.root_ang_vel_w[0])
        d.qvel[6:] = ref.joint_vel[0]
        mujoco.mj_forward(self.model, d)
        self.body_ids = np.array([mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in ref.body_names])
        root = ref.body_names.index(self.meta.root_body)
        self.metrics = TrackingMetrics(root, np.array([ref.body_names.index(b) for b in self.meta.keypoint_bodies]))
        self.metrics.add(d.xpos[self.body_ids].copy(), ref.body_pos_w[0], d.qpos[3:7], ref.root_quat[0], count_position=False)
        self.policy_steps, self.damping_writes, self.stamp = 0, 0, 0

    def wait_for_state(self, timeout_s):
        return self.read()

    def read(self):
        d = self.data
        return RobotState(d.qpos[3:7].copy(), d.qvel[3:6].copy(), d.qpos[7:].copy(), d.qvel[6:].copy(), float(self.stamp), 0)

    def write(self, q_target, kp, kd, dq_target=None, tau_ff=None):
        if not np.any(kp):
            self.damping_writes += 1
            return 0
        if self.fail_at is not None and self.policy_steps == self.fail_at:
            err = self.exc("injected")  # an exception to raise, or a callable that does something else (None)
            if err is not None:
                raise err
        self.data.ctrl[self.act] = q_target
        for _ in range(self.meta.decimation):
            mujoco.mj_step(self.model, self.data)
        self.policy_steps += 1
        self.stamp += 1
        f = self.policy_steps
        self.metrics.add(self.data.xpos[self.body_ids].copy(), self.ref.body_pos_w[f], self.data.qpos[3:7], self.ref.root_quat[f])
        return 0


def test_controller_reproduces_the_in_process_runner_and_ends_in_damping(bundle):
    """The controller's observation and control law are the runner's (one implementation): driven in
    lockstep with plain MuJoCo it tracks identically; the end of the reference is a damping exit."""
    onnx, ref_path = bundle
    ref = truncated(load_reference(ref_path), 16)
    inproc = run_clip(OnnxTracker(onnx), ref)
    tracker = OnnxTracker(onnx)
    link = LockstepLink(tracker, ref)
    ctl = Controller(tracker, link, FileSource(ref, tracker.meta), SafetyConfig(ramp_s=0.0, max_tilt_deg=180, frozen_joint_s=0))
    report = ctl.run(seconds=1.0, damping_hold_s=0.02)
    assert link.policy_steps == ref.num_frames - 1 == report["track_steps"]
    assert link.metrics.result()["mpjpe_mm"] == pytest.approx(inproc.mpjpe_mm, rel=1e-6)
    reasons = [e["reason"] for e in report["safety_events"]]
    assert reasons == ["state received", "no ramp", "reference_end"] and link.damping_writes > 0
    assert report["safety_events"][-1]["mode_to"] == "damping"


@pytest.mark.parametrize("exc", [KeyboardInterrupt, RuntimeError])
def test_every_exit_path_ends_in_damping(bundle, exc):
    onnx, ref_path = bundle
    ref = truncated(load_reference(ref_path), 30)
    tracker = OnnxTracker(onnx)
    link = LockstepLink(tracker, ref, fail_at=5, exc=exc)
    ctl = Controller(tracker, link, FileSource(ref, tracker.meta), SafetyConfig(ramp_s=0.0, max_tilt_deg=180))
    if exc is KeyboardInterrupt:
        report = ctl.run(seconds=5.0, damping_hold_s=0.02)
        assert "interrupted" in report["exit_reason"]
    else:
        with pytest.raises(RuntimeError, match="injected"):
            ctl.run(seconds=5.0, damping_hold_s=0.02)
    assert ctl.supervisor.damping and ctl.supervisor.events[-1].reason == "exit" and link.damping_writes > 0


def test_ctrl_c_works_when_sigint_was_inherited_ignored(bundle):
    """A shell script that starts the controller with ``&`` hands it SIGINT ignored, and Python then
    installs no KeyboardInterrupt handler: the controller sets its own for the run (and puts the old
    one back), so a SIGINT still ends in damping."""
    onnx, ref_path = bundle
    ref = truncated(load_reference(ref_path), 30)
    tracker = OnnxTracker(onnx)
    link = LockstepLink(tracker, ref, fail_at=5, exc=lambda _: os.kill(os.getpid(), signal.SIGINT))
    ctl = Controller(tracker, link, FileSource(ref, tracker.meta), SafetyConfig(ramp_s=0.0, max_tilt_deg=180))
    prev = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        report = ctl.run(seconds=5.0, damping_hold_s=0.02)
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, prev)
    assert "interrupted" in report["exit_reason"] and report["track_steps"] < 10, report["exit_reason"]
    assert ctl.supervisor.events[-1].reason == "exit" and link.damping_writes > 0


def test_warm_up_reruns_the_network_and_changes_nothing(bundle):
    """The controller reruns the last inputs before each step (caches); actions stay the same."""
    onnx, ref_path = bundle
    ref = load_reference(ref_path)
    from rgmt.deploy.mujoco_runner import offline_commands

    plain, warmed = OnnxTracker(onnx), OnnxTracker(onnx)
    warmed.warm_up()  # before any step: nothing to rerun
    cmds = offline_commands(ref, plain.meta)
    rng = np.random.default_rng(0)
    for k in range(4):
        q = ref.joint_pos[k] + 0.05 * rng.standard_normal(29)
        state = (ref.root_quat[k], 0.1 * rng.standard_normal(3), q, rng.standard_normal(29))
        a = plain.step(*state, cmds(k))[1]
        warmed.warm_up()
        b = warmed.step(*state, cmds(k))[1]
        assert np.array_equal(a, b)
    assert np.array_equal(plain.history, warmed.history) and np.array_equal(plain.last_action, warmed.last_action)


def test_cpu_pinning_choices_and_errors():
    import os

    from rgmt.deploy.sim2sim import resolve_cpus
    from rgmt.deploy.unitree import pin_cpus

    allowed = sorted(os.sched_getaffinity(0))
    robot, controller = resolve_cpus("auto", "auto")
    if len(allowed) >= 2:
        assert (robot, controller) == (str(allowed[0]), str(allowed[-1]))
    else:
        assert robot is controller is None
    assert resolve_cpus("none", "3") == (None, "3") and resolve_cpus("", None) == (None, None)
    assert pin_cpus(None) == "any CPU"
    with pytest.raises(RobotError, match="expected CPU numbers"):
        pin_cpus("one")
    with pytest.raises(RobotError, match="cannot pin to CPUs '4096'"):
        pin_cpus("4096")
    result = {}
    worker = threading.Thread(target=lambda: result.update(line=pin_cpus(str(allowed[-1])), now=os.sched_getaffinity(0)))
    worker.start()
    worker.join()  # pinned in a thread of its own: affinity is per thread, this one keeps its CPUs
    assert result == {"line": f"CPUs {allowed[-1]}", "now": {allowed[-1]}} and sorted(os.sched_getaffinity(0)) == allowed


# ------------------------------------------------------------------ teleoperation messages
def _pose(i=0):
    return teleop.encode_pose(i, 1.5 + i * 0.02, [0, 0, 0.8], [1, 0, 0, 0], np.linspace(-0.5, 0.5, 29))


def test_pose_message_format_round_trip_and_rejections():
    msg = _pose(7)
    assert len(msg) == teleop.MESSAGE_SIZE == 164 and msg[:4] == b"RGMT" and msg[4] == 1
    seq, ts, pos, quat, joints = teleop.decode_pose(msg)
    assert seq == 7 and ts == pytest.approx(1.64) and np.allclose(joints, np.linspace(-0.5, 0.5, 29), atol=1e-6)
    for kind in teleop.BAD_KINDS:
        with pytest.raises(teleop.MessageError) as err:
            teleop.decode_pose(teleop.bad_message(kind, msg))
        assert err.value.kind == kind
    assert pytest.raises(teleop.MessageError, teleop.decode_pose, b"").value.kind == "truncated"


def test_receiver_counts_and_drops_bad_input_with_bounded_memory():
    stream = ReferenceStream(0.02, 2, lookahead=0, buffer_s=1.0)
    rx = teleop.PoseReceiver(stream, port=0, max_frames=20)
    assert rx.address[0] == "127.0.0.1"  # loopback unless told otherwise
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for i in range(10):
            tx.sendto(_pose(i), rx.address)
            tx.sendto(teleop.bad_message(teleop.BAD_KINDS[i % 5], _pose(i)), rx.address)
        tx.sendto(b"x" * 9000, rx.address)  # a jumbo datagram
        tx.sendto(_pose(3), rx.address)  # duplicate
        time.sleep(0.05)
        rx.poll()
        c = rx.counts()
        assert c["receiver"]["datagrams"] == 22 and c["stream"]["accepted"] == 10 and c["stream"]["duplicate"] == 1
        assert {k: c["receiver"][k] for k in teleop.BAD_KINDS} == {"truncated": 2, "oversized": 3, "bad_magic": 2,
                                                                  "wrong_version": 2, "malformed": 2}
        for i in range(10, 60):  # more than max_frames within the buffer: refused, not stored
            tx.sendto(teleop.encode_pose(i, 1.5 + i * 0.001, [0, 0, 0.8], [1, 0, 0, 0], np.zeros(29)), rx.address)
        time.sleep(0.05)
        rx.poll()
        assert len(stream) <= 20 and rx.stats.overflow > 0
    finally:
        tx.close()
        rx.close()


# ------------------------------------------------------------------ over DDS: two processes on loopback
@dds
def test_no_robot_answering_is_a_clear_error(bundle):
    from rgmt.deploy.sim2sim import dds_lock
    from rgmt.deploy.unitree import G1Link

    with dds_lock("lo"):
        link = G1Link("lo", G1_MOTOR_JOINTS)
        with pytest.raises(RobotError, match="no robot answered on interface 'lo' within 0.3 s"):
            link.wait_for_state(0.3)


@dds
def test_sim2sim_over_dds_tracks_and_measures_latency(bundle, tmp_path, realtime):
    from rgmt.deploy.sim2sim import run_over_dds
    from rgmt.deploy.sim_robot import analyze

    onnx, ref_path = bundle
    # an untrained smoke policy on a loaded machine may tip or over-bend a joint: this test is about
    # the DDS path and its latency, so only those two checks are widened (the fault tests keep them)
    from rgmt.deploy.sim2sim import resolve_cpus

    robot_cpus, controller_cpus = resolve_cpus("auto", "auto")  # as recipes/sim2sim.py runs them
    pin = lambda cpus: ["--cpus", cpus] if cpus else []  # noqa: E731
    run = run_over_dds(onnx, ref_path, tmp_path, seconds=1.0, ramp_s=0.5, robot_args=pin(robot_cpus), realtime=realtime,
                       controller_args=["--max-tilt", "180", "--joint-limit-margin", "3.0", *pin(controller_cpus)])
    report = run["controller"]
    assert run["controller_rc"] == 0 and report is not None, run["controller_stderr"]
    assert [e["reason"] for e in report["safety_events"]][:2] == ["state received", "ramp done"], report["safety_events"]
    assert report["safety_events"][-1]["mode_to"] == "damping"
    assert run["robot"]["commands_received"] >= 40  # 50 Hz for ~1 s
    res = analyze(report, run["robot_log"], load_reference(ref_path), read_metadata(onnx))
    assert res["tracked_steps"] > 5 and np.isfinite(res["mpjpe_mm"])
    assert res["latency_ms"]["n"] > 5 and 0 < res["latency_ms"]["p50"] < 20
    parts = res["latency_parts_ms"]  # the three legs of a command's way are each positive and add up to the total
    assert set(parts) == {"publish_to_read", "read_to_sent", "sent_to_arrival"} and all(p["p50"] > 0 for p in parts.values())
    assert sum(p["p50"] for p in parts.values()) == pytest.approx(res["latency_ms"]["p50"], rel=0.5)


TWIST2_MODEL = Path(__file__).resolve().parents[2] / "shared" / "peers" / "twist2" / "g1_sim2sim_29dof.xml"


def test_motor_effort_reads_each_models_own_limits():
    from rgmt.deploy.mujoco_runner import _actuator_order
    from rgmt.deploy.sim_robot import motor_effort

    ours = mujoco.MjModel.from_xml_path(str(default_model_path()))
    act = _actuator_order(ours, list(G1_MOTOR_JOINTS))
    np.testing.assert_allclose(motor_effort(ours, act), ours.actuator_forcerange[act, 1])
    if not TWIST2_MODEL.is_file():
        pytest.skip(f"TWIST2's model not available: {TWIST2_MODEL}")
    theirs = mujoco.MjModel.from_xml_path(str(TWIST2_MODEL))  # torque motors, limits on the joints
    act = _actuator_order(theirs, list(G1_MOTOR_JOINTS))
    effort = motor_effort(theirs, act)
    assert effort[0] == 88.0 and effort[3] == 139.0 and np.isfinite(effort).all() and (effort > 0).all()


def test_sim2sim_refuses_a_robot_model_that_does_not_fit(tmp_path):
    from rgmt.errors import IncompatiblePolicyError
    from tests.scripts import RECIPES, load_script

    sim2sim = load_script(RECIPES / "sim2sim.py", "rgmt_recipe_sim2sim")
    xml = tmp_path / "arm.xml"
    xml.write_text('<mujoco><worldbody><body name="pelvis"><freejoint/><geom size="0.1"/>'
                   '<body name="b"><joint name="left_hip_pitch_joint"/><geom size="0.05"/></body></body></worldbody>'
                   '<actuator><motor joint="left_hip_pitch_joint"/></actuator></mujoco>')
    with pytest.raises(IncompatiblePolicyError, match="does not fit the policy"):
        sim2sim.check_robot_model(str(xml), ["pelvis"])
    (tmp_path / "broken.xml").write_text("<mujoco><worldbody><body")
    with pytest.raises(IncompatiblePolicyError, match="cannot load"):
        sim2sim.check_robot_model(str(tmp_path / "broken.xml"), ["pelvis"])
    if TWIST2_MODEL.is_file():
        sim2sim.check_robot_model(str(TWIST2_MODEL), list(g1.BODY_NAMES))  # fits: no error


@dds
def test_the_simulated_robot_runs_a_torque_motor_model_with_pd_at_physics_rate(bundle, tmp_path):
    """TWIST2's MJCF (torque motors, 1 ms physics) behind DDS: the drivers' PD law runs in the robot."""
    from rgmt.deploy.sim2sim import run_over_dds
    from rgmt.deploy.sim_robot import analyze

    if not TWIST2_MODEL.is_file():
        pytest.skip(f"TWIST2's model not available: {TWIST2_MODEL}")
    onnx, ref_path = bundle
    run = run_over_dds(onnx, ref_path, tmp_path, seconds=1.0, ramp_s=0.5, robot_args=["--model", str(TWIST2_MODEL)],
                       controller_args=["--max-tilt", "180", "--joint-limit-margin", "3.0"])
    assert run["controller_rc"] == 0 and run["controller"] is not None, run["controller_stderr"]
    robot = run["robot"]
    assert robot["pd"] == "torque motors, PD at physics rate" and robot["physics_dt"] == 0.001
    assert robot["model"] == str(TWIST2_MODEL) and robot["commands_received"] >= 40
    res = analyze(run["controller"], run["robot_log"], load_reference(ref_path), read_metadata(onnx))
    assert res["tracked_steps"] > 5 and np.isfinite(res["mpjpe_mm"])


FAULTS = {  # fault -> (expected reason, allowed time to damping in ms, extra controller args)
    "stop": ("stale_state", 250, []),
    "nan": ("non_finite", 80, []),
    "tilt": ("tilt", 80, []),
    "freeze:20": ("frozen_joint", 350, []),
    "button": ("operator_stop", 80, []),
}


GANTRY = ["--gantry-s", "1000"]  # the simulated robot hangs in its gantry: nothing but the fault can trip damping


@dds
@pytest.mark.parametrize("fault", list(FAULTS))
def test_fault_injection_reaches_damping_in_time(bundle, tmp_path, fault, realtime):
    """Faults injected by the simulated robot 0.6 s after the first command (during a long ramp, the
    robot in its gantry): the first damping is for that fault and reaches the robot in time."""
    _fault_reaches_damping(bundle, tmp_path, fault, realtime)


@dds
def test_the_timed_checks_hold_beside_a_cpu_bound_process(bundle, tmp_path, realtime, cpu_hog):
    """Every core busy at normal priority (as when a training run shares the machine): a fault
    still reaches damping within its limit, and a command within milliseconds."""
    if not realtime:
        pytest.skip("this machine grants no SCHED_FIFO: under load the loop's timing is the machine's")
    # start-up (imports, DDS discovery) is not timed and is slow on busy cores: a longer run
    _fault_reaches_damping(bundle, tmp_path / "nan", "nan", realtime, seconds=6.0)
    _fault_reaches_damping(bundle, tmp_path / "button", "button", realtime, seconds=6.0)


def _fault_reaches_damping(bundle, tmp_path, fault, realtime, seconds=1.5):
    from rgmt.deploy.sim2sim import run_over_dds
    from rgmt.deploy.sim_robot import time_to_damping

    onnx, ref_path = bundle
    kind, _, arg = fault.partition(":")
    reason, limit_ms, extra = FAULTS[fault]
    run = run_over_dds(onnx, ref_path, tmp_path, seconds=seconds, ramp_s=10.0, faults=[f"{kind}@0.6" + (f":{arg}" if arg else "")],
                       controller_args=extra, robot_args=GANTRY, realtime=realtime)
    report = run["controller"]
    assert report is not None, run["controller_stderr"]
    damping = [e for e in report["safety_events"] if e["mode_to"] == "damping"]
    assert damping and damping[0]["reason"] == reason, report["safety_events"]
    (t,) = time_to_damping(run["robot_log"])
    assert t["time_to_damping_ms"] is not None and t["time_to_damping_ms"] < limit_ms, t


@dds
def test_ctrl_c_ends_in_damping_at_the_robot(bundle, tmp_path, realtime):
    from rgmt.deploy.sim2sim import run_over_dds

    onnx, ref_path = bundle
    run = run_over_dds(onnx, ref_path, tmp_path, seconds=20.0, ramp_s=10.0, robot_args=GANTRY, controller_signal=(1.0, signal.SIGINT),
                       realtime=realtime)
    report = run["controller"]
    assert report is not None and "interrupted" in report["exit_reason"], run["controller_stderr"]
    assert [e["reason"] for e in report["safety_events"]] == ["state received", "exit"]
    arrivals = np.load(run["robot_log"])["arrivals"]
    damping = arrivals[arrivals[:, 2] > 0, 0]
    assert damping.min() >= run["signal_time"] and damping.min() - run["signal_time"] < 0.1
    assert arrivals[-1, 2] == 1.0  # the last command the robot received is damping


@dds
def test_sigusr1_is_an_operator_stop(bundle, tmp_path, realtime):
    from rgmt.deploy.sim2sim import run_over_dds

    onnx, ref_path = bundle
    run = run_over_dds(onnx, ref_path, tmp_path, seconds=3.0, ramp_s=10.0, robot_args=GANTRY, controller_signal=(0.5, signal.SIGUSR1),
                       realtime=realtime)
    report = run["controller"]
    assert report is not None, run["controller_stderr"]
    assert [e["reason"] for e in report["safety_events"]] == ["state received", "operator_stop"]
    arrivals = np.load(run["robot_log"])["arrivals"]
    damping = arrivals[arrivals[:, 2] > 0, 0]
    assert damping.min() >= run["signal_time"] and damping.min() - run["signal_time"] < 0.1


@dds
def test_teleop_replay_through_the_network_into_the_simulated_robot(bundle, tmp_path):
    """A clip replayed at 30 Hz with jitter, drops, reordering and bad messages drives the simulated
    robot through the controller; bad messages are counted and dropped, nothing crashes."""
    from rgmt.deploy.sim2sim import run_over_dds

    onnx, ref_path = bundle
    ref = load_reference(ref_path)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sent, stop = {}, threading.Event()

    def send():
        time.sleep(1.0)
        sent.update(teleop.replay(ref.root_pos, ref.root_quat, ref.joint_pos, ref.fps, port=port, jitter_s=0.05,
                                  drop_prob=0.1, bad_every=5, seed=1, stop=stop))

    th = threading.Thread(target=send)
    th.start()
    try:
        run = run_over_dds(onnx, ref_path, tmp_path, seconds=3.0, ramp_s=0.5,
                           controller_args=["--teleop-port", str(port), "--max-tilt", "180"])
    finally:
        stop.set()
        th.join()
    report = run["controller"]
    assert report is not None, run["controller_stderr"]
    counts = report["source_counts"]
    (tmp_path / "teleop_counts.json").write_text(json.dumps({"sent": sent, "received": counts}))
    assert report["source"] == "network" and report["track_steps"] > 10
    assert [e["reason"] for e in report["safety_events"]][:2] == ["state received", "ramp done"]
    rx = counts["receiver"]
    assert rx["rejected"] > 0 and rx["rejected"] == sum(rx[k] for k in teleop.BAD_KINDS) and rx["overflow"] == 0
    assert counts["stream"]["accepted"] > 30 and sent["reordered"] > 0


def test_robot_modules_do_not_import_torch():
    code = ("import sys, rgmt.deploy.controller, rgmt.deploy.sim_robot, rgmt.deploy.teleop, rgmt.deploy.safety, "
            "rgmt.deploy.unitree, rgmt.deploy.sim2sim; "
            "bad = [m for m in ('torch', 'torchrl', 'tensordict') if m in sys.modules]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
