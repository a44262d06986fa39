"""Training: configs with command-line overrides, the PPO trainer, checkpoints and logging."""

from rgmt.errors import FlagValueError
from rgmt.training.config import PRESETS, ArchitectureConfig, RunConfig, TrainConfig, parse_config, resume_overrides
from rgmt.training.trainer import Trainer

__all__ = ["TrainConfig", "RunConfig", "ArchitectureConfig", "PRESETS", "parse_config", "Trainer", "run_recipe"]


def run_recipe(defaults: TrainConfig, argv=None, description: str = "") -> dict:
    """What every recipe does: parse presets and flags over its defaults, train, summarise."""
    cfg, ns = parse_config(argv, defaults, description)
    # with --resume the run keeps its saved config (flags may extend it: --run.iterations, logging);
    # --run-dir then names a new folder for it
    if ns.amend and not ns.resume:
        raise FlagValueError("--amend changes a resumed run's config", "on the command line", "give it with --resume CHECKPOINT")
    if ns.resume:
        return Trainer(cfg, resume=ns.resume, run_dir=ns.run_dir, overrides=resume_overrides(cfg, ns.overridden, amend=ns.amend)).train()
    return Trainer(cfg).train()
