"""recipes/ablation_study.py: what it runs next from what its folder holds, the picks at equal
hours, the records that outlive a run folder, and the table (no training here: the folders are
made by hand)."""

from __future__ import annotations

import argparse
import csv
import json
import shutil

import pytest
import torch

from rgmt.errors import FlagValueError
from tests.scripts import RECIPES, load_script


@pytest.fixture(scope="module")
def study():
    return load_script(RECIPES / "ablation_study.py", "rgmt_recipe_ablation_study")


def args_for(study, **kw):
    a = dict(motions=["walks.json:train"], validation=["walks.json:validation"], iterations=600, preset="corpus_cpu",
             recipes=list(study.RECIPES), every=100, window=3, score_seeds=4, release_to=None)
    a.update(kw)
    return argparse.Namespace(**a)


def finish_training(root, recipe, iterations=600):
    ck = root / recipe / "checkpoints"
    ck.mkdir(parents=True)
    for name in (f"iter_{iterations // 2:06d}.pt", f"iter_{iterations:06d}.pt", "last.pt"):
        (ck / name).write_bytes(b"")


def write_pace(root, hours_per_100):
    """``cost.json`` as the cost step writes it: each recipe's measured pace (hours per 100 iterations)."""
    root.mkdir(parents=True, exist_ok=True)
    doc = {"meta": {}, "recipes": {r: {"s_per_iteration": h * 3600 / 100} for r, h in hours_per_100.items()}}
    (root / "cost.json").write_text(json.dumps(doc))


def pace_all(study, root, mlp=0.2, others=0.3, **kw):
    write_pace(root, {r: kw.get(r, mlp if r == "train_mlp_baseline" else others) for r in study.RECIPES})


def write_curve(root, recipe, hours_per_100, iterations=600, success=None):
    """A validation curve whose logged hours are made up and differ from the pace, as a run's that
    shared its machine would."""
    path = root / recipe / "validation" / "curve.csv"
    path.parent.mkdir(parents=True)
    fields = ("iteration", "samples", "train_hours", "success", "survival", "mpjpe_mm", "heading_deg")
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for i in range(100, iterations + 1, 100):
            s = success(i) if success else i / iterations
            w.writerow({"iteration": i, "samples": i * 6144, "train_hours": i / 100 * (1.0 - hours_per_100), "success": s,
                        "survival": s, "mpjpe_mm": 60.0, "heading_deg": 10.0})


def test_nothing_trains_before_every_recipe_is_timed_in_one_process(study, tmp_path):
    extra = ["--run.torch_threads", "2", "--ppo.lr", "0.001"]
    (step,) = study.plan(tmp_path, args_for(study), extra)
    assert step.kind == "cost" and step.argv[0].endswith("recipe_cost.py")
    argv = step.argv
    assert argv[argv.index("--recipes") + 1: argv.index("--preset")] == study.RECIPES
    assert argv[argv.index("--preset") + 1] == "corpus_cpu" and argv[argv.index("--run.iterations") + 1] == "600"
    assert "walks.json:train" in argv and argv[-2:] == ("--out", str(tmp_path / "cost.json"))
    assert all(flag in argv for flag in extra)  # timed with the flags every run starts with
    write_pace(tmp_path, {r: 0.3 for r in study.RECIPES if r != "train_mlp_baseline"})
    assert [s.kind for s in study.plan(tmp_path, args_for(study), extra)] == ["cost"]  # one recipe untimed: all again


def test_then_the_first_recipe_trains(study, tmp_path):
    pace_all(study, tmp_path)
    steps = study.plan(tmp_path, args_for(study), ["--run.torch_threads", "2"])
    assert [s.kind for s in steps] == ["train"]
    argv = steps[0].argv
    assert argv[0].endswith("train_full.py") and argv[argv.index("--preset") + 1] == "corpus_cpu"
    assert argv[argv.index("--run.iterations") + 1] == "600" and argv[argv.index("--run-dir") + 1] == str(tmp_path / "train_full")
    assert "walks.json:train" in argv and argv[-2:] == ("--run.torch_threads", "2")


