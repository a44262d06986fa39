"""Foot yaw creep: how far a standing G1 turns on its feet under a yaw torque it should resist.

    python benchmarks/contact_creep.py [--torques 2 5 8] [--seconds 1.0]

The G1 holds its default pose with stiffened PD gains (``g1.passive_stand_model``: the nominal
gains cannot hold it without a policy), settles for 1 s, then a constant yaw torque is applied to
the pelvis for ``--seconds``. Below the feet's friction limit (about 14 N m for friction 0.6 on
both feet) a rigid contact would hold the feet still; MuJoCo's soft contacts let them creep at a
rate that grows with the torque. Printed: the feet's mean yaw drift (degrees) for rgmt's scene
(pyramidal cones, 5 ms step) and for two variants, with the ratio to rgmt's.

Why it matters: a policy trained where the stance foot creeps can rely on it (or be defeated by
it) when turning; ``turn_in_place`` is where rgmt's policies fail (docs/results/turn.md).
Measured on this 2-core machine: 2 / 5 / 8 N m creep 3.0 / 10.2 / 20.0 deg/s with
rgmt's scene, 0.4 / 0.9 / 1.5 deg/s with elliptic cones, 0.4 / 1.0 / 1.8 deg/s at a 2.5 ms step.
Training ``turn_in_place`` alone with either variant did not make the policy turn (docs/results/turn.md).
"""

from __future__ import annotations

import argparse
import math

import mujoco
import numpy as np

from rgmt.robot import g1


def _yaw(q: np.ndarray) -> float:
    w, x, y, z = q
    return math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def foot_yaw_drift(model: mujoco.MjModel, torque: float, seconds: float, settle_s: float = 1.0) -> tuple[float, float]:
    """Mean yaw drift of the two feet (deg) and the final pelvis height (m) after ``seconds`` of ``torque``."""
    d = mujoco.MjData(model)
    d.qpos[:3] = (0.0, 0.0, 0.8)
    d.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
    d.qpos[7:] = g1.DEFAULT_JOINT_POS
    d.ctrl[:] = g1.DEFAULT_JOINT_POS
    feet = g1.body_ids(model, g1.FOOT_BODIES)
    pelvis = int(g1.body_ids(model, (g1.ROOT_BODY,))[0])
    n_settle, n_push = round(settle_s / model.opt.timestep), round(seconds / model.opt.timestep)
    for _ in range(n_settle):
        mujoco.mj_step(model, d)
    before = [_yaw(d.xquat[f]) for f in feet]
    d.xfrc_applied[pelvis, 5] = torque
    for _ in range(n_push):
        mujoco.mj_step(model, d)
    mujoco.mj_kinematics(model, d)
    drift = np.mean([(_yaw(d.xquat[f]) - b + 180.0) % 360.0 - 180.0 for f, b in zip(feet, before)])
    return float(drift), float(d.qpos[2])


def _variants() -> dict[str, mujoco.MjModel]:
    rgmt = g1.passive_stand_model()
    rgmt.opt.timestep = g1.PHYSICS_DT  # the stand model's own 2 ms step hides the creep
    elliptic = g1.passive_stand_model()
    elliptic.opt.timestep = g1.PHYSICS_DT
    elliptic.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    fine = g1.passive_stand_model()
    fine.opt.timestep = g1.PHYSICS_DT / 2
    return {"rgmt (pyramidal, 5 ms)": rgmt, "elliptic cones, 5 ms": elliptic, "pyramidal, 2.5 ms": fine}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--torques", type=float, nargs="+", default=[2.0, 5.0, 8.0], help="yaw torques on the pelvis (N m)")
    p.add_argument("--seconds", type=float, default=1.0, help="how long each torque is applied")
    args = p.parse_args()
    results = {name: [foot_yaw_drift(m, t, args.seconds) for t in args.torques] for name, m in _variants().items()}
    base = results["rgmt (pyramidal, 5 ms)"]
    print(f"feet yaw drift (deg) after {args.seconds:g} s of a yaw torque on the pelvis; ratio to rgmt's scene")
    print(f"{'variant':26s}" + "".join(f"{t:>8.1f} N m       " for t in args.torques))
    for name, rows in results.items():
        cells = "".join(f"{drift:8.2f} ({drift / b[0]:5.2f}x)  " if abs(b[0]) > 1e-9 else f"{drift:8.2f}          "
                        for (drift, _), b in zip(rows, base))
        fallen = [t for t, (_, z) in zip(args.torques, rows) if z < 0.6]
        print(f"{name:26s}{cells}" + (f"  fell at {fallen} N m" if fallen else ""))


if __name__ == "__main__":
    main()
