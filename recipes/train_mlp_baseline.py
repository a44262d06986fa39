"""Baseline: BeyondMimic-style plain MLP policy on the current proprioception and the current
reference frame only (no history, no window context). Flags as in train_full.py (--help)."""

import sys

from rgmt.errors import run_main
from rgmt.training import TrainConfig, run_recipe


def defaults() -> TrainConfig:
    cfg = TrainConfig()
    cfg.run.name = "train_mlp_baseline"
    cfg.arch.history_encoder = "mlp"
    cfg.arch.command_encoder = "mlp"
    cfg.model.mlp_history_frames = "last"
    cfg.model.mlp_command_frames = "center"
    cfg.env.fall_recovery.enabled = False
    return cfg


if __name__ == "__main__":
    sys.exit(run_main(lambda argv: run_recipe(defaults(), argv, __doc__)))  # a user's mistake: one line, status 2
