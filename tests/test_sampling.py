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
    s.update(s.bin_clip, s.bin_first, torch.zeros(s.num_bins, dtype=torch.bool))  # every bin once, no failure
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


def test_kernel_smoothing_stays_within_each_clip():
    """smoothed[b] = sum_k kernel[k] * rate[b + k] over bins of b's own clip, mixed with the time shares."""
    s = AdaptiveStartSampler(library(), bin_s=1.0, uniform_ratio=0.2, alpha=0.5, kernel_size=3, kernel_decay=0.5)
    s.update(s.bin_clip, s.bin_first, torch.zeros(s.num_bins, dtype=torch.bool))
    s.update(torch.tensor([1, 0]), torch.tensor([0, 0]), torch.ones(2, dtype=torch.bool))  # clip b's first bin, clip a's first
    rate = s.rates()
    expected = torch.zeros(s.num_bins)
    for b in range(s.num_bins):
        for k, w in enumerate((1.0, 0.5, 0.25)):
            if b + k < s.num_bins and s.bin_clip[b + k] == s.bin_clip[b]:
                expected[b] += w * rate[b + k]
    expected = 0.2 * s.time_share + 0.8 * expected / expected.sum()
    assert torch.allclose(s.probabilities(), expected, atol=1e-7)
    # clip a's last bin never failed and gets nothing from clip b's first bin, which did
    assert rate[4] == 0 and rate[5] > 0 and torch.isclose(s.probabilities()[4], 0.2 * s.time_share[4])


def test_rates_do_not_depend_on_how_often_a_bin_was_drawn():
    """A bin drawn 200 times and one drawn once, both always failing, are equally hard: with
    BeyondMimic's small alpha the raw EMA would weigh the first 150x more (a rich-get-richer loop)."""
    s = AdaptiveStartSampler(library(), bin_s=1.0, uniform_ratio=0.0, alpha=0.001, kernel_size=1)
    fail = torch.ones(200, dtype=torch.bool)
    s.update(torch.zeros(200, dtype=torch.long), torch.full((200,), 10), fail)  # bin 0, 200 failures
    s.update(torch.tensor([1]), torch.tensor([10]), torch.tensor([True]))  # bin 5 (clip b), one failure
    s.update(torch.tensor([0]), torch.tensor([60]), torch.tensor([False]))  # bin 1, one success
    r = s.rates()
    assert torch.allclose(r[[0, 5]], torch.ones(2)) and r[1] == 0
    assert torch.allclose(r[[2, 3, 4, 6, 7]], torch.full((5,), 2 / 3))  # never seen: the mean of the seen bins
    p = s.probabilities()
    assert torch.isclose(p[0], p[5]) and p[1] == 0
    assert s.failure_rate[0] / s.failure_rate[5] > 150  # what the undivided EMA would have weighed


def test_stats_tell_a_uniform_sampler_from_an_adapted_one():
    s = AdaptiveStartSampler(library(), bin_s=1.0, uniform_ratio=0.1, alpha=0.5, kernel_size=1)
    s.update(s.bin_clip, s.bin_first, torch.zeros(s.num_bins, dtype=torch.bool))  # every bin once, no failure
    flat = s.stats()
    assert flat["start/entropy"] > 0.99 and flat["start/failure_rate"] == 0 and flat["start/episodes_per_bin"] == 1
    s.update(torch.zeros(4, dtype=torch.long), torch.full((4,), 160), torch.ones(4, dtype=torch.bool))  # bin 3 fails
    st = s.stats()
    assert st["start/entropy"] < 0.6
    assert abs(st["start/hardest_tenth_share"] - (0.9 + 0.1 * 50 / 302)) < 1e-5  # one bin of 8: all failure mass
    assert 0 < st["start/failure_rate"] < 1 / 5
    assert UniformStartSampler(library()).stats() == {}


def test_sampler_state_round_trip_and_legacy_states():
    s = AdaptiveStartSampler(library(), alpha=0.01)
    s.update(torch.tensor([0, 0, 1]), torch.tensor([10, 120, 30]), torch.tensor([True, False, True]))
    t = AdaptiveStartSampler(library(), alpha=0.01)
    t.load_state_dict(s.state_dict())
    assert t.debiased and torch.equal(t.probabilities(), s.probabilities())
    legacy = AdaptiveStartSampler(library(), alpha=0.01)
    legacy.load_state_dict({"failure_rate": s.failure_rate.clone()})  # saved before the correction
    assert not legacy.debiased and torch.equal(legacy.rates(), s.failure_rate)


def test_uniform_sampler_has_no_state():
    s = UniformStartSampler(library())
    s.update(torch.tensor([0]), torch.tensor([0]), torch.tensor([True]))
    assert s.state_dict() == {}


def test_observe_step_counts_only_the_episodes_that_ended():
    """The env calls ``observe_step`` with every env each step; weighting by ``done`` (no boolean
    indexing, so no read-back on a GPU) must record exactly what indexing the ended episodes did,
    whatever the envs still running hold."""
    g = torch.Generator().manual_seed(3)
    masked, indexed = AdaptiveStartSampler(library(), alpha=0.3), AdaptiveStartSampler(library(), alpha=0.3)
    for _ in range(5):
        clip, frame = masked.sample(64, generator=g)
        done = torch.rand(64, generator=g) < 0.3
        terminated = torch.rand(64, generator=g) < 0.5  # set on running envs too: must not count
        masked.observe_step(clip, frame, clip, frame, done, terminated)
        indexed.update(clip[done], frame[done], (terminated & done)[done])
    assert masked.observations.sum() > 0
    assert torch.equal(masked.observations, indexed.observations)
    assert torch.equal(masked.failure_rate, indexed.failure_rate)
    none_ended = AdaptiveStartSampler(library(), alpha=0.3)
    none_ended.observe_step(clip, frame, clip, frame, torch.zeros(64, dtype=torch.bool), terminated)
    assert none_ended.observations.sum() == 0 and none_ended.failure_rate.sum() == 0


