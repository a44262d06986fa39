"""Sim-to-sim over the robot's protocol: an exported policy drives the simulated G1 through the Unitree SDK (DDS).

    python recipes/sim2sim.py --onnx export/policy.onnx --motions 'walk.csv[0:500]' --out sim2sim/

Starts the simulated G1 (``rgmt.deploy.sim_robot``) and the controller (``rgmt.deploy.controller``)
as two processes on ``--interface`` (``lo``), ramps to the reference's first pose, tracks it, and
compares with the in-process plain-MuJoCo runner on the same reference. Writes
``DIR/report.json``::

    success, mpjpe_mm            over DDS (simulated robot's ground truth)
    latency_ms {p50, p99}        state publication -> command computed from it arriving at the robot
    latency_parts_ms             the same split: publish -> read, read -> command sent, sent -> arrival
    commands_received            distinct commands the robot received
    safety_events                the supervisor's transitions
    in_process {success, mpjpe_mm}
    checks                       |ΔE_MPJPE| <= max(5 mm, 10 %), same success, p99 <= 5 ms

and beside it the reference (``reference.npz``), the controller's log and the robot's log.
Latencies depend on the machine's load: note what else ran (``load_average`` in the report).
By default the robot and the controller are pinned to different CPUs (``--robot-cpus``,
``--controller-cpus``), as a robot and its control computer are two machines; sharing the cores
doubled the p99 here (docs/guides/robot.md). ``--realtime 10`` runs both under SCHED_FIFO (root).
``--hang`` keeps the robot in its gantry throughout, to time every step of a policy that falls.

``--robot-model FILE`` runs the simulated robot on another MuJoCo model of the G1 (e.g. TWIST2's
``g1_sim2sim_29dof.xml``: torque motors at 1 ms physics, so the motor drivers' PD law runs at
physics rate); the in-process runner stays on the policy's own model, so the two are then a
model-to-model comparison and the report says which model drove the robot (``details.robot``).
A model whose joints or bodies do not match the policy's is refused before anything starts.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from rgmt.deploy.mujoco_runner import OnnxTracker, default_model_path, run_clip
from rgmt.deploy.reference import load_reference
from rgmt.deploy.sim2sim import resolve_cpus, run_over_dds
from rgmt.deploy.sim_robot import analyze
from rgmt.errors import require_file, run_main
from rgmt.paths import new_run_dir


def export_reference(motions: list[str], path: Path) -> Path:
    from rgmt.envs.tracking_env import make_library

    library = make_library(motions, "cpu")
    if len(library.clip_names) != 1:
        raise SystemExit(f"--motions must name one clip, got {len(library.clip_names)}: {library.clip_names}")
    return library.export_reference(0, path)


def check_robot_model(path: str, body_names) -> None:
    """The robot model drives the policy's 29 joints in its order and has the bodies it is scored on."""
    import mujoco

    from rgmt.deploy.mujoco_runner import _actuator_order
    from rgmt.deploy.unitree import G1_MOTOR_JOINTS
    from rgmt.errors import IncompatiblePolicyError

    try:
        model = mujoco.MjModel.from_xml_path(path)
    except ValueError as err:
        raise IncompatiblePolicyError(f"MuJoCo cannot load the robot model ({str(err).splitlines()[0]})", path,
                                      "give a MuJoCo XML of the 29-DoF G1") from None
    try:
        _actuator_order(model, list(G1_MOTOR_JOINTS))
    except ValueError as err:
        raise IncompatiblePolicyError(f"the robot model does not fit the policy: {err}", path,
                                      "give a model of the 29-DoF G1 with one actuator per joint, joints in the G1's order") from None
    bodies = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(model.nbody)}
    missing = [b for b in body_names if b not in bodies]
    if missing:
        raise IncompatiblePolicyError(f"the robot model lacks the bodies the tracking is scored on: {', '.join(missing[:4])}",
                                      path, "give a model with the G1's link names (Unitree's)")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--onnx", required=True)
    p.add_argument("--motions", required=True, nargs="+", help="one motion file, optionally FILE[START:END], or a reference .npz")
    p.add_argument("--interface", default="lo")
    p.add_argument("--seconds", type=float, default=None, help="tracking seconds (default: the whole clip)")
    p.add_argument("--ramp", type=float, default=1.0, help="start ramp (s)")
    p.add_argument("--physical-start", action="store_true",
                   help="release the robot at the first command, at rest (default: gantry through the ramp, released with the "
                        "reference's first-frame velocities like the in-process runner's start)")
    p.add_argument("--realtime", type=int, default=0, metavar="PRIORITY",
                   help="run both processes under SCHED_FIFO at this priority (needs root / CAP_SYS_NICE); 0: normal scheduling")
    p.add_argument("--controller-cpus", default="auto",
                   help="pin the controller to these CPUs (e.g. 1); auto: the last CPU where there are two or more; none: any")
    p.add_argument("--robot-cpus", default="auto",
                   help="pin the simulated robot to these CPUs (e.g. 0); auto: the first CPU where there are two or more; none: any")
    p.add_argument("--hang", action="store_true",
                   help="keep the robot in its gantry for the whole run: latency over every step, whatever the policy's "
                        "tracking (E_MPJPE and success are then not compared)")
    p.add_argument("--robot-poll", type=float, default=0.0001,
                   help="s between the simulated robot's reads of the incoming command: how exactly arrivals are timed")
    p.add_argument("--controller-arg", action="append", default=[], metavar="ARG",
                   help="pass ARG on to the controller (python -m rgmt.deploy.controller --help), e.g. --controller-arg=--no-warm-up")
    p.add_argument("--robot-model", default=None, metavar="XML",
                   help="the simulated robot's MuJoCo model (default: the policy's own, as exported)")
    p.add_argument("--out", default=str(new_run_dir("sim2sim")), help="output folder (default: a new runs/sim2sim-<date>-<time>/)")
    args = p.parse_args(argv)
    require_file(args.onnx, "ONNX policy")
    if args.robot_model:
        require_file(args.robot_model, "robot model")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if len(args.motions) == 1 and args.motions[0].endswith(".npz"):
        ref_path = Path(args.motions[0])
    else:
        ref_path = export_reference(args.motions, out / "reference.npz")
    ref = load_reference(ref_path)
    tracker = OnnxTracker(args.onnx)
    meta = tracker.meta
    steps = ref.num_frames - 1 if args.seconds is None else min(ref.num_frames - 1, int(round(args.seconds / meta.control_dt)))

    import mujoco

    xml = Path(args.onnx).with_name(meta.model_file)
    model = mujoco.MjModel.from_xml_path(str(xml if xml.is_file() else default_model_path()))
    robot_model = None
    if args.robot_model:
        robot_model = str(Path(args.robot_model).resolve())
        check_robot_model(robot_model, ref.body_names)
    inproc = run_clip(tracker, ref, model, steps=steps)
    print(f"in-process: success {inproc.success}, E_MPJPE {inproc.mpjpe_mm:.1f} mm ({steps} steps)", flush=True)

    # The simulated robot hangs in its gantry at the reference's first pose through the ramp and is
    # released, with that frame's velocities, just before the first policy step: the in-process
    # runner's reference-state start, so the comparison isolates the deployment path.
    robot_args = [] if args.physical_start else ["--gantry-s", str(max(args.ramp - 0.005, 0.0)), "--release-velocity"]
    if args.hang:
        robot_args = ["--gantry-s", str(args.ramp + steps * meta.control_dt + 60.0)]
    robot_cpus, controller_cpus = resolve_cpus(args.robot_cpus, args.controller_cpus)
    rt = ["--realtime", str(args.realtime)]
    robot_args += rt + ["--poll", str(args.robot_poll)] + (["--cpus", robot_cpus] if robot_cpus else [])
    if robot_model:
        robot_args += ["--model", robot_model]
    controller_args = rt + (["--cpus", controller_cpus] if controller_cpus else []) + list(args.controller_arg)
    run = run_over_dds(args.onnx, ref_path, out, interface=args.interface, seconds=args.ramp + steps * meta.control_dt + 0.3,
                       ramp_s=args.ramp, robot_args=robot_args, controller_args=controller_args)
    if run["controller"] is None:
        print(run["controller_stderr"], file=sys.stderr)
        raise SystemExit(f"the controller wrote no report (rc {run['controller_rc']})")
    dds = analyze(run["controller"], run["robot_log"], ref, meta, max_steps=steps)
    tol = max(5.0, 0.1 * inproc.mpjpe_mm)
    lat = dds["latency_ms"]
    report = {
        "success": bool(dds["success"]), "mpjpe_mm": dds["mpjpe_mm"],
        "latency_ms": {"p50": lat["p50"], "p99": lat["p99"], "max": lat["max"], "samples": lat["n"]},
        "latency_parts_ms": dds["latency_parts_ms"],
        "commands_received": run["robot"].get("commands_received"),
        "safety_events": run["controller"]["safety_events"],
        "in_process": {"success": inproc.success, "mpjpe_mm": inproc.mpjpe_mm, "fell_at_step": inproc.fell_at_step},
        # on another robot model the in-process run is a different robot: the comparisons are not checks then
        "checks": {"mpjpe_within_tolerance": None if args.hang or robot_model else bool(abs(dds["mpjpe_mm"] - inproc.mpjpe_mm) <= tol),
                   "mpjpe_tolerance_mm": tol,
                   "same_success": None if args.hang or robot_model else bool(dds["success"] == inproc.success),
                   "latency_p99_le_5ms": bool(lat["p99"] is not None and lat["p99"] <= 5.0)},
        "details": {"clip": ref.name, "steps": steps, "tracked_steps": dds["tracked_steps"], "fell_at_step": dds["fell_at_step"],
                    "mpkpe_mm": dds["mpkpe_mm"], "in_process_mpkpe_mm": inproc.mpkpe_mm, "ramp_s": args.ramp,
                    "start": "hung in the gantry for the whole run" if args.hang else
                             "at rest, released at the first command" if args.physical_start else
                             "gantry through the ramp, released with the reference's first-frame velocities",
                    "robot_model": robot_model or "rgmt's G1 (rgmt/robot/assets/scene_g1.xml)",
                    "interface": args.interface, "robot": run["robot"], "controller_exit": run["controller"]["exit_reason"],
                    "scheduling": run["controller"].get("scheduling"), "robot_cpus": robot_cpus,
                    "controller_cpus": controller_cpus, "robot_poll_s": args.robot_poll,
                    "load_average": os.getloadavg(), "cpus": os.cpu_count(), "onnx": str(args.onnx)},
    }
    (out / "report.json").write_text(json.dumps(report, indent=2))
    print(json.dumps({k: report[k] for k in ("success", "mpjpe_mm", "latency_ms", "commands_received", "in_process", "checks")}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
