"""rgmt.evaluation.intervals: Wilson intervals, the segment bootstrap and paired differences, and
the n and intervals every evaluation aggregate carries."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rgmt.evaluation.intervals import episode_intervals, paired_difference, wilson


def _episodes(successes, seeds=2, mm=50.0, seed=0):
    """One row per (segment, seed), as the evaluator writes them."""
    rng = np.random.default_rng(seed)
    rows = []
    for i, ok in enumerate(successes):
        for s in range(seeds):
            frames = 500 if ok else 200
            rows.append({"clip": "walk", "clip_index": 0, "start": 500 * i, "seed": s, "success": bool(ok), "frames": frames,
                         "steps": 500, "mpjpe_mm_sum": float(frames * (mm + rng.normal(0, 5))), "mpjpe_mm_count": frames})
    return rows


def test_wilson_matches_the_textbook_values():
    lo, hi = wilson(0.5, 100)
    assert lo == pytest.approx(0.4038, abs=1e-4) and hi == pytest.approx(0.5962, abs=1e-4)
    lo, hi = wilson(0.0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)  # never a zero-width interval at 0
    assert all(math.isnan(v) for v in wilson(0.5, 0))


def test_episode_intervals_hold_their_estimate_and_narrow_with_n():
    small = episode_intervals(_episodes([True, False] * 10))
    large = episode_intervals(_episodes([True, False] * 100))
    assert small["n"] == 40 and large["n"] == 400
    for iv in (small, large):
        lo, hi = iv["success_ci95"]
        assert lo < 0.5 < hi
        assert iv["mpjpe_mm_ci95"][0] < iv["mpjpe_mm_ci95"][1]
    assert np.diff(large["success_ci95"]) < np.diff(small["success_ci95"])
    assert episode_intervals(_episodes([True, False] * 10)) == small  # seeded: a rerun gives the same interval


def test_a_paired_difference_tells_a_real_gap_from_none():
    a, b = _episodes([True] * 30 + [False] * 10), _episodes([True] * 20 + [False] * 20)
    d = paired_difference(a, b)
    assert d["n"] == 80 and d["difference"] == pytest.approx(0.25) and d["excludes_zero"]
    assert d["ci95"][0] > 0
    same = paired_difference(a, a)
    assert same["difference"] == 0.0 and not same["excludes_zero"]
    err = paired_difference(_episodes([True] * 20, mm=60.0), _episodes([True] * 20, mm=50.0), key="mpjpe_mm")
    assert 5.0 < err["difference"] < 15.0 and err["excludes_zero"]
    # only the episodes both have are compared
    assert paired_difference(a[:10], b)["n"] == 10


def test_every_evaluation_aggregate_carries_n_and_its_intervals():
    from rgmt.envs import G1TrackingEnvConfig
    from rgmt.evaluation import EvaluationConfig, ZeroResidualPolicy, evaluate
    from rgmt.motion import MotionLibrary
    from rgmt.transforms import TransformsConfig

    lib = MotionLibrary.bundled()
    cfg = EvaluationConfig(segment_s=0.3, seeds=(0, 1), max_segments_per_clip=2, clips=("stand", "squat"))
    r = evaluate(ZeroResidualPolicy(), lib, G1TrackingEnvConfig(), TransformsConfig(), cfg)
    agg = r.aggregate
    assert agg["n"] == 2 * 2 * 2  # segments x seeds over both clips
    assert agg["success_ci95"][0] <= agg["success"] <= agg["success_ci95"][1]
    assert len(agg["mpjpe_mm_ci95"]) == 2
    assert all(c["n"] == 4 and "success_ci95" in c for c in r.per_clip)


def test_a_deterministic_peers_repeated_seeds_are_not_counted_as_evidence():
    """Without noise a peer's later seeds copy its first: they stay in the rows (per-seed tables
    need them) but not in ``n``, so its interval is as wide as its segments warrant."""
    from rgmt.evaluation import EvaluationConfig
    from rgmt.evaluation.peers import evaluate_peer
    from rgmt.motion import MotionLibrary
    from tests.test_env import stand_clip
    from tests.test_peer_perturbations import _Held

    lib = MotionLibrary.from_clips([stand_clip(2.0)])
    one = evaluate_peer(_Held(), lib, EvaluationConfig(seeds=(0,), segment_s=0.5)).aggregate
    three = evaluate_peer(_Held(), lib, EvaluationConfig(seeds=(0, 1, 2), segment_s=0.5)).aggregate
    assert one["n"] == three["n"] == 4 and three["success_ci95"] == one["success_ci95"]
