"""Evaluate trackers in MuJoCo: success, E_MPJPE, E_MPKPE, E_vel, E_acc per clip, subset and overall.

    python recipes/evaluate.py --checkpoint runs/train_full-*/checkpoints/last.pt --zero-policy \\
        --motions ../shared/motions --manifest recipes/manifests/shared_motions.json --out eval/
    python recipes/evaluate.py --onnx export/policy.onnx --out eval_onnx/      # bundled clips
    python recipes/evaluate.py --zero-policy --seeds 1 --out eval_zero/
    python recipes/evaluate.py --peer twist2 --peer-dir ../shared/peers/twist2 --zero-policy \
        --motions ../shared/motions --manifest recipes/manifests/shared_motions.json --out eval_peers/

Policies can be combined (each becomes one row of the Table (a) layout). A peer (--peer, a
released tracker: rgmt.evaluation.peers) runs in its own simulation setup under the same protocol
and metrics; its files come from --peer-dir (default $RGMT_PEERS_DIR/NAME or ../shared/peers/NAME),
and every field of its config is a flag (e.g. --twist2.physics_dt 0.005; --help lists them).
Every clip is tracked from its first to its last frame, long clips in segments of --segment-s seconds (protocol and
metric definitions: rgmt.evaluation.rollout / rgmt.evaluation.metrics). Writes DIR/metrics.json
(per episode, clip, subset and overall, per policy), DIR/metrics.csv and DIR/table.txt, and with
--video-worst K a video of the K worst segments of each policy in DIR/videos/.
"""

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from rgmt.envs.sim import SIM_BACKENDS
from rgmt.envs.tracking_env import make_library
from rgmt.errors import require_file, run_main
from rgmt.evaluation import EvaluationConfig, assign_subsets, evaluate
from rgmt.evaluation.falls import segment_kinds, success_by_kind
from rgmt.evaluation.peers import PeerError, add_peer_arguments, evaluate_peer, peers_from_args
from rgmt.evaluation.policies import resolve_policies
from rgmt.evaluation.report import paired_table, table_a, write_metrics
from rgmt.evaluation.videos import record_worst
from rgmt.paths import new_run_dir


