"""recipes/robustness.py: the JSON the issue asks for, its table and figure, on a tiny motion set."""

from __future__ import annotations

import json

import pytest

from rgmt.errors import FlagValueError
from rgmt.evaluation.perturbations import DEPLOY, family_levels
from rgmt.motion import MotionLibrary
from tests.scripts import RECIPES, load_script
from tests.test_env import stand_clip


@pytest.fixture(scope="module")
def robustness():
    return load_script(RECIPES / "robustness.py", "rgmt_recipe_robustness")


def test_json_table_and_figure(robustness, tmp_path, capsys):
    lib = MotionLibrary.from_clips([stand_clip(0.4)]).save(tmp_path / "stand.pt")
    out = tmp_path / "robust"
    assert robustness.main(["--zero-policy", "--motions", str(lib), "--perturb", "latency,friction", "--level", "all",
                            "--seeds", "1", "--out", str(out)]) == 0
    doc = json.loads((out / "robustness.json").read_text())
    (entry,) = doc["policies"].values()
    assert set(entry) == {"nominal", "families"} and {"success", "survival", "mpjpe_mm"} <= set(entry["nominal"])
    assert list(entry["families"]) == ["latency", "friction"]
    for family in ("latency", "friction"):
        assert list(entry["families"][family]) == family_levels(family) and DEPLOY in entry["families"][family]
    assert doc["meta"]["families"]["friction"][DEPLOY] == "foot friction 0.3"
    assert doc["meta"]["commands"].startswith("clean")
    assert "latency" in (out / "table.txt").read_text() and (out / "robustness.png").stat().st_size > 0
    # every row carries n and its interval, and the paired difference against its own nominal
    n = entry["nominal"]["n"]
    assert n >= 1 and len(entry["nominal"]["success_ci95"]) == 2
    for levels in entry["families"].values():
        for agg in levels.values():
            assert agg["n"] == n and agg["vs_nominal"]["n"] == n and "vs_first" not in agg
    assert "95 % CI" in (out / "table.txt").read_text() and f"n = {n} episodes" in (out / "table.txt").read_text()
    # --quick: the deploy level of each family asked for, one seed
    assert robustness.main(["--zero-policy", "--motions", str(lib), "--perturb", "sensor", "--quick", "--out", str(out)]) == 0
    doc = json.loads((out / "robustness.json").read_text())
    assert list(next(iter(doc["policies"].values()))["families"]["sensor"]) == [DEPLOY] and doc["meta"]["seeds"] == [0]


def test_nominal_and_families_run_on_clean_commands_but_command_noise(robustness, tmp_path, monkeypatch):
    """Whatever noise a policy trained under, every family but command_noise (and combined) sees
    clean commands, so policies trained with and without it are compared alike."""
    lib = MotionLibrary.from_clips([stand_clip(0.4)]).save(tmp_path / "stand.pt")
    seen, real = [], robustness.evaluate
    monkeypatch.setattr(robustness, "evaluate", lambda *a, **k: seen.append(a[4]) or real(*a, **k))
    assert robustness.main(["--zero-policy", "--motions", str(lib), "--perturb", "friction,command_noise", "--quick",
                            "--out", str(tmp_path / "r")]) == 0
    levels = [(c.perturbation.family if c.perturbation else None, c.perturbation.apply_evaluation(c).command_noise_level
               if c.perturbation else c.command_noise_level) for c in seen]
    assert levels == [(None, 0.0), ("friction", 0.0), ("command_noise", 1.0)]


def test_an_unknown_family_is_named(robustness, tmp_path):
    with pytest.raises(FlagValueError, match="wind"):
        robustness.main(["--zero-policy", "--perturb", "push,wind", "--out", str(tmp_path)])


def test_topple_in_the_json_and_the_table(robustness, tmp_path):
    lib = MotionLibrary.from_clips([stand_clip(11.0)]).save(tmp_path / "stand.pt")
    out = tmp_path / "robust"
    assert robustness.main(["--zero-policy", "--motions", str(lib), "--perturb", "topple", "--topple-push", "2.5",
                            "--seeds", "1", "--out", str(out)]) == 0
    doc = json.loads((out / "robustness.json").read_text())
    (entry,) = doc["policies"].values()
    assert {"fell", "recovered", "time_to_recover_s", "resumed_mpjpe_mm"} <= set(entry["topple"])
    assert entry["topple"]["push_speed_mps"] == doc["meta"]["topple"]["push_speed_mps"] == 2.5
    assert entry["topple"]["episodes"] == len(entry["topple_episodes"]) == 1 and entry["families"] == {}
    assert "topple" in (out / "table.txt").read_text()


