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

# the releases, and the ablation study's picks (pretrained/ablations/<recipe>/, recipes/ablation_study.py --release-to)
RELEASES = sorted(p for pattern in ("*", "ablations/*") for p in (REPO / "pretrained").glob(pattern) if (p / "policy.pt").is_file())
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


@pytest.mark.parametrize("folder", RELEASES, ids=[str(p.relative_to(REPO / "pretrained")) for p in RELEASES])
def test_shipped_release(folder, shared_motions):
    """Each folder in pretrained/: checked on the first second of a real walking clip."""
    from rgmt.training.checkpoint import load_checkpoint

    card = (folder / "MODEL_CARD.md").read_text()
    recipe = load_checkpoint(folder / "policy.pt")["config"]["run"]["name"]
    assert "## Evaluation" in card and f"python recipes/{recipe}.py" in card
    if folder.parent.name == "ablations":  # a study's pick: its record says which window it averaged
        ckpt = load_checkpoint(folder / "policy.pt")
        record = json.loads((folder / "study.json").read_text())
        assert record["recipe"] == folder.name == recipe and record["command"].startswith(f"python recipes/{recipe}.py")
        its = ckpt["release"].get("averaged", {}).get("iterations") or [ckpt["iteration"]]
        assert record["picks"]["equal_samples"]["cost"]["window"] == f"{its[0]}-{its[-1]}"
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


def test_a_fine_tune_under_randomisation_and_noise_reuses_its_parents_baselines(smoke_release, smoke_checkpoint_orientation, tmp_path):
    """What the protocol turns off (domain randomisation, latency, recovery starts, training command
    noise) does not change the zero-residual and peer rows; what it keeps (the action scale) does."""
    import torch

    first, clip = smoke_release
    recipe = load_script(RECIPES / "release.py", "recipe_release")
    earlier = first / "evaluation" / "metrics.json"
    ckpt = torch.load(smoke_checkpoint_orientation, map_location="cpu", weights_only=False)
    env, tr = ckpt["config"]["env"], ckpt["config"]["transforms"]
    env["domain_randomization"] |= {"enabled": True, "torso_added_mass": [0.0, 3.0]}
    env["action_delay_steps"], tr["observation_delay_steps"] = [0, 1], [0, 1]
    env["fall_recovery"]["probability"], env["reward"]["action_rate_weight"] = 0.15, -0.2
    tr["command_noise"]["level"], tr["observation_noise"]["offset_level"] = 1.0, 1.0
    robust = tmp_path / "robust.pt"
    torch.save(ckpt, robust)
    out = tmp_path / "robust_release"
    assert recipe.main(["--checkpoint", str(robust), "--out", str(out), "--motions", str(clip), "--baselines", str(earlier), "--seeds", "1"]) == 0
    new = json.loads((out / "evaluation" / "metrics.json").read_text())
    assert new["info"]["evaluation"]["command_noise_level"] == 0.0  # scored on clean commands
    assert new["policies"]["zero-residual"] == json.loads(earlier.read_text())["policies"]["zero-residual"]
    env["action_scale"] = 0.5
    torch.save(ckpt, robust)
    with pytest.raises(SystemExit, match="another env_transforms .*action_scale"):
        recipe.main(["--checkpoint", str(robust), "--out", str(tmp_path / "other"), "--motions", str(clip), "--baselines", str(earlier), "--seeds", "1"])


# The model card (rgmt.evaluation.model_card): pure functions on a small metrics dict, no evaluation run.

def _row(success: float, mpjpe: float, clips: list[tuple[str, str, int]], kinds: dict | None = None) -> dict:
    """One policy's metrics.json entry: per-subset success and E_MPJPE, and segment kinds where given."""
    def agg(s, e):
        return {"clips": 1, "success": s, "survival": min(1.0, s + 0.1), "mpjpe_mm": e, "mpkpe_mm": 700.0, "heading_deg": 12.0}

    subsets = sorted({s for _, s, _ in clips})
    meta = {"segment_s": 10.0, "seeds": [0, 1], "fps": 50.0, "segments": sum(n for *_, n in clips)}
    if kinds:
        meta["segment_kinds"] = kinds
    return {"meta": meta, "aggregate": agg(success, mpjpe),
            "subsets": {s: agg(success if s == "validation" else min(1.0, success + 0.2), mpjpe) for s in subsets},
            "per_clip": [{"clip": c, "subset": s, "source": f"/data/{c}.csv", "segments": n} for c, s, n in clips]}


