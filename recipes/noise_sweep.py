"""Robustness sweep: tracking metrics under command noise from 0 to 1500 % of the paper's Table I.

    python recipes/noise_sweep.py --checkpoint runs/train_full-*/checkpoints/last.pt \\
        --checkpoint runs/ablate_selfattn-*/checkpoints/last.pt --zero-policy --out sweep/
    python recipes/noise_sweep.py --checkpoint CKPT --motions ../shared/motions --clips walk1_subject1 \\
        --levels 0 2 5 10 15 --out sweep_walk/

Peers (--peer twist2 --peer-dir PATH) get the same Table I noise on the reference command before
it becomes their own reference observation (which terms map: rgmt.evaluation.peers.twist2).
By default the noise corrupts the policy's command window only (the PD anchor q_ref stays the
clean reference, as in training); --noisy-pd-anchor also moves the anchor to the noisy current
frame, which is what a robot fed by a noisy source experiences. Writes DIR/noise_sweep.csv (one row per policy and level, mean ± std over seeds) and
DIR/noise_sweep.png (success, E_MPJPE, E_vel, E_acc against the level, one line per policy).
"""

import argparse
import sys
from pathlib import Path

from rgmt.envs.tracking_env import make_library
from rgmt.errors import require_file, run_main
from rgmt.evaluation import EvaluationConfig
from rgmt.evaluation.peers import PeerError, add_peer_arguments, peers_from_args
from rgmt.evaluation.policies import resolve_policies
from rgmt.evaluation.sweep import PAPER_LEVELS, noise_sweep, plot_sweep, write_sweep_csv
from rgmt.paths import new_run_dir


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", action="append", default=[], metavar="PATH", help="training checkpoint (repeatable)")
    p.add_argument("--onnx", action="append", default=[], metavar="PATH", help="exported policy (repeatable)")
    p.add_argument("--zero-policy", action="store_true")
    add_peer_arguments(p)
    p.add_argument("--motions", nargs="+", default=None, help="motion files/folders (default: bundled clips)")
    p.add_argument("--clips", nargs="+", default=(), help="evaluate only these clips (names)")
    p.add_argument("--levels", nargs="+", type=float, default=list(PAPER_LEVELS), help="noise levels (1.0 = 100 %% of Table I)")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--segment-s", type=float, default=10.0)
    p.add_argument("--max-segments-per-clip", type=int, default=None)
    p.add_argument("--obs-noise", type=float, default=None, help="observation noise level (default: training's)")
    p.add_argument("--noisy-pd-anchor", action="store_true",
                   help="the noisy reference also sets the PD anchor q_ref (default: only the policy's window is noisy)")
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", default=str(new_run_dir("noise_sweep")), help="output folder (default: a new runs/noise_sweep-<date>-<time>/)")
    args = p.parse_args(argv)
    try:
        peers = peers_from_args(args)
    except (PeerError, ValueError) as err:
        p.error(str(err))
    for path in args.checkpoint:  # a typo ends it here, not after the motions are loaded
        require_file(path, "checkpoint")
    for path in args.onnx:
        require_file(path, "ONNX policy")

    library = make_library(args.motions, args.device)
    policies = []
    if args.checkpoint or args.onnx or args.zero_policy or not peers:
        policies = resolve_policies(args.checkpoint, args.onnx, args.zero_policy, device=args.device, library=library)
    policies += peers
    cfg = EvaluationConfig(segment_s=args.segment_s, seeds=tuple(range(max(1, args.seeds))), observation_noise_level=args.obs_noise,
                           max_segments_per_clip=args.max_segments_per_clip, clips=tuple(args.clips),
                           noisy_pd_anchor=args.noisy_pd_anchor)
    print(f"{'policy':<24} {'noise':>7} {'success':>8} {'MPJPE':>14} {'E_vel':>7} {'E_acc':>7}")

    def show(r):
        print(f"{r['policy'][:24]:<24} {r['percent']:>6.0f}% {100 * r['success']:>7.1f}% "
              f"{r['mpjpe_mm']:>7.1f} ± {r['mpjpe_mm_std']:<4.1f} {r['vel_mm_per_frame']:>7.2f} {r['acc_mm_per_frame2']:>7.2f}", flush=True)

    rows = noise_sweep(policies, library, args.levels, cfg, device=args.device, progress=show)
    out = Path(args.out)
    csv_path = write_sweep_csv(rows, out / "noise_sweep.csv")
    clips = ", ".join(args.clips) if args.clips else f"{library.num_clips} clips"
    anchor = "noisy window and PD anchor" if args.noisy_pd_anchor else "noisy window, clean PD anchor"
    png = plot_sweep(rows, out / "noise_sweep.png", title=f"command noise sweep ({clips}, {len(cfg.seeds)} seeds; {anchor})")
    print(f"wrote {csv_path}, {png}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
