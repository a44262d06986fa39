"""benchmarks/validation_curve.py: checkpoints of a run on held-out motions, against samples and hours."""

from __future__ import annotations

import json

import pytest

from tests.scripts import REPO, load_script
from tests.test_motion_selection import _csv


def test_curve_rows_costs_and_incremental_reruns(smoke_checkpoint, tmp_path, monkeypatch):
    mod = load_script(REPO / "benchmarks" / "validation_curve.py", "bench_validation_curve")
    run = smoke_checkpoint.parent.parent  # the smoke run: iter_000001.pt, iter_000002.pt
    clip = _csv(tmp_path / "held_out.csv", T=45)
    out = tmp_path / "val"
    argv = ["--run", str(run), "--motions", str(clip), "--every", "1", "--seeds", "1", "--segment-s", "0.6", "--out", str(out)]
    assert mod.main(argv) == 0
    rows = mod.read_curve(out / "curve.csv")
    assert [r["iteration"] for r in rows] == [1, 2]
    assert [r["samples"] for r in rows] == [32, 64]  # smoke preset: 4 envs x 8 steps per iteration
    assert 0 < rows[0]["train_hours"] < rows[1]["train_hours"]
    assert all(0.0 <= r["success"] <= 1.0 and r["mpjpe_mm"] > 0 for r in rows)
    assert all(r["upright_success"] == r["success"] for r in rows)  # a standing clip: every segment upright
    assert all(r["crouching_success"] != r["crouching_success"] for r in rows)  # none crouching: NaN
    # each row carries its n (segments x seeds) and a 95 % interval around its share
    assert all(r["n"] >= 1 and r["success_ci95_lo"] <= r["success"] <= r["success_ci95_hi"] for r in rows)
    assert set(json.loads((out / "baselines.json").read_text())) == {"zero-residual"}
    assert (out / "curve.png").stat().st_size > 0

    # a rerun evaluates nothing that is already in curve.csv
    calls = []
    monkeypatch.setattr("rgmt.evaluation.evaluate", lambda *a, **k: calls.append(a) or (_ for _ in ()).throw(AssertionError))
    assert mod.main(argv) == 0 and calls == []
    assert mod.main(["--plot", str(out / "curve.csv"), "--out", str(tmp_path / "again.png")]) == 0
    assert (tmp_path / "again.png").is_file()

    # the same folder refuses rows measured on another protocol: other seeds, other clips
    with pytest.raises(SystemExit, match="seeds: saved 1, now 2"):
        mod.main([*argv[:7], "2", *argv[8:]])
    other = _csv(tmp_path / "other.csv", T=45)
    with pytest.raises(SystemExit, match="clips only now"):
        mod.main(["--run", str(run), "--motions", str(clip), str(other), *argv[4:]])
    assert [r["iteration"] for r in mod.read_curve(out / "curve.csv")] == [1, 2]
    # nor rows measured under a perturbation; that curve goes to its own folder
    monkeypatch.undo()
    with pytest.raises(SystemExit, match="perturbation: saved None, now 'combined'"):
        mod.main([*argv, "--perturb", "combined"])
    hard = tmp_path / "val_combined"
    assert mod.main([*argv[:-1], str(hard), "--perturb", "combined"]) == 0
    assert json.loads((hard / "protocol.json").read_text())["perturbation"] == "combined"
    assert len(mod.read_curve(hard / "curve.csv")) == 2
    with pytest.raises(SystemExit, match="no perturbation family 'wind'"):
        mod.main([*argv[:-1], str(tmp_path / "x"), "--perturb", "wind"])



def test_termination_causes_counts_what_ended_the_episodes(smoke_checkpoint, tmp_path, capsys):
    """benchmarks/termination_causes.py: the causes it counts add up to the terminations it reports."""
    from rgmt.envs.config import ResetConfig
    from rgmt.motion.library import MotionLibrary

    mod = load_script(REPO / "benchmarks" / "termination_causes.py", "bench_termination_causes")
    assert set(mod.NOISE_FIELDS) <= set(vars(ResetConfig()))  # --start-noise scales real fields
    library = MotionLibrary.bundled().save(tmp_path / "bundled.pt")
    argv = ["--checkpoint", str(smoke_checkpoint), "--motions", str(library), "--num-envs", "8", "--steps", "80",
            "--start-noise", "0", "--deterministic"]
    assert mod.main(argv) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    total = int(lines[0].split(": ")[1].split(" terminations")[0])
    assert "start noise x0, mean actions" in lines[0] and total > 0
    assert sum(int(line.split()[1]) for line in lines[1:]) == total


