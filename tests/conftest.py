"""Shared pytest fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

SHARED_MOTIONS = Path(__file__).resolve().parents[1].parent / "shared" / "motions"


@pytest.fixture(scope="session")
def shared_motions() -> Path:
    """The folder of real reference motion files (skips the test when it is not available)."""
    if not SHARED_MOTIONS.is_dir():
        pytest.skip(f"reference motions not available: {SHARED_MOTIONS} does not exist")
    return SHARED_MOTIONS


def _smoke_run(tmp_path_factory, name: str, *overrides: str) -> Path:
    from rgmt.training import Trainer, parse_config

    from tests.scripts import RECIPES, load_script

    mod = load_script(RECIPES / "train_full.py", "train_full_recipe")
    run_dir = tmp_path_factory.mktemp(name)
    argv = ["--preset", "smoke", "--run-dir", str(run_dir), "--run.logger", "none", "--run.progress", "false",
            "--run.evaluate", "false", *overrides]
    cfg, _ = parse_config(argv, mod.defaults())
    Trainer(cfg, quiet=True).train()
    return run_dir / "checkpoints" / "last.pt"


@pytest.fixture(scope="session")
def smoke_checkpoint(tmp_path_factory) -> Path:
    """A real (tiny) training checkpoint: two smoke-preset iterations of train_full."""
    return _smoke_run(tmp_path_factory, "smoke_run")


@pytest.fixture(scope="session")
def smoke_checkpoint_orientation(tmp_path_factory) -> Path:
    """The same, with the actor reading the reference root orientation (heading error)."""
    return _smoke_run(tmp_path_factory, "smoke_run_orientation", "--transforms.ref_root_orientation", "true")


@pytest.fixture(scope="session")
def bundle(smoke_checkpoint, tmp_path_factory):
    """The smoke policy exported for the torch-free runner and a stand reference (the robot tests')."""
    from rgmt.evaluation import load_checkpoint_policy
    from rgmt.modules.export import export_policy_bundle
    from rgmt.motion.library import MotionLibrary
    from rgmt.training.environment import make_env

    library = MotionLibrary.bundled()
    out = tmp_path_factory.mktemp("robot_export")
    lp = load_checkpoint_policy(smoke_checkpoint, library=library)
    env = make_env(library, 2, lp.config.env, lp.config.transforms)
    try:
        export_policy_bundle(lp.actor, env, out, {"iteration": lp.iteration}, torchscript=False)
    finally:
        env.close()
    return out / "policy.onnx", library.export_reference("stand", out / "stand.npz")
