"""Checkpoint averaging (rgmt.training.averaging, recipes/average_checkpoints.py)."""

from __future__ import annotations

import json

import pytest
import torch

from tests.scripts import RECIPES, load_script


def test_average_state_means_weights_and_keeps_the_newest_statistics():
    from rgmt.training.averaging import average_state

    def state(w, mean, count):
        return {"net.weight": torch.tensor([w, 2 * w]), "norm.mean": torch.tensor([mean]), "norm.var": torch.tensor([mean + 1]),
                "norm.count": torch.tensor(count, dtype=torch.float64), "steps": torch.tensor(int(count))}

    out = average_state([state(1.0, 0.0, 10.0), state(2.0, 5.0, 20.0), state(6.0, 7.0, 30.0)])
    assert torch.allclose(out["net.weight"], torch.tensor([3.0, 6.0]))
    assert out["net.weight"].dtype == torch.float32
    # the normaliser's running statistics and integer tensors are the newest's, not averaged
    assert out["norm.mean"].item() == 7.0 and out["norm.var"].item() == 8.0 and out["norm.count"].item() == 30.0
    assert out["steps"].item() == 30


def test_running_statistics_are_the_actors_normaliser_buffers(smoke_checkpoint):
    from rgmt.evaluation import load_checkpoint_policy
    from rgmt.training.averaging import running_statistics

    actor = load_checkpoint_policy(smoke_checkpoint).actor
    state = actor.state_dict()
    found = running_statistics(state)
    buffers = {k for k, _ in actor.named_buffers() if k in state}  # persistent ones (not e.g. a positional table)
    assert found and found <= buffers
    # every floating-point buffer of the actor is a running statistic; the parameters are not
    assert {k for k in buffers if state[k].is_floating_point()} == found
    assert not found & {k for k, _ in actor.named_parameters()}


def test_averaged_checkpoint_loads_evaluates_and_records_its_sources(smoke_checkpoint, tmp_path):
    from rgmt.evaluation import load_checkpoint_policy
    from rgmt.training import Trainer
    from rgmt.training.averaging import running_statistics
    from rgmt.training.checkpoint import training_cost

    first, second = smoke_checkpoint.with_name("iter_000001.pt"), smoke_checkpoint.with_name("iter_000002.pt")
    out = tmp_path / "avg.pt"
    recipe = load_script(RECIPES / "average_checkpoints.py", "recipe_average_checkpoints")
    assert recipe.main([str(second), str(first), "--out", str(out)]) == 0  # any order
    a, b, avg = (torch.load(p, weights_only=False) for p in (first, second, out))
    stats = running_statistics(b["actor"])
    for k, v in avg["actor"].items():
        want = b["actor"][k] if k in stats or not v.is_floating_point() else (a["actor"][k] + b["actor"][k]) / 2
        assert torch.allclose(v, want, atol=1e-7), k
    assert any(not torch.equal(avg["actor"][k], b["actor"][k]) for k in avg["actor"] if k not in stats)
    assert avg["iteration"] == 2 and avg["config"] == b["config"] and training_cost(avg) == training_cost(b)
    assert avg["averaged"]["iterations"] == [1, 2]
    assert [c["path"] for c in avg["averaged"]["checkpoints"]] == [str(first), str(second)]
    # it loads where a checkpoint does, and a release records where its weights came from
    policy = load_checkpoint_policy(out)
    assert all(torch.equal(policy.actor.state_dict()[k], v) for k, v in avg["actor"].items())
    assert policy.label.endswith("@mean(1-2)") and load_checkpoint_policy(second).label.endswith("@2")  # names in tables
    release = load_script(RECIPES / "release.py", "recipe_release")
    provenance = release.slim_checkpoint(out, tmp_path / "policy.pt")
    assert provenance["averaged"]["iterations"] == [1, 2] and provenance["samples"] == training_cost(b)[0]
    assert load_checkpoint_policy(tmp_path / "policy.pt").label.endswith("@mean(1-2)")
    json.dumps(provenance)
    # ...but it holds no training state to resume
    with pytest.raises(ValueError, match="averaged.*cannot be resumed"):
        Trainer(None, resume=out, quiet=True)


