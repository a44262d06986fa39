"""Ablation: the full model trained without the fall-recovery curriculum (no fallen starts, no
assist force, no suppressed terminations). Flags as in train_full.py (--help)."""

import sys

from rgmt.errors import run_main
from rgmt.training import TrainConfig, run_recipe


def defaults() -> TrainConfig:
    cfg = TrainConfig()
    cfg.run.name = "ablate_no_fall_recovery"
    cfg.arch.history_encoder = "causal_transformer"
    cfg.arch.command_encoder = "cross_attention"
    cfg.env.fall_recovery.enabled = False
    return cfg


if __name__ == "__main__":
    sys.exit(run_main(lambda argv: run_recipe(defaults(), argv, __doc__)))  # a user's mistake: one line, status 2
