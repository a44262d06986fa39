"""How sure a score is: 95 % intervals for the evaluator's aggregates, and paired differences.

An evaluation's ``n`` is its episodes, segments x seeds. On 52 segments x 2 seeds a 95 % interval
on success is about +-9 points, so most gaps between two policies on one motion set are noise
unless they are measured on the same segments, as a paired difference.

* Success and survival: the Wilson score interval on the episodes. For survival, a mean of
  per-episode fractions, it is an approximation that treats the mean as a proportion of ``n``.
* Errors (E_MPJPE, ...): a bootstrap over segments. A segment's seeds are resampled together,
  because they share the reference and most of their outcome.
* ``paired_difference``: A - B on the episodes both were scored on, the bootstrap over segments
  again. Its interval excluding 0 is what "A beats B" means here.

The bootstrap is seeded, so a rerun of the same episodes gives the same interval.
"""

from __future__ import annotations

import math
from collections import defaultdict

import numpy as np

__all__ = ["Z95", "wilson", "segment_bootstrap", "episode_intervals", "paired_difference"]

Z95 = 1.959963984540054
BOOTSTRAP_SAMPLES = 2000


def wilson(p: float, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a share ``p`` observed over ``n`` trials ((nan, nan) for n = 0)."""
    if n <= 0 or not math.isfinite(p):
        return (float("nan"), float("nan"))
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def _segment_key(e: dict) -> tuple:
    return (e.get("clip", e.get("clip_index")), int(e["start"]))


def _by_segment(episodes: list[dict]) -> dict[tuple, list[dict]]:
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for e in episodes:
        groups[_segment_key(e)].append(e)
    return groups


def segment_bootstrap(parts: list[tuple[np.ndarray, np.ndarray]], samples: int = BOOTSTRAP_SAMPLES,
                      seed: int = 0) -> tuple[float, float]:
    """95 % percentile interval of ``sum(num_1)/sum(den_1) - sum(num_2)/sum(den_2) ...`` (the first
    ratio minus the others) over resamplings of whole segments: ``parts`` holds one ``(num, den)``
    pair of per-segment arrays per ratio, all indexed by the same segments."""
    nseg = len(parts[0][0])
    if nseg < 2:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, nseg, (samples, nseg))
    with np.errstate(invalid="ignore", divide="ignore"):
        ratios = [num[pick].sum(1) / den[pick].sum(1) for num, den in parts]
    values = ratios[0] - sum(ratios[1:]) if len(ratios) > 1 else ratios[0]
    values = values[np.isfinite(values)]
    if not len(values):
        return (float("nan"), float("nan"))
    lo, hi = np.percentile(values, [2.5, 97.5])
    return (float(lo), float(hi))


def _ratio_parts(groups: list[list[dict]], key: str) -> tuple[np.ndarray, np.ndarray]:
    """Per-segment numerator and denominator of ``key``: successes and episodes, or an error's
    frame sums and counts."""
    if key == "success":
        return (np.array([sum(float(e["success"]) for e in g) for g in groups]), np.array([float(len(g)) for g in groups]))
    return (np.array([sum(e[key + "_sum"] for e in g) for g in groups], dtype=float),
            np.array([sum(e[key + "_count"] for e in g) for g in groups], dtype=float))


def episode_intervals(episodes: list[dict], errors=("mpjpe_mm",), samples: int = BOOTSTRAP_SAMPLES) -> dict:
    """``n`` and the 95 % intervals of success, survival and ``errors`` for a set of episode rows
    (the evaluator's: ``success``, ``frames``, ``steps``, ``<error>_sum`` / ``_count``), pooled over
    the episodes, as ``{"n": .., "success_ci95": [lo, hi], ...}``. Episodes marked ``repeat_of``
    (a deterministic peer's later seeds, copies of its first) are not counted in ``n``."""
    fresh = [e for e in episodes if "repeat_of" not in e]
    n = len(fresh)
    out: dict = {"n": n}
    if n == 0:
        return out
    success = float(np.mean([bool(e["success"]) for e in fresh]))
    survival = float(np.mean([e["frames"] / max(1, e["steps"]) for e in fresh]))
    out["success_ci95"] = list(wilson(success, n))
    out["survival_ci95"] = list(wilson(survival, n))
    groups = list(_by_segment(episodes).values())
    for key in errors:
        if key + "_sum" in episodes[0]:  # None where it cannot be had (one segment, no frames)
            ci = segment_bootstrap([_ratio_parts(groups, key)], samples)
            out[key + "_ci95"] = list(ci) if all(math.isfinite(v) for v in ci) else None
    return out


def paired_difference(a: list[dict], b: list[dict], key: str = "success", samples: int = BOOTSTRAP_SAMPLES) -> dict:
    """A - B in ``key`` (``success``, or an error with ``_sum`` / ``_count`` fields) on the
    episodes both have (matched by clip, start and seed), with its 95 % bootstrap interval over
    segments; ``n`` is the matched episodes."""
    index = {(_segment_key(e), int(e["seed"])): e for e in b}
    matched = [(e, index[(_segment_key(e), int(e["seed"]))]) for e in a if (_segment_key(e), int(e["seed"])) in index]
    segs: dict[tuple, list[tuple[dict, dict]]] = defaultdict(list)
    for x, y in matched:
        segs[_segment_key(x)].append((x, y))
    ga = [[x for x, _ in pairs] for pairs in segs.values()]
    gb = [[y for _, y in pairs] for pairs in segs.values()]
    if not matched:
        return {"key": key, "n": 0, "difference": float("nan"), "ci95": [float("nan"), float("nan")], "excludes_zero": False}
    (na, da), (nb, db) = _ratio_parts(ga, key), _ratio_parts(gb, key)
    diff = float(na.sum() / da.sum() - nb.sum() / db.sum())
    lo, hi = segment_bootstrap([(na, da), (nb, db)], samples)
    return {"key": key, "n": len(matched), "difference": diff, "ci95": [lo, hi],
            "excludes_zero": bool(math.isfinite(lo) and (lo > 0 or hi < 0))}
