"""Run the controller against the simulated G1 over DDS: two processes, the robot's protocol.

:func:`run_over_dds` starts :mod:`rgmt.deploy.sim_robot` and :mod:`rgmt.deploy.controller` as
separate processes on one interface (``lo``), waits for both and returns the controller's report,
the robot's summary and the path of its log (analysed by
:func:`rgmt.deploy.sim_robot.analyze` / :func:`~rgmt.deploy.sim_robot.time_to_damping`).

The SDK only allows DDS domain 0, so two such runs on one machine would hear each other: runs
take an exclusive lock (``/tmp/rgmt-dds-<interface>.lock``) for their duration.
"""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def dds_lock(interface: str):
    with open(Path(os.environ.get("TMPDIR", "/tmp")) / f"rgmt-dds-{interface}.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def resolve_cpus(robot: str | None, controller: str | None) -> tuple[str | None, str | None]:
    """CPU choices for the two processes: ``auto``, the robot on the first CPU this process may
    use and the controller on the last (with two or more; a robot and its control computer are two
    machines, and sharing the cores raised the p99 latency here, docs/guides/robot.md); ``none``
    or "": any CPU; anything else is passed on (``--cpus``)."""
    allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    auto = (str(allowed[0]), str(allowed[-1])) if len(allowed) >= 2 else (None, None)

    def pick(value, default):
        return default if value == "auto" else None if value in (None, "", "none") else str(value)

    return pick(robot, auto[0]), pick(controller, auto[1])


def _wait_ready(proc: subprocess.Popen, stdout: Path, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if "simulated G1 ready" in stdout.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            raise RuntimeError(f"the simulated robot exited (rc {proc.returncode}) before it was ready: {stdout.read_text()[-2000:]}")
        time.sleep(0.05)
    raise RuntimeError("the simulated robot did not start in time")


def _wait_line(path: Path, text: str, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if text in path.read_text(errors="replace"):
            return True
        time.sleep(0.01)
    return False


def run_over_dds(onnx, reference, out, interface: str = "lo", seconds: float = 10.0, ramp_s: float = 1.0,
                 faults=(), controller_args=(), robot_args=(), controller_start_delay_s: float = 0.0,
                 controller_signal: tuple[float, int] | None = None, timeout_s: float = 120.0, realtime: int = 0) -> dict:
    """Both processes for ``seconds`` of controller time (ramp included); files go to ``out``.

    ``faults``: :class:`rgmt.deploy.sim_robot.Fault` strings (``"stop@2"``); ``controller_signal``
    ``(after_s, signum)`` sends a signal to the controller that long after the robot received its
    first command (Ctrl-C tests). ``realtime`` runs both under ``SCHED_FIFO`` at that priority
    (root; :func:`rgmt.deploy.unitree.realtime_available`): their timing then holds beside a
    CPU-bound process.
    Returns ``{"controller": report, "robot": summary, "robot_log": path, "controller_rc": rc}``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    robot_log, ctl_log = out / "robot.npz", out / "controller.json"
    for f in (robot_log, ctl_log):
        f.unlink(missing_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    robot_seconds = seconds + 8.0 + controller_start_delay_s  # controller start-up (imports, DDS discovery) + margin
    rt = ["--realtime", str(int(realtime))] if realtime else []
    robot_cmd = [sys.executable, "-m", "rgmt.deploy.sim_robot", "--interface", interface, "--seconds", str(robot_seconds),
                 "--log", str(robot_log), *rt, *robot_args]
    if reference is not None:
        robot_cmd += ["--start", str(reference)]
    for f in faults:
        robot_cmd += ["--fault", str(f)]
    ctl_cmd = [sys.executable, "-m", "rgmt.deploy.controller", "--onnx", str(onnx), "--interface", interface,
               "--seconds", str(seconds), "--ramp", str(ramp_s), "--log", str(ctl_log), "--quiet", *rt, *controller_args]
    if reference is not None and "--teleop-port" not in controller_args:
        ctl_cmd += ["--reference", str(reference)]
    with dds_lock(interface):
        robot_out = out / "robot.stdout"
        robot = subprocess.Popen(robot_cmd, stdout=open(robot_out, "w"), stderr=open(out / "robot.stderr", "w"), env=env)
        try:
            _wait_ready(robot, robot_out, 30.0)
            time.sleep(controller_start_delay_s)
            ctl = subprocess.Popen(ctl_cmd, stdin=subprocess.DEVNULL, stdout=open(out / "controller.stdout", "w"),
                                   stderr=open(out / "controller.stderr", "w"), env=env)
            signal_time = None
            if controller_signal is not None and _wait_line(robot_out, "first command received", 30.0):
                time.sleep(controller_signal[0])
                signal_time = time.monotonic()
                ctl.send_signal(controller_signal[1])
            rc = ctl.wait(timeout=timeout_s)
            time.sleep(0.3)  # the last damping commands reach the robot
        finally:
            if robot.poll() is None:
                robot.terminate()
            robot.wait(timeout=60)
    summary = {}
    for line in robot_out.read_text(errors="replace").splitlines():
        if line.startswith("{"):
            summary = json.loads(line)
    report = json.loads(ctl_log.read_text()) if ctl_log.is_file() else None
    return {"controller": report, "robot": summary, "robot_log": robot_log, "controller_rc": rc, "signal_time": signal_time,
            "controller_stderr": (out / "controller.stderr").read_text()[-4000:]}
