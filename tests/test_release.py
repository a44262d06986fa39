"""Released policies: the release recipe's folder, and every folder shipped under ``pretrained/``.

A release is checked as a user meets it: the small checkpoint loads where a training checkpoint
does, its config says what the ONNX metadata says (history, window, heading input, control rate,
action scale), the ONNX file acts like the torch weights, and a short rollout tracks a clip.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.scripts import REPO, RECIPES, load_script
from tests.test_motion_selection import _csv

RELEASES = sorted(p for p in (REPO / "pretrained").glob("*") if (p / "policy.pt").is_file())
MAX_RELEASE_BYTES = 10 * 1024 * 1024


def check_release(folder: Path, motions) -> dict:
    """Everything a released folder promises; returns the short rollout's aggregate metrics."""
    pytest.importorskip("onnxruntime")
    from rgmt.deploy.metadata import read_metadata
    from rgmt.envs.tracking_env import make_library
    from rgmt.evaluation import EvaluationConfig, OnnxPolicy, evaluate, load_checkpoint_policy
    from rgmt.training.checkpoint import load_checkpoint, training_cost

    ckpt = load_checkpoint(folder / "policy.pt")
    assert {"config", "actor", "release"} <= set(ckpt) and "optimizer" not in ckpt and "critic" not in ckpt
    assert training_cost(ckpt) == (ckpt["release"]["samples"], ckpt["release"]["train_hours"])  # fine-tuning from it counts it
    library = make_library(motions, "cpu")
    pol = load_checkpoint_policy(folder / "policy.pt", library=library)
    meta = read_metadata(folder / "policy.onnx")
    cfg = pol.config
    assert meta.history_length == cfg.transforms.history_length
    assert meta.window_half_length == cfg.transforms.window_half_length
    assert meta.uses_ref_root_orientation == cfg.transforms.ref_root_orientation
    assert meta.lookahead == cfg.transforms.lookahead
    assert meta.decimation == cfg.env.decimation and meta.action_clip == cfg.env.action_clip
    assert meta.training["iteration"] == ckpt["release"]["iteration"] == pol.iteration
    assert json.loads((folder / "policy.json").read_text()) == json.loads(meta.to_json())
    assert sum(f.stat().st_size for f in folder.rglob("*") if f.is_file()) <= MAX_RELEASE_BYTES

    ecfg = EvaluationConfig(segment_s=0.6, seeds=(0,), max_segments_per_clip=1, observation_noise_level=0.0, progress=False)
    torch_res = evaluate(pol.actor, library, cfg.env, cfg.transforms, ecfg).aggregate
    onnx_res = evaluate(OnnxPolicy(folder / "policy.onnx"), library, cfg.env, cfg.transforms, ecfg).aggregate
    assert np.isfinite(torch_res["mpjpe_mm"]) and torch_res["survival"] > 0
    assert onnx_res["mpjpe_mm"] == pytest.approx(torch_res["mpjpe_mm"], abs=0.5)
    return torch_res


@pytest.fixture(scope="module")
def smoke_release(smoke_checkpoint_orientation, tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("release")
    clip = _csv(root / "stand.csv", T=45)
    out = root / "release"
    assert load_script(RECIPES / "release.py", "recipe_release").main(
        ["--checkpoint", str(smoke_checkpoint_orientation), "--out", str(out), "--motions", str(clip), "--seeds", "1"]) == 0
    return out, clip


def test_release_recipe_writes_a_checked_release(smoke_release, smoke_checkpoint_orientation):
    out, clip = smoke_release
    check_release(out, [str(clip)])
    info = json.loads((out / "release.json").read_text())
    # 2 smoke iterations x 4 envs x 8 steps; the provenance names the source file
    assert info["iteration"] == 2 and info["samples"] == 64 and info["source_checkpoint"] == str(smoke_checkpoint_orientation)
    src = torch.load(smoke_checkpoint_orientation, weights_only=False)
    assert (out / "policy.pt").stat().st_size < smoke_checkpoint_orientation.stat().st_size
    rel = torch.load(out / "policy.pt", weights_only=False)
    assert rel["config"] == src["config"] and all(torch.equal(rel["actor"][k], v) for k, v in src["actor"].items())
    table = (out / "evaluation.md").read_text()
    assert "| zero-residual |" in table and "E_MPJPE" in table
    assert "| policy | upright (1 segments) |" in table  # the standing clip: one upright segment per policy
    assert sum(line.startswith("| zero-residual | ") for line in table.splitlines()) == 2 * (table.count("**") // 2)


def test_a_release_cannot_be_resumed(smoke_release):
    from rgmt.training import Trainer

    out, _ = smoke_release
    with pytest.raises(ValueError, match="policy.pt: holds no training state.*cannot be resumed"):
        Trainer(None, resume=out / "policy.pt", quiet=True)


@pytest.mark.parametrize("folder", RELEASES, ids=[p.name for p in RELEASES])
def test_shipped_release(folder, shared_motions):
    """Each folder in pretrained/: checked on the first second of a real walking clip."""
    card = (folder / "MODEL_CARD.md").read_text()
    assert "## Evaluation" in card and "python recipes/train_full.py" in card
    check_release(folder, [f"{shared_motions / 'walk1_subject1.csv'}[0:60]"])


def test_release_reuses_the_baselines_of_an_earlier_release(smoke_release, smoke_checkpoint_orientation, tmp_path):
    first, clip = smoke_release
    recipe = load_script(RECIPES / "release.py", "recipe_release")
    earlier = first / "evaluation" / "metrics.json"
    out = tmp_path / "again"
    argv = ["--checkpoint", str(smoke_checkpoint_orientation), "--out", str(out), "--motions", str(clip), "--baselines", str(earlier)]
    assert recipe.main(argv + ["--seeds", "1"]) == 0
    old, new = (json.loads(p.read_text()) for p in (earlier, out / "evaluation" / "metrics.json"))
    assert list(new["policies"]) == list(old["policies"])  # the policy first, then the reused rows
    assert new["policies"]["zero-residual"] == old["policies"]["zero-residual"]
    assert new["info"]["baselines_from"] == str(earlier) and "| zero-residual |" in (out / "evaluation.md").read_text()
    # evaluated otherwise (two seeds instead of one): refused, naming what differs
    with pytest.raises(SystemExit, match="another evaluation"):
        recipe.main(argv + ["--seeds", "2"])
