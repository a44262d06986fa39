"""recipes/long_run.py: a run kept resumable from the repository, on a machine that lost its run folder."""

from __future__ import annotations

import json
import shutil

import pytest

from tests.scripts import REPO, load_script


@pytest.fixture()
def long_run():
    return load_script(REPO / "recipes" / "long_run.py", "recipe_long_run")


def _plan(folder, run_dir, start=("--preset", "smoke")):
    folder.mkdir(parents=True, exist_ok=True)
    plan = {"recipe": "recipes/train_full.py", "start": list(start), "run_dir": str(run_dir), "max_resume_mb": 10,
            "validation": {"every": 1, "sets": [{"name": "walk", "motions": ["x.csv"], "seeds": 1}]}}
    (folder / "plan.json").write_text(json.dumps(plan))
    return plan


def test_start_resume_from_the_machine_then_from_the_repo(long_run, smoke_checkpoint, tmp_path, capsys):
    folder, run = tmp_path / "repo" / "training", tmp_path / "runs" / "r"
    _plan(folder, run)
    argv = ["run", str(folder), "--dry-run", "--", "--run.torch_threads", "1", "--ppo.lr", "1"]
    # nothing anywhere: a start with the plan's flags and every flag given
    assert long_run.main(argv) == 0
    line = capsys.readouterr().out.strip()
    assert "--preset smoke" in line and f"--run-dir {run}" in line and "--ppo.lr 1" in line and "--resume" not in line
    # the machine has the run: resume from its last.pt, with only the flags a resume accepts
    (run / "checkpoints").mkdir(parents=True)
    shutil.copy(smoke_checkpoint, run / "checkpoints" / "last.pt")
    assert long_run.main(argv) == 0
    line = capsys.readouterr().out.strip()
    assert f"--resume {run / 'checkpoints' / 'last.pt'}" in line and "--run.torch_threads 1" in line and "--ppo.lr" not in line
    # saved into the repo, with the validation records; then the machine loses the run folder
    (run / "validation" / "walk").mkdir(parents=True)
    (run / "validation" / "walk" / "curve.csv").write_text("iteration,samples\n1,32\n")
    assert long_run.main(["save", str(folder)]) == 0
    state = json.loads((folder / "state.json").read_text())
    assert state["iteration"] == 2 and state["samples"] == 64 and len(state["sha256"]) == 64
    assert (folder / "validation" / "walk" / "curve.csv").is_file()
    # the committed file holds no history (it would outgrow the limit); history.npz does
    import torch

    saved, original = torch.load(folder / "resume.pt", weights_only=False), torch.load(smoke_checkpoint, weights_only=False)
    assert "history" not in saved and torch.equal(saved["actor"][next(iter(saved["actor"]))], original["actor"][next(iter(original["actor"]))])
    shutil.rmtree(run)
    assert long_run.main(argv) == 0
    assert f"--resume {run / 'checkpoints' / 'from_repository.pt'} --run-dir {run}" in capsys.readouterr().out
    whole = torch.load(long_run.materialise(folder, run), weights_only=False)
    assert set(whole["history"]) == set(original["history"])
    for key, rows in original["history"].items():
        assert [s for s, _ in whole["history"][key]] == [s for s, _ in rows]
        assert [v for _, v in whole["history"][key]] == pytest.approx([v for _, v in rows], rel=1e-6)
    assert long_run.restore_records(folder, run) == ["walk"]
    assert (run / "validation" / "walk" / "curve.csv").read_text().endswith("1,32\n")


