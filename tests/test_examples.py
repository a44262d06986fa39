"""The examples in examples/ run a few tiny PPO iterations (they are user-facing code: keep them working)."""

from __future__ import annotations

import math

import pytest
import torch

from tests.scripts import EXAMPLES, load_script


def load(name: str):
    return load_script(EXAMPLES / f"{name}.py", f"rgmt_example_{name}")


TINY = ["--num-envs", "4", "--iterations", "2", "--epochs", "1", "--minibatches", "2"]


@pytest.mark.parametrize(
    "name,extra",
    [("torchrl_ppo", ["--steps", "8", "--n-embd", "32"]), ("cleanrl_ppo", ["--steps", "8", "--hidden", "32"])],
)
def test_example_trains_a_few_iterations(name, extra, monkeypatch):
    module = load(name)
    torch.set_num_threads(1)
    steps = []
    real_step = torch.optim.Adam.step

    def counting_step(self, *a, **k):  # the loop really optimises: one step per minibatch and epoch
        steps.append(1)
        return real_step(self, *a, **k)

    monkeypatch.setattr(torch.optim.Adam, "step", counting_step)
    rewards = module.main(TINY + extra)
    assert len(rewards) == 2 and all(math.isfinite(r) for r in rewards)
    assert len(steps) == 2 * 1 * 2