def test_get_up_in_the_json_the_table_and_a_merge(robustness, tmp_path):
    lib = MotionLibrary.from_clips([stand_clip(2.0)]).save(tmp_path / "stand.pt")
    out = tmp_path / "robust"
    assert robustness.main(["--zero-policy", "--motions", str(lib), "--perturb", "get_up", "--seeds", "2", "--segment-s", "1",
                            "--out", str(out)]) == 0
    doc = json.loads((out / "robustness.json").read_text())
    (entry,) = doc["policies"].values()
    assert entry["get_up"]["episodes"] == len(entry["get_up_episodes"]) == 4 and entry["families"] == {}  # 2 starts x 2 seeds
    assert 0.0 <= entry["get_up"]["got_up"] <= 1.0 and entry["get_up"]["window_s"] == 3.0
    assert "fallen starts got up" in (out / "table.txt").read_text() and (out / "robustness.png").is_file()
    merged = robustness.merge([{"meta": {"families": {}}, "policies": {"x": {"nominal": {}, "families": {}}}}, doc])
    assert "get_up" not in merged["policies"]["x"] and merged["policies"][next(iter(doc["policies"]))]["get_up"] == entry["get_up"]


def test_a_bad_topple_push_is_named(robustness, tmp_path):
    with pytest.raises(FlagValueError, match="--topple-push"):
        robustness.main(["--zero-policy", "--perturb", "topple", "--topple-push", "-1", "--out", str(tmp_path)])


def test_the_model_family_runs_an_export_on_another_model(robustness, tmp_path):
    """--perturb model: the release's ONNX (found beside its policy.pt) on the model given; here
    rgmt's own, so the test needs no peer files."""
    pytest.importorskip("onnxruntime")
    from rgmt.robot import g1

    lib = MotionLibrary.from_clips([stand_clip(1.0)]).save(tmp_path / "stand.pt")
    out = tmp_path / "robust"
    assert robustness.main(["--checkpoint", "pretrained/g1_walk_lafan1/policy.pt", "--zero-policy", "--motions", str(lib),
                            "--perturb", "model", "--robot-model", str(g1.default_model_path()), "--seeds", "1",
                            "--out", str(out)]) == 0
    doc = json.loads((out / "robustness.json").read_text())
    release, zero = doc["policies"].values()
    assert list(release["families"]) == ["model"] and release["families"]["model"][DEPLOY]["success"] == release["nominal"]["success"]
    assert release["families"]["model"][DEPLOY]["mpjpe_mm"] == pytest.approx(release["nominal"]["mpjpe_mm"], rel=0.05)
    assert zero["families"] == {}  # no export to run elsewhere
    assert "scene_g1.xml" in doc["meta"]["families"]["model"][DEPLOY]


def test_merge_joins_runs_per_policy(robustness, tmp_path):
    a = {"meta": {"families": {"push": {"deploy": "p"}}, "seeds": [0]},
         "policies": {"x": {"nominal": {"success": 0.5, "mpjpe_mm": 50.0}, "families": {"push": {"deploy": {"success": 0.4, "mpjpe_mm": 51.0}}}}}}
    b = {"meta": {"families": {"model": {"deploy": "m"}}, "topple": {"push_speed_mps": 2.0}},
         "policies": {"x": {"nominal": {"success": 0.5, "mpjpe_mm": 50.0}, "families": {"model": {"deploy": {"success": 0.1, "mpjpe_mm": 90.0}}},
                            "topple": {"fell": 1.0, "recovered": 0.0, "pushed": 3, "time_to_recover_s": float("nan"),
                                       "resumed_mpjpe_mm": float("nan"), "fell_before_push": 0.0, "push_speed_mps": 2.0}}}}
    files = []
    for i, doc in enumerate((a, b)):
        files.append(tmp_path / f"{i}.json")
        files[-1].write_text(json.dumps(doc))
    assert robustness.main(["--merge", *map(str, files), "--out", str(tmp_path / "both")]) == 0
    doc = json.loads((tmp_path / "both" / "robustness.json").read_text())
    assert list(doc["policies"]["x"]["families"]) == ["push", "model"] and doc["policies"]["x"]["topple"]["fell"] == 1.0
    assert set(doc["meta"]["families"]) == {"push", "model"} and doc["meta"]["topple"]["push_speed_mps"] == 2.0
    assert (tmp_path / "both" / "robustness.png").stat().st_size > 0


def test_a_second_policy_is_compared_with_the_first_on_the_same_segments(robustness, smoke_checkpoint, tmp_path):
    lib = MotionLibrary.from_clips([stand_clip(1.0, name="a"), stand_clip(1.0, name="b")]).save(tmp_path / "stand.pt")
    out = tmp_path / "two"
    assert robustness.main(["--checkpoint", str(smoke_checkpoint), "--zero-policy", "--motions", str(lib), "--perturb", "friction",
                            "--quick", "--segment-s", "0.5", "--out", str(out)]) == 0
    doc = json.loads((out / "robustness.json").read_text())
    first, second = doc["policies"].values()
    a, b = first["families"]["friction"][DEPLOY], second["families"]["friction"][DEPLOY]
    assert "vs_first" not in a and b["vs_first"]["policy"] == next(iter(doc["policies"]))
    assert b["vs_first"]["n"] == a["n"] == b["n"]
    assert b["vs_first"]["difference"] == pytest.approx(b["success"] - a["success"])
    assert " pts [" in (out / "table.txt").read_text()