def test_amend_records_a_change_of_method_that_every_later_resume_passes_on(long_run, smoke_checkpoint, tmp_path, capsys):
    folder, run = tmp_path / "repo" / "training", tmp_path / "runs" / "r"
    _plan(folder, run)
    with pytest.raises(SystemExit, match="not started"):
        long_run.main(["amend", str(folder), "--why", "x", "--", "--env.reward.recovery_height_weight", "1"])
    (run / "checkpoints").mkdir(parents=True)
    shutil.copy(smoke_checkpoint, run / "checkpoints" / "last.pt")
    with pytest.raises(SystemExit, match="--why"):
        long_run.main(["amend", str(folder), "--", "--env.reward.recovery_height_weight", "1"])
    with pytest.raises(SystemExit, match="--run.num_envs cannot change"):
        long_run.main(["amend", str(folder), "--why", "x", "--", "--run.num_envs", "8"])
    assert long_run.main(["amend", str(folder), "--why", "get-up flat", "--", "--env.reward.recovery_height_weight", "1"]) == 0
    assert long_run.main(["amend", str(folder), "--why", "more falls", "--", "--env.fall_recovery.probability", "0.3"]) == 0
    plan = json.loads((folder / "plan.json").read_text())
    assert [(a["iteration"], a["why"]) for a in plan["amendments"]] == [(2, "get-up flat"), (2, "more falls")]
    capsys.readouterr()
    assert long_run.main(["run", str(folder), "--dry-run", "--", "--run.torch_threads", "1"]) == 0
    line = capsys.readouterr().out.strip()
    assert line.endswith("--amend --env.reward.recovery_height_weight 1 --env.fall_recovery.probability 0.3 --run.torch_threads 1")


def test_save_refuses_a_resume_file_over_the_plans_limit(long_run, smoke_checkpoint, tmp_path):
    folder, run = tmp_path / "training", tmp_path / "run"
    plan = _plan(folder, run)
    plan["max_resume_mb"] = 0.001
    (folder / "plan.json").write_text(json.dumps(plan))
    (run / "checkpoints").mkdir(parents=True)
    shutil.copy(smoke_checkpoint, run / "checkpoints" / "last.pt")
    with pytest.raises(SystemExit, match="over the plan's max_resume_mb"):
        long_run.main(["save", str(folder)])
    assert not (folder / "resume.pt").exists() and not list(folder.glob("*.tmp"))
    with pytest.raises(SystemExit, match="no plan.json"):
        long_run.main(["status", str(tmp_path)])


def test_the_general_trackers_plan_is_a_valid_recipe_command(long_run):
    """The committed plan parses as the recipe's flags (a typo would only show on a new machine)."""
    from rgmt.training import TrainConfig
    from rgmt.training.config import parse_config

    plan = long_run.load_plan(REPO / "pretrained" / "g1_general_lafan1" / "training")
    cfg, _ = parse_config(plan["start"], TrainConfig())
    assert cfg.env.fall_recovery.probability == 0.15 and cfg.env.domain_randomization.enabled
    assert cfg.env.physics_delay_steps == (0, 4) and cfg.env.domain_randomization.armature_scale == (0.0, 1.5)
    assert {s["name"] for s in plan["validation"]["sets"]} == {"walk", "other", "get_up", "walk_latency_10ms", "suite"}


def test_the_suite_runs_once_per_checkpoint_it_has_no_result_for(long_run, smoke_checkpoint, tmp_path):
    run = smoke_checkpoint.parent.parent  # iter_000001.pt, iter_000002.pt
    entry = {"name": "suite", "motions": ["m.csv"], "every": 1, "suite": True, "args": ["--peer", "twist2"]}
    argvs = long_run.suite_argvs(entry, run)
    assert [a[a.index("--checkpoint") + 1].rsplit("/", 1)[-1] for a in argvs] == ["iter_000001.pt", "iter_000002.pt"]
    assert all("--quick" in a and a[a.index("--peer") + 1] == "twist2" for a in argvs)
    done = run / "validation" / "suite" / "iter_000001"
    done.mkdir(parents=True)
    (done / "robustness.json").write_text("{}")
    try:
        assert len(long_run.suite_argvs(entry, run)) == 1
    finally:
        import shutil

        shutil.rmtree(run / "validation")
