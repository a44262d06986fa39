"""What in another model of the G1 a policy does not tolerate: the model as given, then with one
of rgmt's settings at a time put back.

    python benchmarks/model_gap.py --onnx pretrained/g1_walk_lafan1/policy.onnx \\
        --model ../shared/peers/twist2/g1_sim2sim_29dof.xml --motions recipes/splits/lafan1_walk.json:validation \\
        --max-segments-per-clip 4

The policy's ONNX export runs on the model through ``rgmt.evaluation.peers.rgmt_onnx`` (its PD in
the model's actuators, at the model's physics step), under the evaluator's protocol. Each row
changes the other model in one way toward rgmt's: the solver and integrator (rgmt: Newton,
10 iterations, implicitfast), the joints' armature (rgmt: the reflected rotor inertia of
BeyondMimic's motor table, doubled on the linkage-driven ankles and waist), and the joints'
actuator force limits (dropped; the PD's own torque limits stay). A row that tracks again names
what the policy depends on.
"""

from __future__ import annotations

import argparse
import sys
import time

import torch


def _solver(model, ref):
    model.opt.solver, model.opt.iterations, model.opt.integrator = ref.opt.solver, ref.opt.iterations, ref.opt.integrator


def _armature(model, ref):
    model.dof_armature[6:] = ref.dof_armature[6:]


def _no_joint_force_limits(model, ref):
    model.jnt_actfrclimited[:] = 0


VARIANTS = {
    "as given": (),
    "rgmt's solver and integrator": (_solver,),
    "rgmt's armature": (_armature,),
    "no joint actuator force limits": (_no_joint_force_limits,),
    "rgmt's solver, integrator and armature": (_solver, _armature),
}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--onnx", required=True)
    p.add_argument("--model", required=True, help="the other model of the G1 (MJCF)")
    p.add_argument("--motions", nargs="+", required=True)
    p.add_argument("--max-segments-per-clip", type=int, default=None)
    p.add_argument("--seeds", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(1)

    from rgmt.envs.tracking_env import make_library
    from rgmt.evaluation import EvaluationConfig
    from rgmt.evaluation.peers import evaluate_peer
    from rgmt.evaluation.peers.rgmt_onnx import RgmtOnnxPeer
    from rgmt.robot import g1

    library = make_library(args.motions, "cpu")
    ref = g1.load_model()
    cfg = EvaluationConfig(seeds=tuple(range(args.seeds)), max_segments_per_clip=args.max_segments_per_clip)
    print(f"{args.onnx} on {args.model}; {library}")
    print(f"{'variant':<42} {'success':>8} {'survival':>9} {'E_MPJPE':>8} {'wall':>6}")
    for name, edits in VARIANTS.items():
        peer = RgmtOnnxPeer(args.onnx, args.model, library)
        for edit in edits:
            edit(peer.model, ref)
        t0 = time.perf_counter()
        agg = evaluate_peer(peer, library, cfg).aggregate
        print(f"{name:<42} {100 * agg['success']:7.1f}% {100 * agg['survival']:8.1f}% {agg['mpjpe_mm']:7.1f}mm {time.perf_counter() - t0:5.0f}s",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
