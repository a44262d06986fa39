"""The evaluation-side recipes run end to end and write what their docstrings promise."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import pytest

from tests.scripts import RECIPES, load_script


def recipe(name: str):
    return load_script(RECIPES / f"{name}.py", f"recipe_{name}")


def test_evaluate_recipe_writes_metrics(smoke_checkpoint, tmp_path, capsys):
    out = tmp_path / "eval"
    assert recipe("evaluate").main(["--checkpoint", str(smoke_checkpoint), "--zero-policy", "--out", str(out), "--seeds", "1",
                                    "--segment-s", "0.2", "--max-segments-per-clip", "1", "--quiet"]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    names = set(doc["policies"])
    assert "zero-residual" in names and {n for n in names if n.endswith("@2")} == {f"{smoke_checkpoint.parent.parent.name}@2"}
    assert (out / "metrics.csv").is_file() and "Table (a)" in (out / "table.txt").read_text()
    assert "zero-residual" in capsys.readouterr().out
    for r in doc["policies"].values():  # every segment is of one kind, and its success is the aggregate's share
        kinds = r["meta"]["segment_kinds"]["all"]
        assert sum(k["segments"] for k in kinds.values()) == r["meta"]["segments"]
        assert sum(k["segments"] * k["success"] for k in kinds.values()) == pytest.approx(r["meta"]["segments"] * r["aggregate"]["success"])
    # fresh noise seeds: the rollouts of seed 5 are not seed 0's
    fresh = tmp_path / "fresh"
    assert recipe("evaluate").main(["--checkpoint", str(smoke_checkpoint), "--out", str(fresh), "--seeds", "1", "--first-seed", "5",
                                    "--segment-s", "0.2", "--max-segments-per-clip", "1", "--quiet"]) == 0
    again = json.loads((fresh / "metrics.json").read_text())
    assert again["info"]["evaluation"]["seeds"] == [5] and doc["info"]["evaluation"]["seeds"] == [0]
    name = next(n for n in names if n.endswith("@2"))
    assert again["policies"][name]["aggregate"] != doc["policies"][name]["aggregate"]


def test_without_out_a_recipe_writes_into_a_new_runs_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert recipe("evaluate").main(["--zero-policy", "--seeds", "1", "--segment-s", "0.2", "--max-segments-per-clip", "1",
                                    "--quiet"]) == 0
    (out,) = (tmp_path / "runs").glob("evaluate-*")
    assert (out / "metrics.json").is_file() and f"wrote {Path('runs') / out.name / 'metrics.json'}" in capsys.readouterr().out


def test_evaluate_recipe_sim_override_reaches_every_policy(smoke_checkpoint, tmp_path):
    mod = recipe("evaluate")
    real, seen = mod.evaluate, []

    def spy(policy, library, env_config, *args, **kwargs):
        seen.append(env_config.sim)
        return real(policy, library, env_config, *args, **kwargs)

    mod.evaluate = spy
    argv = ["--checkpoint", str(smoke_checkpoint), "--zero-policy", "--seeds", "1", "--segment-s", "0.2",
            "--max-segments-per-clip", "1", "--quiet"]
    assert mod.main([*argv, "--out", str(tmp_path / "a")]) == 0
    assert mod.main([*argv, "--out", str(tmp_path / "b"), "--sim", "mujoco_threads"]) == 0
    assert seen == ["mujoco", "mujoco", "mujoco_threads", "mujoco_threads"]
    a, b = (json.loads((tmp_path / d / "metrics.json").read_text())["policies"] for d in "ab")
    strip = lambda doc: {name: {k: v for k, v in r.items() if k != "meta"} for name, r in doc.items()}  # noqa: E731 (meta: wall time)
    assert strip(a) == strip(b)  # the two CPU backends are bit-identical
    with pytest.raises(SystemExit):
        mod.main([*argv, "--out", str(tmp_path / "c"), "--sim", "physx"])


def test_export_then_run_in_plain_mujoco(smoke_checkpoint, tmp_path, capsys):
    pytest.importorskip("onnxruntime")
    out = tmp_path / "export"
    assert recipe("export_onnx").main(["--checkpoint", str(smoke_checkpoint), "--out", str(out), "--references", "--no-torchscript"]) == 0
    report = json.loads((out / "export_report.json").read_text())
    assert report["parity_random"] < 1e-4 and report["parity_real"] < 1e-4
    from rgmt.deploy.mujoco_runner import main as runner

    ref = out / "references" / "stand.npz"
    assert runner(["--onnx", str(out / "policy.onnx"), "--reference", str(ref), "--steps", "10", "--json", str(tmp_path / "r.json")]) == 0
    (res,) = json.loads((tmp_path / "r.json").read_text())
    assert res["clip"] == "stand" and res["steps"] == 10
    assert recipe("stream_demo").main(["--onnx", str(out / "policy.onnx"), "--reference", str(ref), "--steps", "10",
                                       "--json", str(tmp_path / "s.json")]) == 0
    demo = json.loads((tmp_path / "s.json").read_text())
    assert demo["stats"]["windows"] == 10 and demo["delay_s"] > 0


@pytest.mark.slow
def test_ablations_script_trains_every_recipe_and_compares_them(tmp_path):
    import subprocess

    root = Path(__file__).resolve().parents[1]
    flags = ["--preset", "smoke", "--run.logger", "none", "--run.eval_segment_s", "0.2"]
    proc = subprocess.run(["bash", str(root / "benchmarks" / "ablations.sh"), str(tmp_path), *flags],
                          capture_output=True, text=True, timeout=900, env={**os.environ, "PYTHON": sys.executable})
    assert proc.returncode == 0, proc.stderr[-2000:]
    table = (tmp_path / "table.md").read_text().splitlines()
    names = [row.split("|")[1].strip() for row in table[2:]]
    assert names == ["train_full", "ablate_selfattn", "ablate_cnn_histenc", "ablate_no_fall_recovery",
                     "train_mlp_baseline", "zero-residual"]
    rerun = subprocess.run(["bash", str(root / "benchmarks" / "ablations.sh"), str(tmp_path), *flags],
                           capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHON": sys.executable})
    assert rerun.stdout.count("done before") == 5  # finished runs are kept, not retrained


def test_evaluate_recipe_splits_success_by_segment_kind_in_each_subset(monkeypatch):
    from types import SimpleNamespace

    mod = recipe("evaluate")
    kinds = ["upright", "crouching", "upright", "crouching", "upright"]
    monkeypatch.setattr(mod, "segment_kinds", lambda episodes, library: kinds)  # what each reference asks for
    episodes = [dict(clip_index=c, start=0, seed=0, subset=s, success=ok)
                for c, s, ok in [(0, "train", True), (1, "train", False), (2, "validation", False), (3, "validation", True), (4, "validation", True)]]
    result = SimpleNamespace(episodes=episodes, meta={})
    text = mod.by_kind(result, library=None)
    got = result.meta["segment_kinds"]
    assert got["all"] == {"upright": {"segments": 3, "success": 2 / 3}, "crouching": {"segments": 2, "success": 0.5}}
    assert got["train"] == {"upright": {"segments": 1, "success": 1.0}, "crouching": {"segments": 1, "success": 0.0}}
    assert got["validation"] == {"upright": {"segments": 2, "success": 0.5}, "crouching": {"segments": 1, "success": 1.0}}
    assert "by segment kind (validation): upright 50.0 % of 2, crouching 100.0 % of 1" in text
