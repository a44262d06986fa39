"""Ablation: self-attention command encoder (pooled over the window, not conditioned on h_t)
instead of the dynamics-conditioned cross-attention. Flags as in train_full.py (--help)."""

import sys

from rgmt.errors import run_main
from rgmt.training import TrainConfig, run_recipe


def defaults() -> TrainConfig:
    cfg = TrainConfig()
    cfg.run.name = "ablate_selfattn"
    cfg.arch.history_encoder = "causal_transformer"
    cfg.arch.command_encoder = "self_attention"
    cfg.env.fall_recovery.enabled = True
    return cfg


if __name__ == "__main__":
    sys.exit(run_main(lambda argv: run_recipe(defaults(), argv, __doc__)))  # a user's mistake: one line, status 2