def test_a_stopped_run_resumes_with_resumable_flags_only_before_a_new_one_starts(study, tmp_path):
    pace_all(study, tmp_path)
    ck = tmp_path / "ablate_selfattn" / "checkpoints"
    ck.mkdir(parents=True)
    (ck / "iter_000200.pt").write_bytes(b"")
    (ck / "last.pt").write_bytes(b"")
    (step,) = study.plan(tmp_path, args_for(study), ["--run.torch_threads", "2", "--ppo.lr", "0.001"])
    assert step.recipe == "ablate_selfattn"  # train_full has not started: the stopped run goes first
    assert step.argv[1:3] == ("--resume", str(ck / "last.pt"))
    assert "--run.torch_threads" in step.argv and "--ppo.lr" not in step.argv  # a resume keeps the run's config
    assert "200" in step.note


def test_a_trained_run_is_validated_before_the_next_trains(study, tmp_path):
    pace_all(study, tmp_path)
    finish_training(tmp_path, "train_full")
    steps = study.plan(tmp_path, args_for(study), [])
    assert [(s.recipe, s.kind) for s in steps] == [("train_full", "validate"), ("ablate_selfattn", "train")]
    v = steps[0].argv
    assert v[0].endswith("validation_curve.py") and v[v.index("--every") + 1] == "100"
    assert "walks.json:validation" in v and v[v.index("--out") + 1] == str(tmp_path / "train_full" / "validation")


def test_a_validated_run_is_picked_and_scored_at_both_budgets_before_the_next_trains(study, tmp_path):
    pace_all(study, tmp_path)  # the MLP is the cheapest: 6 x 0.2 h = 1.2 h for the whole budget
    finish_training(tmp_path, "train_full")
    write_curve(tmp_path, "train_full", hours_per_100=0.3)
    steps = study.plan(tmp_path, args_for(study), [])
    assert steps[-1].kind == "train" and steps[-1].recipe == "ablate_selfattn"
    picks = [s for s in steps if s.kind == "pick"]
    scores = [s for s in steps if s.kind == "score"]
    assert {s.recipe for s in picks + scores} == {"train_full"} and len(picks) == 2 and len(scores) == 2 * 3
    assert study.equal_hours(study.read_pace(tmp_path), 600) == pytest.approx(1.2)  # known before the MLP trains
    (eh,) = [s for s in picks if "equal_hours" in s.note]
    assert "--curve" in eh.argv and "3 checkpoints within 1.20 h" in eh.note  # a window of 3 among the 4 reached
    noisy = [s for s in scores if s.note.endswith("noise200")]
    assert all(s.argv[s.argv.index("--cmd-noise") + 1] == "2.0" and "--noisy-pd-anchor" in s.argv for s in noisy)
    assert all(s.argv[s.argv.index("--first-seed") + 1] == "2" for s in scores)
    # the equal-hours curve keeps only what was reached within those hours, at the measured pace
    path = study.write_curve_at_pace(tmp_path, "train_full", study.read_pace(tmp_path)["train_full"], "curve_equal_hours.csv", 1.2)
    full = study.read_curve(path)
    assert [int(r["iteration"]) for r in full] == [100, 200, 300, 400]  # 0.3 h each: 1.2 h at 400
    assert full[-1]["train_hours"] == pytest.approx(1.2)  # not the logged 2.8 h


