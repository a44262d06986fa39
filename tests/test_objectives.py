"""PPO objective: the KL the adaptive schedule reads comes from the loss's own forward pass."""

import torch

from rgmt.objectives import measure_kl
from rgmt.training import Trainer, TrainConfig, parse_config


def _trainer(tmp_path):
    cfg, _ = parse_config(["--preset", "smoke", "--run.logger", "none", "--run.progress", "false",
                           "--run.evaluate", "false", "--run-dir", str(tmp_path)], TrainConfig())
    return Trainer(cfg, quiet=True)


def test_loss_reports_the_exact_kl_of_the_collected_batch(tmp_path):
    torch.manual_seed(0)
    tr = _trainer(tmp_path)
    batch = next(iter(tr.collector))
    with torch.no_grad():
        tr.gae(batch)
    flat = batch.reshape(-1)
    assert float(tr.loss(flat)["kl"]) < 1e-10  # nothing changed since collection
    with torch.no_grad():  # move the policy: mean and std
        for p in tr.actor.parameters():
            p.add_(0.05 * torch.randn_like(p))
    expected = measure_kl(tr.actor, flat, flat.numel())
    got = float(tr.loss(flat)["kl"])
    assert expected > 1e-4
    assert abs(got - expected) < 1e-6 * max(1.0, expected)
    tr.collector.shutdown()
