"""Where a policy falls: fall rates against what the reference was doing just before.

An evaluation says *how often* a policy falls; a model card also has to say *when*. Each
evaluated frame a policy was still tracking is an exposure, each fall an event; grouping both by
a feature of the reference (how fast its root turned, how fast it moved, over the second before
the frame) gives falls per minute of tracking in each range. A tracker that falls on turns has a
high rate in the fast-turn bins, one that falls at random has the same rate everywhere.

Features summarise a trailing window (default 1 s), because the fall criterion (root height off
by 0.2 m) fires after its cause. Rates (turning, speed) are net changes over the window: the
pelvis's yaw swings within every stride, so the instantaneous yaw rate would call every walk a
turn. Levels (pelvis height, floor clearance) are the window's lowest value: one crouch or one
floating stretch in the second before a fall is what counts. Floor clearance is the reference's
lowest point (foot soles and collision capsules, :func:`rgmt.motion.qc.lowest_points`): above a
few centimetres the reference floats, and a robot started there drops before it can track it.

Inputs are what :func:`rgmt.evaluation.evaluate` already returns: its per-episode rows
(``clip_index``, ``start``, ``frames``, ``success``) and the library it ran on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from rgmt.math.quaternion import quat_yaw
from rgmt.motion.library import MotionLibrary
from rgmt.robot import g1

__all__ = ["FEATURES", "Feature", "FallBin", "reference_feature", "fall_rates", "plot_fall_rates", "segment_kinds", "success_by_kind"]


def _root(library: MotionLibrary, key: str):
    return library.frames[key][:, int(library.body_index([g1.ROOT_BODY])[0])]


def _heading(library: MotionLibrary) -> np.ndarray:
    return quat_yaw(_root(library, "body_quat_w")).double().cpu().numpy()


def _position(library: MotionLibrary) -> np.ndarray:
    return _root(library, "body_pos_w")[:, :2].double().cpu().numpy()


def _height(library: MotionLibrary) -> np.ndarray:
    return _root(library, "body_pos_w")[:, 2].double().cpu().numpy()


def _clearance(library: MotionLibrary) -> np.ndarray:
    from rgmt.motion.qc import lowest_points

    if tuple(library.body_names) != tuple(g1.BODY_NAMES):
        raise ValueError("floor_clearance needs a library with every G1 body "
                         f"({len(g1.BODY_NAMES)}); this one keeps {len(library.body_names)}")
    pos, quat = (library.frames[k].double().cpu() for k in ("body_pos_w", "body_quat_w"))
    foot, other, _ = lowest_points(pos, quat)
    return np.minimum(foot.numpy(), other.numpy())


def _turn(now: np.ndarray, before: np.ndarray) -> np.ndarray:
    return np.abs(np.remainder(now - before + np.pi, 2 * np.pi) - np.pi)


def _travel(now: np.ndarray, before: np.ndarray) -> np.ndarray:
    return np.linalg.norm(now - before, axis=-1)


@dataclass(frozen=True)
class Feature:
    """A per-frame quantity of the reference and how a trailing window summarises it: its net
    ``change`` per second (a rate), or, with ``change=None``, its lowest value (a level)."""

    per_frame: Callable[[MotionLibrary], np.ndarray]
    change: Callable[[np.ndarray, np.ndarray], np.ndarray] | None
    unit: str
    edges: tuple[float, ...]  # default bins

    @property
    def summary(self) -> str:
        return "over the last second" if self.change is not None else "lowest over the last second"


FEATURES: dict[str, Feature] = {
    # net heading change: the pelvis's yaw swing within each stride cancels out over a second
    "turn_rate": Feature(_heading, _turn, "rad/s", (0.0, 0.15, 0.3, 0.6, 1.0, float("inf"))),
    "speed": Feature(_position, _travel, "m/s", (0.0, 0.25, 0.5, 1.0, 1.5, float("inf"))),
    # the G1 stands with its pelvis at about 0.78 m; below 0.6 m the reference crouches or kneels
    "pelvis_height": Feature(_height, None, "m", (0.0, 0.5, 0.6, 0.7, float("inf"))),
    # below 0: the reference sinks into the floor; above 0.05 m: it floats (no body on the floor)
    "floor_clearance": Feature(_clearance, None, "m", (-float("inf"), -0.02, 0.02, 0.05, 0.1, float("inf"))),
}


def reference_feature(library: MotionLibrary, name: str, window_s: float = 1.0) -> np.ndarray:
    """Per global frame, feature ``name`` of the reference over the trailing ``window_s`` (within
    the clip: near a clip's start the window is what there is). A rate is the net change per
    second (0 at a clip's first frame), a level the window's lowest value."""
    if name not in FEATURES:
        raise KeyError(f"unknown feature {name!r}; features: {', '.join(FEATURES)}")
    feature = FEATURES[name]
    values = feature.per_frame(library)
    w = max(1, int(round(window_s * library.fps)))
    starts, lengths = library.clip_start.cpu().numpy(), library.clip_length.cpu().numpy()
    index = np.arange(values.shape[0])
    offset = index - np.repeat(starts, lengths)  # frames since the clip's first
    if feature.change is None:
        low = values.copy()
        for k in range(1, w + 1):
            np.minimum(low, values[index - np.minimum(k, offset)], out=low)
        return low
    lag = np.minimum(w, offset)
    rate = feature.change(values, values[index - lag]) * library.fps / np.maximum(lag, 1)
    return np.where(lag > 0, rate, 0.0)


@dataclass(frozen=True)
class FallBin:
    """One range of a feature: minutes tracked in it, falls in it, falls per minute."""

    low: float
    high: float
    minutes: float
    falls: int

    @property
    def label(self) -> str:
        if not np.isfinite(self.high):
            return f"> {self.low:g}"
        return f"{self.low:g}-{self.high:g}" if np.isfinite(self.low) else f"< {self.high:g}"

    @property
    def falls_per_minute(self) -> float:
        return self.falls / self.minutes if self.minutes > 0 else float("nan")


def fall_rates(episodes: Sequence[dict], library: MotionLibrary, feature: np.ndarray,
               edges: Sequence[float]) -> list[FallBin]:
    """Falls per minute of tracking in each ``[edges[i], edges[i+1])`` of ``feature`` (per global frame).

    An episode tracked frames ``start+1 .. start+frames``; a failed one fell at ``start+frames+1``
    (the frame its fall was detected, counted as exposure too)."""
    edges = np.asarray(edges, dtype=float)
    if edges.ndim != 1 or len(edges) < 2 or not np.all(np.diff(edges) > 0):
        raise ValueError(f"bin edges must be increasing, got {edges.tolist()}")
    starts = library.clip_start.cpu().numpy()
    lengths = library.clip_length.cpu().numpy()
    exposed, fell = [], []
    for e in episodes:
        c, s, n = int(e["clip_index"]), int(e["start"]), int(e["frames"])
        last = s + n + (0 if e["success"] else 1)
        frames = np.arange(s + 1, min(last, lengths[c] - 1) + 1)
        exposed.append(starts[c] + frames)
        if not e["success"]:
            fell.append(starts[c] + min(last, lengths[c] - 1))
    exposed = np.concatenate(exposed) if exposed else np.zeros(0, dtype=int)
    seen = np.histogram(feature[exposed], bins=edges)[0]
    falls = np.histogram(feature[np.asarray(fell, dtype=int)], bins=edges)[0]
    return [FallBin(float(lo), float(hi), float(m) / library.fps / 60.0, int(f))
            for lo, hi, m, f in zip(edges[:-1], edges[1:], seen, falls)]


SEGMENT_KINDS = ("upright", "crouching", "floating start")


def segment_kinds(episodes: Sequence[dict], library: MotionLibrary, crouch_below: float = 0.6,
                  float_above: float = 0.05, start_s: float = 0.3) -> list[str]:
    """What each evaluated segment asks for, from its reference alone: ``"floating start"`` when
    no body is on the floor (clearance above ``float_above``) throughout its first ``start_s``
    (a robot started there drops before it can track), else ``"crouching"`` when the pelvis goes
    below ``crouch_below`` in it, else ``"upright"``."""
    z, clearance = FEATURES["pelvis_height"].per_frame(library), FEATURES["floor_clearance"].per_frame(library)
    starts = library.clip_start.cpu().numpy()
    head = max(1, int(round(start_s * library.fps)))
    kinds = []
    for e in episodes:
        g = int(starts[int(e["clip_index"])]) + int(e["start"])
        n = max(1, int(e["steps"]))
        if clearance[g:g + min(head, n + 1)].min() > float_above:
            kinds.append("floating start")
        elif z[g:g + n + 1].min() < crouch_below:
            kinds.append("crouching")
        else:
            kinds.append("upright")
    return kinds


def success_by_kind(episodes: Sequence[dict], kinds: Sequence[str]) -> dict[str, tuple[int, float]]:
    """kind -> (segments, success over their episodes); a segment rolled out with several seeds
    counts once in the first number and once per seed in the second."""
    out = {}
    for kind in SEGMENT_KINDS:
        mine = [e for e, k in zip(episodes, kinds) if k == kind]
        if mine:
            segments = {(int(e["clip_index"]), int(e["start"])) for e in mine}
            out[kind] = (len(segments), float(np.mean([bool(e["success"]) for e in mine])))
    return out


def plot_fall_rates(rates: dict[str, dict[str, list[FallBin]]], path, title: str = "", min_minutes: float = 0.5) -> None:
    """One panel per feature, one bar per policy and range: falls per minute tracked (``rates`` is
    policy -> feature -> bins; every policy's bins of a feature must have the same edges). Each bar
    is labelled with its count of falls; a bar from under ``min_minutes`` of tracking is drawn pale,
    since a rate from seconds of exposure ranks nothing. A panel whose rates span more than 30x is
    drawn on a log scale."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policies = list(rates)
    features = list(next(iter(rates.values())))
    cols = min(2, len(features))
    rows = -(-len(features) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.6 * cols, 3.9 * rows), squeeze=False)
    width = 0.8 / len(policies)
    for ax in axes.flat[len(features):]:
        ax.set_visible(False)
    for ax, feat in zip(axes.flat, features):
        first = rates[policies[0]][feat]
        for k, name in enumerate(policies):
            bins = rates[name][feat]
            if [(b.low, b.high) for b in bins] != [(b.low, b.high) for b in first]:
                raise ValueError(f"{name}: other bin edges for {feat} than {policies[0]}")
            x = np.arange(len(bins)) + (k - (len(policies) - 1) / 2) * width
            bars = ax.bar(x, [b.falls_per_minute for b in bins], width, label=name, color=f"C{k}")
            for bar, b in zip(bars, bins):
                if b.minutes < min_minutes:
                    bar.set_alpha(0.35)
                if b.falls:
                    ax.annotate(str(b.falls), (bar.get_x() + bar.get_width() / 2, bar.get_height()), ha="center",
                                va="bottom", fontsize=6)
        shown = [b.falls_per_minute for name in policies for b in rates[name][feat] if b.falls_per_minute > 0]
        if shown and max(shown) > 30 * min(shown):
            ax.set_yscale("log")
        unit, summary = (FEATURES[feat].unit, FEATURES[feat].summary) if feat in FEATURES else ("", "")
        labels = [f"{b.label}\n{b.minutes:.1f} min" for b in first]
        ax.set_xticks(range(len(first)), labels, fontsize=7)
        ax.set_xlabel(f"reference {feat.replace('_', ' ')} ({unit}), {summary};\nminutes tracked by {policies[0]} "
                      f"(pale: under {min_minutes:g} min; numbers: falls)", fontsize=8)
        ax.set_ylabel("falls per minute tracked")
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