def test_averaging_refuses_what_is_not_one_policy(smoke_checkpoint, smoke_checkpoint_orientation, tmp_path):
    from rgmt.training.averaging import average_checkpoints

    first = smoke_checkpoint.with_name("iter_000001.pt")
    with pytest.raises(ValueError, match="at least two"):
        average_checkpoints([first])
    with pytest.raises(ValueError, match="same number of samples"):
        average_checkpoints([first, first])
    with pytest.raises(ValueError, match="other transforms config"):  # another observation layout
        average_checkpoints([first, smoke_checkpoint_orientation])
    wider = torch.load(smoke_checkpoint, weights_only=False)
    wider["config"]["model"]["n_embd"] *= 2
    torch.save(wider, tmp_path / "wider.pt")
    with pytest.raises(ValueError, match="other model config"):
        average_checkpoints([first, tmp_path / "wider.pt"])


def test_best_window_is_the_best_mean_of_evenly_spaced_checkpoints():
    from rgmt.training.averaging import best_window

    def curve(pairs):
        return [{"iteration": it, "success": s} for it, s in pairs]

    rows = curve([(100, 0.1), (200, 0.9), (300, 0.2), (400, 0.6), (500, 0.6), (600, 0.5)])
    assert best_window(rows, 2) == [400, 500]  # 0.6 beats 0.55 and 0.5; one high checkpoint is not a window
    assert best_window(rows, 3) == [400, 500, 600]  # 0.567 against 0.4, 0.567: of equal means the later
    assert best_window(list(reversed(rows)), 2) == [400, 500]  # rows in any order
    # a window across a missing checkpoint is not consecutive, nor one with an unmeasured row
    gap = curve([(100, 0.5), (200, 0.5), (400, 1.0), (500, 1.0), (600, float("nan")), (700, 1.0)])
    assert best_window(gap, 2) == [400, 500]
    with pytest.raises(ValueError, match="no 3 evenly spaced"):
        best_window(gap, 3)
    with pytest.raises(ValueError, match="at least two"):
        best_window(rows, 1)


def test_two_curves_choose_on_their_mean():
    from rgmt.training.averaging import best_window, mean_curve

    nominal = [{"iteration": it, "success": s} for it, s in ((100, 0.9), (200, 0.9), (300, 0.5), (400, 0.5))]
    perturbed = [{"iteration": it, "success": s} for it, s in ((100, 0.0), (200, 0.1), (300, 0.6), (400, 0.6), (500, 1.0))]
    both = mean_curve([nominal, perturbed])
    assert [r["iteration"] for r in both] == [100, 200, 300, 400]  # only where both were measured
    assert both[0]["success"] == pytest.approx(0.45) and both[3]["success"] == pytest.approx(0.55)
    assert best_window(nominal, 2) == [100, 200] and best_window(both, 2) == [300, 400]


def test_average_recipe_chooses_its_window_on_the_validation_curve(smoke_checkpoint, tmp_path):
    from rgmt.training.averaging import average_checkpoints

    run = smoke_checkpoint.parent.parent
    curve = tmp_path / "curve.csv"
    curve.write_text("iteration,samples,success,upright_success\n1,10,0.5,\n2,20,0.25,\n")
    recipe = load_script(RECIPES / "average_checkpoints.py", "recipe_average_checkpoints")
    out = tmp_path / "avg.pt"
    assert recipe.main(["--best-window", "2", "--run", str(run), "--curve", str(curve), "--out", str(out)]) == 0
    avg = torch.load(out, weights_only=False)
    want = average_checkpoints([run / "checkpoints" / "iter_000001.pt", run / "checkpoints" / "iter_000002.pt"])
    assert avg["averaged"]["iterations"] == [1, 2]
    assert all(torch.equal(avg["actor"][k], v) for k, v in want["actor"].items())
    hard = tmp_path / "hard.csv"
    hard.write_text("iteration,samples,success\n1,10,0.0\n2,20,0.5\n")
    assert recipe.main(["--best-window", "2", "--run", str(run), "--curve", str(curve), "--curve", str(hard), "--out", str(out)]) == 0
    for bad in (["--best-window", "3", "--run", str(run), "--curve", str(curve)],  # longer than the curve
                ["--best-window", "2", "--run", str(run)],  # the run has no curve of its own
                ["--best-window", "2", "--curve", str(curve)],  # no run to take checkpoints from
                [str(run / "checkpoints" / "iter_000001.pt"), str(run / "checkpoints" / "iter_000002.pt")]):  # no --out
        with pytest.raises(SystemExit):
            recipe.main(bad)
