"""Attention heatmap of a trained actor: where in the reference window g_{t-L..t+L} the command
encoder looks, every control step of one clip, with clean and with noisy commands side by side.

    python recipes/attention_heatmap.py --checkpoint runs/x/checkpoints/last.pt --clip squat --out viz/
    python recipes/attention_heatmap.py --checkpoint last.pt --steps 300 --noise-level 10 --per-head --out viz/

Writes DIR/attention.png and DIR/attention.npz (the weights [T, heads, 2L+1] of both rollouts;
see rgmt.viz.attention.save_records). Without --checkpoint an untrained actor of the default
(paper-size) architecture is used, which only shows the plumbing. Motions: the bundled clips, or
--motions PATH... (files, folders or a saved library .pt).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import torch

from rgmt.envs.tracking_env import make_library
from rgmt.errors import require_file, run_main
from rgmt.evaluation.policies import build_actor, load_checkpoint_policy
from rgmt.paths import new_run_dir
from rgmt.training.config import TrainConfig
from rgmt.viz.attention import (
    attention_noise_comparison,
    make_attention_env,
    plot_attention,
    save_records,
)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=None, help="trainer checkpoint (.pt); default: an untrained paper-size actor")
    p.add_argument("--motions", nargs="+", default=None, metavar="PATH", help="motion files/folders or a library .pt (default: bundled clips)")
    p.add_argument("--clip", default="0", help="clip name or index (default: 0, the first clip)")
    p.add_argument("--frame", type=int, default=0, help="start frame (default: 0)")
    p.add_argument("--steps", type=int, default=200, help="control steps (default: 200, 4 s at 50 Hz)")
    p.add_argument("--noise-level", type=float, default=5.0, help="command noise level of the noisy rollout (default: 5.0 = 500%%)")
    p.add_argument("--per-head", action="store_true", help="also one heatmap row per attention head")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=str(new_run_dir("attention_heatmap")), help="output folder (default: a new runs/attention_heatmap-<date>-<time>/)")
    args = p.parse_args(argv)
    if args.checkpoint:
        require_file(args.checkpoint, "checkpoint")  # a typo ends it here, not after the motions are loaded

    torch.manual_seed(args.seed)
    library = make_library(args.motions, "cpu")
    if args.checkpoint:
        loaded = load_checkpoint_policy(args.checkpoint, library=library)
        cfg, actor = loaded.config, loaded.actor
        env = make_attention_env(library, cfg.env, cfg.transforms, seed=args.seed)
    else:
        warnings.warn("no --checkpoint: plotting an UNTRAINED actor (default architecture)", stacklevel=1)
        cfg = TrainConfig()
        env = make_attention_env(library, cfg.env, cfg.transforms, seed=args.seed)
        actor = build_actor(cfg, env).eval()

    try:
        clean, noisy = attention_noise_comparison(
            actor, env, clip=args.clip, steps=args.steps, noise_level=args.noise_level, frame=args.frame, seed=args.seed,
        )
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out = Path(args.out)
    source = Path(args.checkpoint).name if args.checkpoint else "untrained actor"
    title = f"command-encoder attention ({cfg.arch.history_encoder} + {cfg.arch.command_encoder}, {source})"
    png = plot_attention([clean, noisy], out / "attention.png", per_head=args.per_head, title=title)
    npz = save_records([clean, noisy], out / "attention.npz", names=["clean", "noisy"])
    env.close()
    for rec in (clean, noisy):
        prof = rec.profile()
        top = rec.offsets[prof.argsort()[::-1][:3]]
        print(f"{rec.clip} noise {rec.noise_level:g}: {rec.steps} steps, fell={bool(rec.fell.any())}, "
              f"mean offset {rec.expected_offset().mean():+.2f} frames, top offsets {top.tolist()}, "
              f"weight at offset 0: {prof[rec.half_window]:.3f}")
    print(f"wrote {png} and {npz}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug shows the traceback