def test_a_slower_run_gets_a_smaller_window_at_equal_hours(study, tmp_path):
    args = args_for(study, window=6)
    pace_all(study, tmp_path, mlp=0.1, train_full=0.5, ablate_cnn_histenc=0.7)  # equal hours: 0.6 h
    for recipe in ("ablate_selfattn", "train_full", "ablate_cnn_histenc"):
        finish_training(tmp_path, recipe)
        write_curve(tmp_path, recipe, hours_per_100=0.3)
    steps = study.plan(tmp_path, args, [])
    picks = {(s.recipe, s.note.split(",")[0]): s for s in steps if s.kind == "pick"}
    assert picks["ablate_selfattn", "equal_hours"].argv[2] == "2"  # 0.3 h each: two checkpoints by 0.6 h
    only = picks["train_full", "equal_hours"]  # 0.5 h each: one checkpoint by 0.6 h, which is the pick
    assert only.argv[0] == "copy" and only.argv[1].endswith("iter_000100.pt") and "copy" in only.line()
    # 0.7 h each: nothing by 0.6 h, so no pick and no score at equal hours
    assert ("ablate_cnn_histenc", "equal_hours") not in picks and ("ablate_cnn_histenc", "equal_samples") in picks
    assert not [s for s in steps if s.recipe == "ablate_cnn_histenc" and s.note.startswith("equal_hours")]


def scored_run(study, root, recipe, success=0.5):
    """A run folder with its curve, both picks (tiny checkpoints) and every score."""
    finish_training(root, recipe)
    write_curve(root, recipe, hours_per_100=0.3)
    (root / recipe / "validation" / "baselines.json").write_text(json.dumps({"zero-residual": {"success": 0.0, "survival": 0.2, "mpjpe_mm": 90.0, "heading_deg": 20.0}}))
    for pick in study.PICKS:
        torch.save({"config": {"run": {"num_envs": 256}, "ppo": {"steps_per_env": 24}}, "iteration": 600,
                    "history": {"perf/iteration_s": [[i, 3.6] for i in range(1, 601)]}, "averaged": {"iterations": [400, 500, 600]}},
                   root / recipe / f"pick_{pick}.pt")
        for score in study.SCORES:
            write_metrics(root / recipe / "score" / f"{pick}_{score}", success, 60.0, 0.5)


def write_metrics(folder, success, mpjpe, crouching, seeds=(2, 3, 4, 5)):
    folder.mkdir(parents=True)
    doc = {"policies": {"p": {"aggregate": {"success": success, "success_std": 0.02, "mpjpe_mm": mpjpe, "mpjpe_mm_std": 1.5},
                              "meta": {"seeds": list(seeds),
                                       "segment_kinds": {"all": {"crouching": {"segments": 7, "success": crouching}}}}}}}
    (folder / "metrics.json").write_text(json.dumps(doc))


def test_a_scored_run_is_recorded_released_and_outlives_its_run_folder(study, tmp_path):
    root, released = tmp_path / "study", tmp_path / "released"
    args = args_for(study, release_to=released)
    pace_all(study, root)
    scored_run(study, root, "train_full")
    steps = study.plan(root, args, [])
    assert [(s.recipe, s.kind) for s in steps] == [("train_full", "record"), ("ablate_selfattn", "train")]
    record = study.make_record(root, "train_full", args, 1.2, study.read_pace(root))
    assert record["picks"]["equal_hours"]["clean"]["success"] == 0.5 and record["picks"]["equal_samples"]["cost"]["window"] == "400-600"
    assert len(record["curve"]) == 6 and record["baselines"]["zero-residual"]["success"] == 0.0
    assert record["command"].startswith("python recipes/train_full.py --preset corpus_cpu --motions walks.json:train")
    (root / "train_full" / "study.json").write_text(json.dumps(record))
    rel = study.plan(root, args, [])[:2]
    assert [s.kind for s in rel] == ["release", "release"] and rel[0].argv[0].endswith("release.py")
    assert rel[1].argv == ("copy", str(root / "train_full" / "study.json"), str(released / "train_full" / "study.json"))
    # on a new machine the run folders are gone: the released record keeps the recipe done
    (released / "train_full").mkdir(parents=True)
    (released / "train_full" / "study.json").write_text(json.dumps(record))
    shutil.rmtree(root / "train_full")
    steps = study.plan(root, args, [])
    assert [(s.recipe, s.kind) for s in steps] == [("ablate_selfattn", "train")]
    records = study.read_records(root, args.recipes, released)
    assert list(records) == ["train_full"]  # the table so far (--dry-run prints it)
    table = study.study_table(study.collect(records))
    assert "| full model (`train_full`) | 50.0 ± 2.0 % / 60.0 ± 1.5 mm |" in table
    readme = study.release_readme(records, table, args.recipes)
    assert table in readme and "Still to come: `ablate_selfattn`" in readme and "- `train_full`: `python recipes/train_full.py" in readme


