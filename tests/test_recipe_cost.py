"""benchmarks/recipe_cost.py: every recipe timed in one process, each run with its own config.
No timing is asserted, only what the figures are of."""

from __future__ import annotations

import json
import math

import pytest

from rgmt.errors import FlagValueError
from tests.scripts import REPO, load_script


@pytest.fixture(scope="module")
def cost():
    return load_script(REPO / "benchmarks" / "recipe_cost.py", "rgmt_bench_recipe_cost")


def test_every_recipe_is_timed_and_compared_with_the_first(cost, tmp_path):
    out = tmp_path / "cost.json"
    doc = cost.main(["--recipes", "train_full", "train_mlp_baseline", "--iterations", "1", "--out", str(out),
                     "--preset", "smoke", "--run.torch_threads", "1", "--env.num_threads", "1"])
    assert json.loads(out.read_text()) == doc
    rows = doc["recipes"]
    assert list(rows) == ["train_full", "train_mlp_baseline"] and doc["meta"]["first"] == "train_full"
    assert rows["train_full"]["ratio_to_first"] == 1.0
    for row in rows.values():
        assert math.isfinite(row["s_per_iteration"]) and row["s_per_iteration"] > 0 and row["timed_iterations"] == 1
        assert row["s_per_iteration"] == pytest.approx(row["collect_s"] + row["learn_s"])
        assert row["samples_per_iteration"] == 4 * 8  # the smoke preset: 4 envs x 8 steps
    assert rows["train_mlp_baseline"]["ratio_to_first"] == pytest.approx(
        rows["train_mlp_baseline"]["s_per_iteration"] / rows["train_full"]["s_per_iteration"])


def test_a_run_keeps_its_config_and_a_folder_without_one_is_named(cost, smoke_checkpoint, tmp_path):
    run = smoke_checkpoint.parent.parent
    with pytest.raises(FlagValueError, match="--ppo.lr"):  # timing another config than the run trained with
        cost.main(["--runs", str(run), "--ppo.lr", "0.1"])
    with pytest.raises(FlagValueError, match=f"{tmp_path}.*no config.json"):
        cost.main(["--runs", str(tmp_path)])
    with pytest.raises(FlagValueError, match="no recipe"):
        cost.main(["--recipes", "train_fast"])
