"""RGMT, full model: causal-transformer history encoder + dynamics-conditioned cross-attention
command encoder + fall-recovery curriculum.

    python recipes/train_full.py                      # cpu preset, bundled clips, minutes
    python recipes/train_full.py --preset paper --motions data/ --device cuda
    python recipes/train_full.py --device cuda --env-device cpu   # MuJoCo on the CPU, learner on the GPU
    torchrun --standalone --nproc_per_node 4 recipes/train_full.py --preset paper --device cuda   # 4 GPUs (docs/guides/scaling.md)
    python recipes/train_full.py --help               # every config field is a flag
"""

import sys

from rgmt.errors import run_main
from rgmt.training import TrainConfig, run_recipe


def defaults() -> TrainConfig:
    cfg = TrainConfig()
    cfg.run.name = "train_full"
    cfg.arch.history_encoder = "causal_transformer"
    cfg.arch.command_encoder = "cross_attention"
    cfg.env.fall_recovery.enabled = True
    return cfg


if __name__ == "__main__":
    sys.exit(run_main(lambda argv: run_recipe(defaults(), argv, __doc__)))  # a user's mistake: one line, status 2
