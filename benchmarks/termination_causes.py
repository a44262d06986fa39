"""What ends a policy's training episodes: which instability termination fires, and how often.

    python benchmarks/termination_causes.py --checkpoint RUN/checkpoints/iter_000200.pt \\
        --motions recipes/splits/lafan1_walk.json:train [--ankles-only]

Rolls the checkpoint's actor (sampled actions, as in training) in its own training env, start
noise included, without fall-recovery starts, and counts each termination by the conditions that
were true at that step: ``H`` anchor height, ``O`` anchor orientation, ``E[..]`` end-effector
height with the effectors named (``L``/``R`` ankles, ``l``/``r`` wrists). ``--ankles-only``
terminates on the ankles alone, to see how much longer episodes get without the wrist condition.
"""

from __future__ import annotations

import argparse
import collections
import statistics
import sys

import torch
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.envs.utils import step_mdp

EFFECTORS = "LRlr"  # rgmt.robot.g1.END_EFFECTOR_BODIES: left/right ankle, left/right wrist


def causes(base, rows: list[int]) -> list[str]:
    """For the envs ``rows``, the termination conditions that hold in their current state (e.g. ``"HE[l]"``)."""
    from rgmt.envs import terminations as term

    st, ref = base.sim.state, base._reference(base.clip, base.frame)
    rk, fk = base._robot_keypoints(st), base._ref_keypoints(ref)
    a, t = base._anchor_kp, base.config.termination
    h = term.anchor_height_error(rk["body_pos_w"][:, a], fk["body_pos_w"][:, a], t.anchor_height_threshold)
    o = term.anchor_orientation_error(rk["body_quat_w"][:, a], fk["body_quat_w"][:, a], t.orientation_threshold)
    ee = (fk["body_pos_w"][:, base._ee_kp, 2] - rk["body_pos_w"][:, base._ee_kp, 2]).abs() > t.end_effector_height_threshold
    out = []
    for i in rows:
        e = "".join(EFFECTORS[j] for j in range(ee.shape[1]) if ee[i, j])
        out.append(("H" if h[i] else "") + ("O" if o[i] else "") + (f"E[{e}]" if e else ""))
    return out


NOISE_FIELDS = ("pos_xy", "pos_z", "rot_roll_pitch", "rot_yaw", "lin_vel_xy", "lin_vel_z", "ang_vel_roll_pitch", "ang_vel_yaw", "joint_pos")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--motions", nargs="+", required=True)
    p.add_argument("--num-envs", type=int, default=128)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--ankles-only", action="store_true", help="terminate on the ankles' heights only (not the wrists')")
    p.add_argument("--start-noise", type=float, default=1.0,
                   help="scale of the run's start-state noise ranges (BeyondMimic's; 0: clean reference starts)")
    p.add_argument("--deterministic", action="store_true", help="the policy's mean actions instead of sampled ones")
    args = p.parse_args(argv)

    from rgmt.envs.tracking_env import make_library
    from rgmt.evaluation import load_checkpoint_policy
    from rgmt.training.environment import make_env

    torch.manual_seed(args.seed)  # the sampled actions
    library = make_library(args.motions, "cpu")
    pol = load_checkpoint_policy(args.checkpoint, library=library)
    cfg = pol.config
    cfg.env.fall_recovery.probability = 0.0
    reset = cfg.env.reset
    for name in NOISE_FIELDS:
        setattr(reset, name, getattr(reset, name) * args.start_noise)
    env = make_env(library, args.num_envs, cfg.env, cfg.transforms, device="cpu", seed=args.seed)
    base = env.base_env
    if args.ankles_only:
        base._ee_kp = base._ee_kp[:2]
    counts, lengths = collections.Counter(), []
    mode = InteractionType.DETERMINISTIC if args.deterministic else InteractionType.RANDOM
    with torch.no_grad(), set_interaction_type(mode):
        td = env.reset()
        for _ in range(args.steps):
            td = env.step(pol.actor(td))
            done = td["next", "terminated"].squeeze(-1)
            if done.any():
                rows = done.nonzero().squeeze(-1).tolist()
                for why in causes(base, rows):
                    counts[why or "other"] += 1
                lengths += td["next", "step_count"].squeeze(-1)[done].tolist()
            td = env.maybe_reset(step_mdp(td))
    env.close()
    total = sum(counts.values())
    print(f"{args.checkpoint}: {total} terminations, mean episode {statistics.mean(lengths) if lengths else float('nan'):.1f} steps"
          f"{' (ankles-only termination)' if args.ankles_only else ''}, start noise x{args.start_noise:g}, "
          f"{'mean' if args.deterministic else 'sampled'} actions")
    for k, v in counts.most_common():
        print(f"  {k:12s} {v:6d}  {100 * v / total:5.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
