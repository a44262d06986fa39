"""Export a trained tracker for deployment: ONNX (+ metadata) and TorchScript, with a parity check.

    python recipes/export_onnx.py --checkpoint runs/train_full-*/checkpoints/last.pt --out export/
    python -m rgmt.deploy.mujoco_runner --onnx export/policy.onnx --reference export/references/squat.npz

Writes ``policy.onnx`` (its metadata — joint order, kp/kd, effort limits, default pose, action
scale and clip, history length, window half-length, control dt, observation layout — is inside
the file and in ``policy.json``), ``policy.ts``, the MuJoCo model files, and with
``--references`` one reference ``.npz`` per clip for the plain-MuJoCo runner. The export fails if
onnxruntime and torch disagree by more than ``--tolerance`` on random inputs or on observations
from a short rollout of the policy in the env.
"""

import argparse
import json
import sys
from pathlib import Path

import torch
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.envs.utils import step_mdp

from rgmt.envs.tracking_env import make_library
from rgmt.errors import require_file, run_main
from rgmt.evaluation import load_checkpoint_policy
from rgmt.modules.export import DeterministicActor, export_policy_bundle
from rgmt.training.environment import make_env


def rollout_inputs(actor, env, steps: int = 20) -> tuple[torch.Tensor, ...]:
    """The actor's inputs on a few real env steps (what the parity check should cover)."""
    names = DeterministicActor(actor).input_names
    seen = {n: [] for n in names}
    with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        td = env.reset()
        for _ in range(steps):
            for n in names:
                seen[n].append(td[n])
            td = step_mdp(env.step(actor(td)))
    return tuple(torch.cat(seen[n]) for n in names)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, help="training checkpoint (.pt)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--opset", type=int, default=17)
    p.add_argument("--dynamo", action="store_true", help="use the torch.export-based ONNX exporter")
    p.add_argument("--no-torchscript", action="store_true")
    p.add_argument("--tolerance", type=float, default=1e-4, help="largest allowed |onnx - torch| action difference")
    p.add_argument("--references", action="store_true", help="also write references/<clip>.npz for the runner")
    p.add_argument("--motions", nargs="+", default=None, help="clips for --references and the parity rollout (default: bundled)")
    args = p.parse_args(argv)
    require_file(args.checkpoint, "checkpoint")  # a typo ends it here, not after the motions are loaded

    library = make_library(args.motions, "cpu")
    policy = load_checkpoint_policy(args.checkpoint, library=library)
    cfg = policy.config
    env = make_env(library, 8, cfg.env, cfg.transforms, device="cpu", seed=0)
    try:
        inputs = rollout_inputs(policy.actor, env)
        training = {"checkpoint": str(args.checkpoint), "iteration": policy.iteration, "run": cfg.run.name,
                    "history_encoder": cfg.arch.history_encoder, "command_encoder": cfg.arch.command_encoder}
        report = export_policy_bundle(policy.actor, env, args.out, training, opset=args.opset, dynamo=args.dynamo,
                                      torchscript=not args.no_torchscript, real_inputs=inputs, tolerance=args.tolerance)
    finally:
        env.close()
    if args.references:
        refs = Path(args.out) / "references"
        report["references"] = [str(library.export_reference(c, refs / f"{name}.npz")) for c, name in enumerate(library.clip_names)]
    print(f"wrote {args.out}: policy.onnx, policy.json{', policy.ts' if not args.no_torchscript else ''}, scene_g1.xml, g1.xml")
    print(f"parity |onnx - torch|: random inputs {report['parity_random']:.2e}, "
          f"{len(inputs[0])} rollout observations {report['parity_real']:.2e} (tolerance {args.tolerance:g})")
    Path(args.out, "export_report.json").write_text(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