def test_a_released_pick_carries_the_studys_scores_on_its_card(study, tmp_path):
    from rgmt.evaluation.model_card import model_card, parse_card_notes

    args = args_for(study)
    pace_all(study, tmp_path)
    scored_run(study, tmp_path, "train_mlp_baseline", success=0.61)
    record = study.make_record(tmp_path, "train_mlp_baseline", args, 1.2, study.read_pace(tmp_path))
    assert record["picks"]["equal_samples"]["cost"]["checkpoints"] == 3
    notes = parse_card_notes(study.card_notes(record, 4))
    assert {"summary", "results", "evaluation"} <= set(notes)
    card = model_card("train_mlp_baseline", {"samples": 1, "train_hours": 0.1}, None, path="pretrained/ablations/train_mlp_baseline",
                      notes=notes)
    results = card[card.index("## Results"): card.index("## Use it")]
    assert "61.0 ± 2.0 % / 60.0 ± 1.5 mm" in results and "equal hours (1.20 h), 400-600" in results
    assert "Not evaluated." not in results and "**Evaluated outside the release recipe**" in card
    assert "`zero-residual` policy on the same walks" in results and "--seeds 4 --first-seed 2" in card


def test_the_curves_are_drawn_from_the_records_against_hours_at_each_recipes_pace(study, tmp_path):
    pytest.importorskip("matplotlib")
    args = args_for(study, recipes=["train_full", "train_mlp_baseline"])
    write_pace(tmp_path, {"train_full": 0.3, "train_mlp_baseline": 0.2})
    for recipe in args.recipes:
        scored_run(study, tmp_path, recipe)
    pace = study.read_pace(tmp_path)
    records = {r: study.make_record(tmp_path, r, args, 1.2, pace) for r in args.recipes}
    out = study.plot_curves(tmp_path, records)
    assert out == tmp_path / "curves.png" and out.stat().st_size > 10_000
    mlp = study.read_curve(tmp_path / "curves" / "train_mlp_baseline" / "curve.csv")
    assert [r["train_hours"] for r in mlp] == pytest.approx([0.2 * k for k in range(1, 7)])


def test_the_table_reads_the_scores(study, tmp_path):
    write_metrics(tmp_path / "clean", 0.7, 55.0, 2 / 7)
    write_metrics(tmp_path / "noise100", 0.6, 58.0, 0.0)
    clean, n100 = study._score(tmp_path / "clean"), study._score(tmp_path / "noise100")
    assert clean["success"] == 0.7 and clean["crouching_segments"] == 7
    cost = {"window": "1000-1500", "last_iteration": 1500, "samples_m": 9.2, "logged_hours": 2.0, "s_per_iteration": 3.6}
    rows = {"train_full": {"equal_samples": {"cost": cost, "clean": clean, "noise100": n100, "noise200": None}}}
    text = study.study_table(rows)
    # crouching: 2/7 of the segments on average over 4 seeds = 8 completions in 28 tries
    assert "| full model (`train_full`) | 70.0 ± 2.0 % / 55.0 ± 1.5 mm | 60.0 ± 2.0 % / 58.0 ± 1.5 mm | - | 8 of 28 |" in text
    assert "1000-1500 | 9.2 M | 1.50 (2.00) | 3.60 |" in text  # hours at the measured pace, the logged ones in brackets