CLIPS = [("walk1_subject1", "train", 20), ("walk2_subject3", "validation", 14)]
KINDS = {"train": {"upright": {"segments": 18, "success": 0.95}, "crouching": {"segments": 2, "success": 0.5}},
         "validation": {"upright": {"segments": 7, "success": 0.9}, "crouching": {"segments": 7, "success": 0.25}}}
METRICS = {"info": {"motions": ["splits.json:train", "splits.json:validation"], "evaluation": {"seeds": [0, 1]}},
           "policies": {"mine": _row(0.637, 51.234, CLIPS, KINDS), "zero-residual": _row(0.0, 98.76, CLIPS),
                        "twist2": _row(0.492, 55.81, CLIPS)}}
PROVENANCE = {"source_checkpoint": "/runs/w/avg.pt", "source_sha256": "ab" * 32, "iteration": 1900, "samples": 46_927_872,
              "train_hours": 8.184, "released": "2026-12-18", "torch": "2.13.0", "started_from": None}
CONFIG = {"run": {"motions": ["splits.json:train"], "num_envs": 256}, "arch": {}, "model": {}, "ppo": {},
          "env": {"decimation": 4, "domain_randomization": {"enabled": False}, "fall_recovery": {"enabled": True},
                  "termination": {"fall_height_threshold": 0.2}},
          "transforms": {"history_length": 10, "window_half_length": 10, "ref_root_orientation": True,
                         "observation_noise": {"level": 1.0}, "command_noise": {"level": 0.0}}}
ORDER = ["# walker", "**Measured**", "## Results", "## Use it", "## Limits", "## Training", "## Data and split",
         "## Evaluation protocol", "## Provenance"]


def _card(metrics=METRICS, **kw) -> str:
    from rgmt.evaluation.model_card import model_card

    return model_card("walker", PROVENANCE, metrics, path="pretrained/walker", config=CONFIG, peers=["twist2"], **kw)


def _section(card: str, heading: str) -> str:
    start = card.index(heading)
    nxt = card.find("\n## ", start + len(heading))
    return card[start:] if nxt < 0 else card[start:nxt]


def test_card_reads_summary_results_usage_limits_then_training():
    card = _card()
    at = [card.index(h) for h in ORDER]
    assert at == sorted(at), dict(zip(ORDER, at))
    summary = card[:card.index("## Results")]
    # the summary names the held-out subset (never trained on) and the numbers a user decides on
    assert "`validation`, which it never trained on" in summary and "63.7 %" in summary and "twist2's 49.2 %" in summary
    assert "the zero-residual policy's 0.0 %" in summary and "51.2 mm against 55.8 / 98.8 mm" in summary
    assert "python recipes/play.py --checkpoint pretrained/walker/policy.pt" in _section(card, "## Use it")
    assert "ab" * 32 in _section(card, "## Provenance") and "46.9 M" in _section(card, "## Training")


def test_card_results_come_from_the_metrics_passed_in():
    import copy

    results = _section(_card(), "## Results")
    assert "| mine | 63.7 % | 73.7 % | 51.2 | 700 | 12.0 |" in results  # the validation row
    assert "| twist2 | 49.2 % |" in results and "| zero-residual | 0.0 % |" in results
    assert "| mine | 90.0 % | 25.0 % |" in results  # the segment kinds of the validation subset
    other = copy.deepcopy(METRICS)
    other["policies"]["mine"]["subsets"]["validation"]["success"] = 0.712
    assert "| mine | 71.2 % |" in _section(_card(other), "## Results") and "71.2 %" not in results


def test_card_limits_name_the_low_success_segment_kinds():
    limits = _section(_card(), "## Limits")
    assert "**Crouching segments fail** on `validation`: 25.0 % of 7 segments completed." in limits  # 25 % < 50 %
    assert "Upright segments" not in limits  # 90-95 %: not a limit
    assert "**Crouching segments fail** on `train`" not in limits  # 50 % is not below the default 50 %
    assert "**Crouching segments fail** on `train`" in _section(_card(low_success=0.6), "## Limits")
    assert "without domain randomisation" in limits and "without command noise" in limits


