"""Ablation: 1-D temporal CNN history encoder instead of the causal transformer.
Flags as in train_full.py (--help)."""

import sys

from rgmt.errors import run_main
from rgmt.training import TrainConfig, run_recipe


def defaults() -> TrainConfig:
    cfg = TrainConfig()
    cfg.run.name = "ablate_cnn_histenc"
    cfg.arch.history_encoder = "cnn"
    cfg.arch.command_encoder = "cross_attention"
    cfg.env.fall_recovery.enabled = True
    return cfg


if __name__ == "__main__":
    sys.exit(run_main(lambda argv: run_recipe(defaults(), argv, __doc__)))  # a user's mistake: one line, status 2
