"""Episode start sampling: uniform over time, and adaptive to per-bin failures."""

import torch

from rgmt.envs.sampling import AdaptiveStartSampler, UniformStartSampler
from tests.test_env import stand_clip
from rgmt.motion import MotionLibrary


def library():
    return MotionLibrary.from_clips([stand_clip(4.0, name="a"), stand_clip(2.0, name="b")])  # 201 + 101 frames


def test_adaptive_starts_uniform_over_time_without_failures():
    s = AdaptiveStartSampler(library(), bin_s=1.0, uniform_ratio=0.1)
    assert s.num_bins == 5 + 3
    p = s.probabilities()
    assert torch.allclose(p.sum(), torch.tensor(1.0))
    clip, frame = s.sample(20000, generator=torch.Generator().manual_seed(0))
    assert abs((clip == 1).float().mean().item() - 101 / 302) < 0.02
    assert (frame[clip == 1] <= 100).all() and (frame[clip == 0] <= 200).all()


def test_failures_concentrate_starts_on_and_before_the_failing_bin():
    s = AdaptiveStartSampler(library(), bin_s=1.0, uniform_ratio=0.1, alpha=0.5, kernel_size=2, kernel_decay=0.5)
    clip = torch.zeros(50, dtype=torch.long)
    frame = torch.full((50,), 160)  # bin 3 of clip a
    s.update(clip, frame, torch.ones(50, dtype=torch.bool))
    p = s.probabilities()
    assert p.argmax().item() == 3
    assert p[2] > p[4] and p[2] > p[0]  # the kernel spreads onto the preceding bin only
    assert (p[5:] > 0).all() and torch.isclose(p[5], p[6])  # clip b keeps its uniform (time) share
    c, f = s.sample(4000, generator=torch.Generator().manual_seed(1))
    share = ((c == 0) & (f >= 150) & (f < 200)).float().mean().item()
    assert share > 0.5
    # successes pull the rate back down
    for _ in range(20):
        s.update(clip, frame, torch.zeros(50, dtype=torch.bool))
    assert s.failure_rate[3] < 0.01


def test_uniform_sampler_has_no_state():
    s = UniformStartSampler(library())
    s.update(torch.tensor([0]), torch.tensor([0]), torch.tensor([True]))
    assert s.state_dict() == {}