def test_card_notes_are_merged_into_their_sections():
    from rgmt.evaluation.model_card import parse_card_notes

    notes = parse_card_notes("# notes for the walker card\n\n## Summary\nA walking tracker, validated on a stranger.\n\n"
                             "## Limits\n- It only walks.\n\n## Data and split\nLAFAN1, CC BY-NC-ND 4.0.\n\n"
                             "## Citation\nThe paper.\n")
    assert set(notes) == {"summary", "limits", "data", "Citation"}
    card = _card(notes=notes)
    assert card.index("A walking tracker, validated on a stranger.") < card.index("**Measured**") < card.index("## Results")
    assert "trained with rgmt: it follows" not in card  # the note replaced the generated description
    assert "- It only walks." in _section(card, "## Limits") and "without command noise" in _section(card, "## Limits")
    assert "LAFAN1, CC BY-NC-ND 4.0." in _section(card, "## Data and split")
    assert card.index("## Citation") > card.index("## Provenance") and card.rstrip().endswith("The paper.")
    with pytest.raises(ValueError, match="'limits' appears twice"):
        parse_card_notes("## Limits\na\n## limits\nb\n")


def test_held_out_subsets_are_those_never_trained_on():
    from rgmt.evaluation.model_card import held_out_subsets

    assert held_out_subsets(METRICS, ["splits.json:train"]) == ["validation"]
    assert held_out_subsets(METRICS, ["/data/walk2_subject3.csv"]) == ["train"]  # trained on the file itself
    assert held_out_subsets(METRICS, ["other.json:validation"]) == ["train", "validation"]  # another split's set
    assert held_out_subsets(METRICS, []) == ["validation"]  # unknown training motions: by name


def test_card_fine_tunes_with_the_recipe_that_built_the_network():
    from rgmt.evaluation.model_card import model_card

    use = _section(_card(), "## Use it")
    assert "python recipes/train_full.py --motions MY_MOTIONS/ --run.init_from pretrained/walker/policy.pt " \
           "--transforms.ref_root_orientation true" in use  # a run without a known recipe's name: the full model
    mlp = {**CONFIG, "run": {**CONFIG["run"], "name": "train_mlp_baseline"}}
    card = model_card("mlp", PROVENANCE, None, path="pretrained/ablations/train_mlp_baseline", config=mlp)
    assert "python recipes/train_mlp_baseline.py --motions MY_MOTIONS/ --run.init_from " \
           "pretrained/ablations/train_mlp_baseline/policy.pt" in _section(card, "## Use it")


def test_card_without_an_evaluation_is_complete_and_says_so():
    card = _card(metrics=None)
    assert all(h in card for h in ORDER if h != "**Measured**")
    assert "**Not evaluated**" in card and "Not evaluated." in _section(card, "## Results")
    assert "| mine |" not in card


def test_an_existing_card_is_not_overwritten_without_the_flag(tmp_path):
    from rgmt.evaluation.model_card import write_card

    assert write_card(tmp_path, "first\n").name == "MODEL_CARD.md"
    (tmp_path / "MODEL_CARD.md").write_text("edited by hand\n")
    written = write_card(tmp_path, "generated\n")
    assert written == tmp_path / "MODEL_CARD.generated.md" and written.read_text() == "generated\n"
    assert (tmp_path / "MODEL_CARD.md").read_text() == "edited by hand\n"
    assert write_card(tmp_path, "replaced\n", overwrite=True) == tmp_path / "MODEL_CARD.md"
    assert (tmp_path / "MODEL_CARD.md").read_text() == "replaced\n"


def test_release_writes_its_card(smoke_release):
    out, _ = smoke_release
    card = (out / "MODEL_CARD.md").read_text()
    at = [card.index(h) for h in ["## Results", "## Use it", "## Limits", "## Training", "## Provenance"]]
    assert at == sorted(at) and f"--checkpoint {out}/policy.pt" in card and "| zero-residual |" in card


def test_a_re_release_keeps_a_card_that_is_there(smoke_release, smoke_checkpoint_orientation, tmp_path):
    import shutil

    first, clip = smoke_release
    out = tmp_path / "again"
    shutil.copytree(first, out)
    (out / "MODEL_CARD.md").write_text("edited by hand\n")
    notes = tmp_path / "notes.md"
    notes.write_text("## Limits\n- Stands only.\n")
    recipe = load_script(RECIPES / "release.py", "recipe_release")
    argv = ["--checkpoint", str(smoke_checkpoint_orientation), "--out", str(out), "--skip-evaluation", "--card-notes", str(notes)]
    assert recipe.main(argv) == 0
    assert (out / "MODEL_CARD.md").read_text() == "edited by hand\n"
    generated = (out / "MODEL_CARD.generated.md").read_text()  # from the evaluation already there, said so
    assert "did not re-run it" in generated and "| zero-residual |" in generated and "- Stands only." in generated
    assert recipe.main(argv + ["--overwrite-card"]) == 0
    assert (out / "MODEL_CARD.md").read_text() == generated
