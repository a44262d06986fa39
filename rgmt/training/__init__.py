"""Training: configs with command-line overrides, the PPO trainer, checkpoints and logging."""

from rgmt.training.config import PRESETS, ArchitectureConfig, RunConfig, TrainConfig, parse_config
from rgmt.training.trainer import Trainer

__all__ = ["TrainConfig", "RunConfig", "ArchitectureConfig", "PRESETS", "parse_config", "Trainer", "run_recipe"]


def run_recipe(defaults: TrainConfig, argv=None, description: str = "") -> dict:
    """What every recipe does: parse presets and flags over its defaults, train, summarise."""
    cfg, ns = parse_config(argv, defaults, description)
    # with --resume the run keeps its saved config; --run-dir then names a new folder for it
    return Trainer(cfg, resume=ns.resume, run_dir=ns.run_dir if ns.resume else None).train()