def _episodes_that_all_fail_at(s, fail_frame: int, starts: torch.Tensor):
    """Feed one batch of clip-a episodes started at ``starts`` through ``observe_step`` as the env
    would, frame by frame: every episode fails when it reaches ``fail_frame``."""
    n = starts.numel()
    clip = torch.zeros(n, dtype=torch.long)
    for frame in range(int(starts.min()), fail_frame + 1):
        cur = torch.full((n,), frame)
        alive = starts <= frame
        failed = alive & (cur == fail_frame)
        s.observe_step(clip, starts, clip, torch.maximum(cur, starts), failed, failed)


def test_failure_time_attribution_finds_the_hard_bin_when_every_episode_fails():
    """Episodes from bins 0-3 of clip a all fail at frame 160 (bin 3). Counted by start bin, every
    start fails (rate 1) and the starts stay uniform; counted where they fail, bin 3 and (by the
    kernel) bin 2 draw the starts."""
    from rgmt.envs.sampling import FailureTimeSampler

    starts = torch.arange(0, 160, 4)  # bins 0-3
    by_start = AdaptiveStartSampler(library(), uniform_ratio=0.1, alpha=0.5, kernel_size=2, kernel_decay=0.5)
    by_failure = FailureTimeSampler(library(), uniform_ratio=0.1, alpha=0.5, kernel_size=2, kernel_decay=0.5)
    for s in (by_start, by_failure):
        _episodes_that_all_fail_at(s, 160, starts)
    p_start, p_fail = by_start.probabilities(), by_failure.probabilities()
    assert torch.allclose(by_start.rates()[:4], torch.ones(4))
    assert p_start[:4].max() / p_start[:4].min() < 1.3  # near uniform over the failing starts
    assert p_fail.argmax().item() == 3 and p_fail[2] > p_fail[1]
    assert torch.isclose(p_fail[0], p_fail[1])  # bins 0 and 1 only keep the uniform share
    assert p_fail[2:4].sum() > 0.85
    st = by_failure.stats()
    assert st["start/entropy"] < 0.6 and st["start/failures_per_bin"] == starts.numel() / by_failure.num_bins


def test_failure_time_counts_fade_per_step_and_round_trip():
    from rgmt.envs.sampling import FailureTimeSampler

    s = FailureTimeSampler(library(), alpha=0.1, kernel_size=1)
    clip, frame = torch.tensor([0, 1]), torch.tensor([60, 300])  # bin 1 of a; frame past b's end clamps into its last bin
    s.update(clip, frame, torch.tensor([True, True]))
    assert torch.isclose(s.failure_rate[1], torch.tensor(0.1)) and torch.isclose(s.failure_rate[7], torch.tensor(0.1))
    for _ in range(10):  # ten steps without failures
        s.update(clip, frame, torch.tensor([False, False]))
    assert torch.isclose(s.failure_rate[1], torch.tensor(0.1 * 0.9**10))
    t = FailureTimeSampler(library(), alpha=0.1, kernel_size=1)
    t.load_state_dict(s.state_dict())
    assert torch.equal(t.probabilities(), s.probabilities())


def test_start_sampler_choice_from_the_reset_config():
    import pytest

    from rgmt.envs.config import ResetConfig
    from rgmt.envs.sampling import FailureHazardSampler, FailureTimeSampler, make_start_sampler

    assert type(make_start_sampler(library(), ResetConfig())) is UniformStartSampler
    assert type(make_start_sampler(library(), ResetConfig(adaptive_sampling=True))) is AdaptiveStartSampler
    assert type(make_start_sampler(library(), ResetConfig(adaptive_sampling=True, adaptive_attribution="failure"))) is FailureTimeSampler
    assert type(make_start_sampler(library(), ResetConfig(adaptive_sampling=True, adaptive_attribution="hazard"))) is FailureHazardSampler
    with pytest.raises(ValueError, match="adaptive_attribution"):
        make_start_sampler(library(), ResetConfig(adaptive_sampling=True, adaptive_attribution="end"))


def test_hazard_does_not_grow_with_how_often_a_bin_is_visited():
    """Bins 0 and 5 both fail once per 100 steps spent there; bin 0 is visited 9 times as often.
    Failure counts weigh bin 0 nine times more (the rich-get-richer loop); hazards weigh them alike."""
    from rgmt.envs.sampling import FailureHazardSampler, FailureTimeSampler

    kw = dict(uniform_ratio=0.0, alpha=1e-3, kernel_size=1)
    counts, hazard = FailureTimeSampler(library(), **kw), FailureHazardSampler(library(), **kw)
    clip = torch.tensor([0] * 9 + [1])
    frame = torch.tensor([10] * 9 + [10])  # nine envs in bin 0, one in bin 5 (clip b)
    g = torch.Generator().manual_seed(0)
    for _ in range(3000):
        failed = torch.rand(10, generator=g) < 0.01
        for s in (counts, hazard):
            s.update(clip, frame, failed)
    pc, ph = counts.probabilities(), hazard.probabilities()
    assert pc[0] / pc[5] > 5
    assert 0.6 < ph[0] / ph[5] < 1.6
    assert torch.allclose(hazard.rates()[[1, 2, 3, 4, 6, 7]], hazard.rates()[[0, 5]].mean().expand(6))  # unvisited: the mean
    t = FailureHazardSampler(library(), **kw)
    t.load_state_dict(hazard.state_dict())
    assert torch.equal(t.probabilities(), ph)