def by_kind(result, library) -> str:
    """Success on the upright, crouching and floating-start segments apart (``segment_kinds``), in
    all and per subset, recorded in the result's meta: where a walking tracker fails is mostly
    which kind of segment it is."""
    kinds = segment_kinds(result.episodes, library)
    groups = {"all": list(range(len(kinds)))}
    for i, e in enumerate(result.episodes):
        if e.get("subset") and e["subset"] != "all":
            groups.setdefault(e["subset"], []).append(i)
    table = {g: success_by_kind([result.episodes[i] for i in rows], [kinds[i] for i in rows]) for g, rows in groups.items()}
    result.meta["segment_kinds"] = {g: {k: {"segments": n, "success": s} for k, (n, s) in t.items()} for g, t in table.items()}
    return "".join(f"\nby segment kind ({g}): " + ", ".join(f"{k} {100 * s:.1f} % of {n}" for k, (n, s) in t.items())
                   for g, t in table.items())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", action="append", default=[], metavar="PATH", help="training checkpoint (repeatable)")
    p.add_argument("--onnx", action="append", default=[], metavar="PATH", help="exported policy (repeatable)")
    p.add_argument("--zero-policy", action="store_true", help="also evaluate a = 0 (PD tracking of the reference)")
    add_peer_arguments(p)
    p.add_argument("--motions", nargs="+", default=None, metavar="PATH", help="motion files/folders or a library .pt (default: bundled clips)")
    p.add_argument("--manifest", default=None, help='subsets as JSON {"subset": ["file/clip name or glob", ...]}; default: by folder')
    p.add_argument("--out", default=str(new_run_dir("evaluate")), help="output folder (default: a new runs/evaluate-<date>-<time>/)")
    p.add_argument("--seeds", type=int, default=3, help="rollouts per segment (noise seeds FIRST..FIRST+n-1)")
    p.add_argument("--first-seed", type=int, default=0, metavar="FIRST",
                   help="the first noise seed: fresh seeds score a checkpoint that was chosen on seeds 0..n-1")
    p.add_argument("--segment-s", type=float, default=10.0, help="long clips are split into segments of at most this length")
    p.add_argument("--max-segments-per-clip", type=int, default=None, help="evaluate only the first N segments of each clip")
    p.add_argument("--obs-noise", type=float, default=None, help="observation noise level (default: the policy's training level)")
    p.add_argument("--cmd-noise", type=float, default=None, help="command noise level, Table I scale (default: the training config's)")
    p.add_argument("--noisy-pd-anchor", action="store_true",
                   help="command noise also moves the PD anchor q_ref, as on a robot fed by a noisy source (rgmt policies)")
    p.add_argument("--max-envs", type=int, default=256, help="segments rolled out at once")
    p.add_argument("--device", default="cpu")
    p.add_argument("--sim", default=None, choices=sorted(SIM_BACKENDS),
                   help="simulator backend for rgmt policies (default: each checkpoint's own, e.g. evaluate a warp-trained policy with mujoco)")
    p.add_argument("--video-worst", type=int, default=0, metavar="K", help="render the K worst segments of each policy")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    args = p.parse_args(argv)
    try:
        peers = peers_from_args(args)
    except (PeerError, ValueError) as err:
        p.error(str(err))
    for path in args.checkpoint:  # a typo ends it here, not after the motions are loaded
        require_file(path, "checkpoint")
    for path in args.onnx:
        require_file(path, "ONNX policy")
    if args.manifest:
        require_file(args.manifest, "manifest")

    library = make_library(args.motions, args.device)
    subsets, warnings = None, []
    if args.manifest or args.motions:
        subsets, warnings = assign_subsets(library.clips, args.manifest, args.motions or ())
    for w in warnings:
        print(f"warning: manifest entry matches no clip: {w}", file=sys.stderr)
    policies = []
    if args.checkpoint or args.onnx or args.zero_policy or not peers:
        policies = resolve_policies(args.checkpoint, args.onnx, args.zero_policy, device=args.device, library=library)
    if args.sim:
        policies = [dataclasses.replace(pol, env_config=dataclasses.replace(pol.env_config, sim=args.sim)) for pol in policies]
    cfg = EvaluationConfig(segment_s=args.segment_s, seeds=tuple(range(args.first_seed, args.first_seed + max(1, args.seeds))), observation_noise_level=args.obs_noise,
                           command_noise_level=args.cmd_noise, max_envs=args.max_envs,
                           max_segments_per_clip=args.max_segments_per_clip, noisy_pd_anchor=args.noisy_pd_anchor,
                           progress=not args.quiet)
    out = Path(args.out)
    results, texts = {}, []
    for pol in policies:
        t0 = time.perf_counter()
        r = evaluate(pol.policy, library, pol.env_config, pol.transforms_config, cfg, device=args.device, subsets=subsets)
        r.meta["policy"], r.meta["wall_s"] = pol.name, round(time.perf_counter() - t0, 1)
        results[pol.name] = r
        texts.append(r.table(f"{pol.name}  ({r.meta['segments']} segments x {len(cfg.seeds)} seeds, {r.meta['wall_s']} s)")
                     + by_kind(r, library))
        print(texts[-1] + "\n", flush=True)
        if args.video_worst:
            for path in record_worst(pol.policy, library, pol.env_config, pol.transforms_config, r, out / "videos" / pol.name.replace("/", "_"),
                                     k=args.video_worst, device=args.device):
                print(f"video: {path}")
    for peer in peers:
        t0 = time.perf_counter()
        r = evaluate_peer(peer.peer, library, cfg, subsets=subsets)
        name = peer.name if peer.name not in results else f"peer:{peer.name}"
        r.meta["policy"], r.meta["wall_s"] = name, round(time.perf_counter() - t0, 1)
        results[name] = r
        texts.append(r.table(f"{name}  (peer, own simulation; {r.meta['segments']} segments x {len(cfg.seeds)} seeds, {r.meta['wall_s']} s)")
                     + by_kind(r, library))
        print(texts[-1] + "\n", flush=True)
        if args.video_worst:
            print(f"note: no videos for peer {peer.name} (videos are rendered by rgmt's env)", file=sys.stderr)
    summary = "Table (a) layout: success and E_MPJPE (mm, mean ± std over seeds) per subset\n" + table_a(results)
    paired = paired_table(results)
    if paired:
        summary += "\n\n" + paired
    print(summary)
    info = {"motions": args.motions or ["bundled"], "manifest": args.manifest, "evaluation": vars(cfg) | {"seeds": list(cfg.seeds)}}
    js, cs = write_metrics(out, results, info)
    (out / "table.txt").write_text("\n\n".join(texts + [summary]) + "\n")
    print(f"\nwrote {js}, {cs}, {out / 'table.txt'}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