def test_curves_run_on_clean_commands_whatever_the_run_trained_with(smoke_checkpoint, tmp_path, monkeypatch):
    """A run trained under command noise is validated on clean commands, as one trained without it;
    a curve from before that was recorded is taken as clean only for a run trained without noise."""
    import rgmt.evaluation

    mod = load_script(REPO / "benchmarks" / "validation_curve.py", "bench_validation_curve")
    run = smoke_checkpoint.parent.parent
    clip = _csv(tmp_path / "held_out.csv", T=45)
    seen, real = [], rgmt.evaluation.evaluate
    monkeypatch.setattr("rgmt.evaluation.evaluate", lambda pol, lib, env, tr, cfg, **k: seen.append(cfg.command_noise_level) or real(pol, lib, env, tr, cfg, **k))
    out = tmp_path / "val"
    assert mod.main(["--run", str(run), "--motions", str(clip), "--every", "2", "--seeds", "1", "--segment-s", "0.6", "--out", str(out)]) == 0
    assert seen[0] == 0.0 and json.loads((out / "protocol.json").read_text())["commands"] == mod.CLEAN

    old = {k: v for k, v in json.loads((out / "protocol.json").read_text()).items() if k != "commands"}
    path = tmp_path / "old.json"
    path.write_text(json.dumps(old))
    current = {**old, "commands": mod.CLEAN}
    with pytest.raises(SystemExit, match="commands: saved None, now 'clean'"):
        mod.check_protocol(path, current, True, trained_command_noise=1.0)
    mod.check_protocol(path, current, True, trained_command_noise=0.0)  # measured clean anyway: recorded as such
    assert json.loads(path.read_text())["commands"] == mod.CLEAN
    # rows measured before keyed streams (one generator per batch) do not extend under them
    batch = tmp_path / "batch.json"
    batch.write_text(json.dumps({k: v for k, v in current.items() if k != "streams"}))
    with pytest.raises(SystemExit, match="streams: saved 'batch', now 'segment'"):
        mod.check_protocol(batch, current, True)


def mod_segments(clip):
    from rgmt.evaluation.rollout import plan_segments
    from rgmt.motion.library import MotionLibrary

    return plan_segments(MotionLibrary.from_paths([clip]), 0.6)


def test_get_up_curve_rows_baseline_and_its_own_protocol(smoke_checkpoint, tmp_path):
    """--get-up: the fallen-start test at every checkpoint, with the zero-residual floor, into a
    folder that a tracking curve cannot share."""
    mod = load_script(REPO / "benchmarks" / "validation_curve.py", "bench_validation_curve")
    run = smoke_checkpoint.parent.parent
    clip = _csv(tmp_path / "held_out.csv", T=90)
    out = tmp_path / "get_up"
    argv = ["--run", str(run), "--motions", str(clip), "--every", "1", "--seeds", "2", "--segment-s", "0.6", "--out", str(out), "--get-up"]
    assert mod.main(argv) == 0
    rows = mod.read_curve(out / "curve.csv")
    assert [r["iteration"] for r in rows] == [1, 2]
    starts = 2 * len(mod_segments(clip))  # every segment start, 2 seeds
    assert all(0.0 <= r["got_up"] <= 1.0 and abs(r["got_up"] * starts - round(r["got_up"] * starts)) < 1e-9 for r in rows)
    assert all(r["time_to_get_up_s"] != r["time_to_get_up_s"] or 0.0 < r["time_to_get_up_s"] <= 3.0 for r in rows)
    assert all(r["n"] == starts and r["got_up_ci95_lo"] <= r["got_up"] <= r["got_up_ci95_hi"] for r in rows)
    floor = json.loads((out / "baselines.json").read_text())["zero-residual"]
    assert 0.0 <= floor["got_up"] <= 1.0
    assert json.loads((out / "protocol.json").read_text())["test"] == "get_up"
    assert (out / "curve.png").stat().st_size > 0
    with pytest.raises(SystemExit, match="another protocol"):  # a tracking curve is refused in its folder
        mod.main(argv[:-1])
    with pytest.raises(SystemExit):
        mod.main([*argv, "--peer", "twist2"])
    # a checkpoint as a baseline: evaluated once beside the floor
    assert mod.main([*argv, "--baseline", f"start={smoke_checkpoint}"]) == 0
    assert set(json.loads((out / "baselines.json").read_text())) == {"zero-residual", "start"}
    with pytest.raises(SystemExit, match="give NAME=CHECKPOINT"):
        mod.main([*argv, "--baseline", str(smoke_checkpoint)])