def test_a_record_without_its_seed_count_keeps_the_crouching_share(study):
    legacy = {"success": 0.5, "success_std": 0.0, "mpjpe_mm": 60.0, "mpjpe_mm_std": 0.0, "crouching": 3 / 28, "crouching_segments": 7}
    assert study._crouch(legacy) == "10.7 % of 7"
    assert study._crouch({**legacy, "seeds": 4}) == "3 of 28"
    assert study._crouch({**legacy, "crouching": None}) == "-"


def test_pick_cost_comes_from_the_averaged_checkpoint(study, tmp_path):
    ckpt = {"config": {"run": {"num_envs": 256}, "ppo": {"steps_per_env": 24}}, "iteration": 600,
            "history": {"perf/iteration_s": [[i, 3.6] for i in range(1, 601)]}, "averaged": {"iterations": [400, 500, 600]}}
    torch.save(ckpt, tmp_path / "pick.pt")
    cost = study._pick_cost(tmp_path / "pick.pt")
    assert cost["window"] == "400-600" and cost["samples_m"] == pytest.approx(600 * 6144 / 1e6)
    assert cost["logged_hours"] == pytest.approx(0.6) and cost["last_iteration"] == 600


def test_a_budget_below_one_window_is_a_user_error(study, tmp_path):
    with pytest.raises(FlagValueError, match="--iterations"):
        study.main(["--root", str(tmp_path), "--motions", "a.csv", "--validation", "b.csv", "--iterations", "300"])
    assert study.main(["--root", str(tmp_path), "--motions", "a.csv", "--validation", "b.csv", "--dry-run"]) == 0


@pytest.mark.slow
def test_the_study_runs_end_to_end_at_smoke_scale(tmp_path):
    """Two recipes, two iterations each, through training, validation, picks, scores and the table (about a minute)."""
    import subprocess
    import sys

    from tests.conftest import SHARED_MOTIONS

    shared = SHARED_MOTIONS.parent
    if not (shared / "lafan1_g1").is_dir():
        pytest.skip(f"LAFAN1 motions not available: {shared / 'lafan1_g1'}")
    root = tmp_path / "study"
    cmd = [sys.executable, str(RECIPES / "ablation_study.py"), "--root", str(root),
           "--motions", str(shared / "lafan1_g1" / "walk1_subject1.csv") + "[0:600]",
           "--validation", str(shared / "lafan1_g1" / "walk2_subject3.csv") + "[0:300]",
           "--preset", "smoke", "--iterations", "2", "--every", "1", "--window", "2", "--score-seeds", "1",
           "--recipes", "train_full", "train_mlp_baseline", "--release-to", str(tmp_path / "released"),
           "--", "--run.logger", "csv", "--run.progress", "false"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    table = (root / "table.md").read_text()
    assert "full model (`train_full`)" in table and "At equal training hours" in table
    assert (root / "curves.png").is_file() and (root / "cost.json").is_file()
    assert all((tmp_path / "released" / r / "study.json").is_file() for r in ("train_full", "train_mlp_baseline"))
    readme = (tmp_path / "released" / "README.md").read_text()
    assert table in readme and "python recipes/train_mlp_baseline.py" in readme
    from rgmt.evaluation import load_checkpoint_policy

    for recipe in ("train_full", "train_mlp_baseline"):
        policy = tmp_path / "released" / recipe / "policy.pt"
        assert policy.stat().st_size < 2e6 and load_checkpoint_policy(policy).actor is not None
    sep = cmd.index("--")
    again = subprocess.run([*cmd[:sep], "--dry-run", *cmd[sep:]], capture_output=True, text=True, timeout=300)
    assert "nothing left to run" in again.stdout
