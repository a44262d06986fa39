"""Fault injection against the simulated G1 over DDS: fault -> time until the robot receives damping.

    python recipes/fault_injection.py --onnx export/policy.onnx --reference ref.npz --out faults/

One run per fault (damping latches). The simulated robot injects ``stop`` (stops publishing
LowState), ``nan`` (NaN in a joint reading), ``tilt`` (70° about x), ``freeze`` (a joint's reading
stops changing) and ``button`` (the wireless controller's stop button) 0.6 s after the first command,
during a long start ramp with the robot in its (simulated) gantry, so nothing else can trip first; ``source_lost`` stops a
teleoperation sender; ``ctrl_c`` sends SIGINT to the controller. Time to damping: from the
injection to the first command with kp = 0 on every motor arriving at the robot. Writes
``faults.json`` and prints a Markdown table.
"""

import argparse
import json
import signal
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

from rgmt.deploy.reference import load_reference
from rgmt.deploy.sim2sim import run_over_dds
from rgmt.deploy.sim_robot import time_to_damping
from rgmt.deploy.teleop import replay
from rgmt.errors import require_file, run_main
from rgmt.paths import new_run_dir

ROBOT_FAULTS = ("stop", "nan", "tilt", "freeze:20", "button")
GANTRY = ["--gantry-s", "1000"]  # the simulated robot hangs in its gantry: no fall can pre-empt the fault


def first_damping_after(robot_log, t: float) -> float | None:
    arr = np.load(robot_log)["arrivals"]
    later = arr[(arr[:, 2] > 0) & (arr[:, 0] >= t), 0]
    return float(1000.0 * (later[0] - t)) if len(later) else None


def detected(report) -> str:
    ev = [e for e in (report or {}).get("safety_events", []) if e["mode_to"] == "damping"]
    return f"{ev[0]['reason']} ({ev[0]['detail']})" if ev else "none"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--onnx", required=True)
    p.add_argument("--reference", required=True, help="reference .npz (start pose; the teleop sender replays it)")
    p.add_argument("--out", default=str(new_run_dir("fault_injection")), help="output folder (default: a new runs/fault_injection-<date>-<time>/)")
    args = p.parse_args(argv)
    require_file(args.onnx, "ONNX policy")
    require_file(args.reference, "reference")
    out = Path(args.out)
    rows = []
    for fault in ROBOT_FAULTS:
        kind, _, arg = fault.partition(":")
        run = run_over_dds(args.onnx, args.reference, out / kind, seconds=1.5, ramp_s=10.0, robot_args=GANTRY,
                           faults=[f"{kind}@0.6" + (f":{arg}" if arg else "")])
        (t,) = time_to_damping(run["robot_log"])
        rows.append({"fault": kind, "detected_as": detected(run["controller"]), "time_to_damping_ms": t["time_to_damping_ms"]})
    run = run_over_dds(args.onnx, args.reference, out / "ctrl_c", seconds=20.0, ramp_s=10.0, robot_args=GANTRY,
                       controller_signal=(1.0, signal.SIGINT))
    rows.append({"fault": "ctrl_c (SIGINT)", "detected_as": run["controller"]["exit_reason"] if run["controller"] else "none",
                 "time_to_damping_ms": first_damping_after(run["robot_log"], run["signal_time"])})
    ref = load_reference(args.reference)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    stop, sent = threading.Event(), {}

    def send():
        time.sleep(1.0)
        sent.update(replay(ref.root_pos, ref.root_quat, ref.joint_pos, ref.fps, port=port, stop=stop))

    def cut():
        time.sleep(4.5)
        stop.set()

    threads = [threading.Thread(target=send), threading.Thread(target=cut)]
    for th in threads:
        th.start()
    run = run_over_dds(args.onnx, args.reference, out / "source_lost", seconds=6.0, ramp_s=10.0, robot_args=GANTRY,
                       controller_args=["--teleop-port", str(port)])
    for th in threads:
        th.join()
    rows.append({"fault": "source_lost (sender stops)", "detected_as": detected(run["controller"]),
                 "time_to_damping_ms": first_damping_after(run["robot_log"], sent["last_send_time"])})
    (out / "faults.json").write_text(json.dumps(rows, indent=2))
    print("| fault | detected as | time to damping (ms) |\n|---|---|---|")
    for r in rows:
        t = r["time_to_damping_ms"]
        print(f"| {r['fault']} | {r['detected_as']} | {'—' if t is None else f'{t:.1f}'} |")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
