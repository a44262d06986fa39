"""Where the command encoder looks: attention over the reference window during a rollout.

The cross-attention command encoder (and the self-attention ablation) reports, every control
step, one distribution per head over the 2L+1 window frames g_{t-L..t+L}
(``attention_weights [heads, 2L+1]``, see :mod:`rgmt.modules.command`). This module rolls an
actor out deterministically on one clip, from its first frame, and records those weights:

* :func:`make_attention_env` builds a one-world evaluation env (no start noise, pushes,
  randomisation or early terminations; :func:`rgmt.training.environment.evaluation_env_config`);
* :func:`record_attention` runs the actor for ``steps`` control steps at a given command-noise
  level (``find_transform(env, CommandNoise).level``) and returns an :class:`AttentionRecord`;
* :func:`plot_attention` draws the records side by side as heatmaps (x: time, y: window offset
  -L..+L, colour: weight; optionally one row per head) plus the time-averaged profile over the
  window, and saves a PNG (matplotlib, Agg backend);
* :func:`attention_noise_comparison` does both for a clean and a noisy command stream.

An actor whose command encoder has no attention (the MLP baseline) raises ``ValueError``.

    python recipes/attention_heatmap.py --checkpoint runs/x/checkpoints/last.pt --clip squat --out viz/
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import InteractionType, set_interaction_type

from rgmt import keys as K
from rgmt.modules.actor_critic import TrackingActorNet, actor_backbone, actor_net
from rgmt.training.environment import evaluation_env_config, make_env, nominal_transforms_config
from rgmt.transforms import CommandNoise, find_transform, seed_transforms

__all__ = [
    "AttentionRecord",
    "attention_noise_comparison",
    "make_attention_env",
    "plot_attention",
    "record_attention",
    "save_records",
]


@dataclass
class AttentionRecord:
    """Attention weights of one rollout. ``T`` control steps, ``W = 2L+1`` window frames."""

    weights: np.ndarray  # [T, heads, W], each (step, head) row sums to 1 over the window
    mask: np.ndarray  # [T, W] bool, False where the window frame is padding (before/after the clip)
    frames: np.ndarray  # [T] int, reference frame the actor was given at each step
    fell: np.ndarray  # [T] bool, the paper's fall criterion (root height off by > 0.2 m) after the step
    clip: str
    noise_level: float
    step_dt: float

    @property
    def steps(self) -> int:
        return int(self.weights.shape[0])

    @property
    def heads(self) -> int:
        return int(self.weights.shape[1])

    @property
    def half_window(self) -> int:
        return int(self.weights.shape[2]) // 2

    @property
    def offsets(self) -> np.ndarray:
        """Window offsets ``-L..+L`` in frames (0 = the current reference frame)."""
        return np.arange(-self.half_window, self.half_window + 1)

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(self.steps) * self.step_dt

    @property
    def mean_weights(self) -> np.ndarray:
        """``[T, W]``: the weights averaged over heads (still a distribution per step)."""
        return self.weights.mean(axis=1)

    def profile(self) -> np.ndarray:
        """``[W]``: the mean over steps and heads, the average share each offset receives."""
        return self.mean_weights.mean(axis=0)

    def expected_offset(self) -> np.ndarray:
        """``[T]``: the attention-weighted mean offset per step (head-averaged), in frames."""
        return self.mean_weights @ self.offsets.astype(np.float64)


def _attention_net(actor) -> TrackingActorNet:
    net = actor_net(actor)
    if not net.has_attention:
        name = type(net.command_encoder).__name__
        raise ValueError(
            f"this actor's command encoder ({name}) has no attention weights to plot; attention "
            "heatmaps need the 'cross_attention' or 'self_attention' command encoder"
        )
    return net


def make_attention_env(library, env_config, transforms_config, device: str = "cpu", seed: int = 0):
    """One evaluation world on ``library``: the paper's transform stack, deterministic starts."""
    return make_env(library, 1, evaluation_env_config(env_config), nominal_transforms_config(transforms_config), device=device, seed=seed)


def _clip_index(library, clip: int | str) -> int:
    if isinstance(clip, str) and not clip.lstrip("-").isdigit():
        names = list(library.clip_names)
        if clip not in names:
            raise ValueError(f"unknown clip {clip!r}; the library has {names}")
        return names.index(clip)
    index = int(clip)
    if not 0 <= index < library.num_clips:
        raise ValueError(f"clip index {index} out of range: the library has {library.num_clips} clips")
    return index


@torch.no_grad()
def record_attention(
    actor,
    env,
    clip: int | str = 0,
    steps: int = 200,
    noise_level: float | None = 0.0,
    frame: int = 0,
    seed: int | None = 0,
) -> AttentionRecord:
    """Roll ``actor`` (built by ``make_actor_critic``) deterministically in ``env`` from ``frame``
    of ``clip`` (index or name) and record its attention weights every control step.

    ``env`` is a one-world env from :func:`make_attention_env` (any env with the paper's transform
    stack around a ``G1TrackingEnv`` works; world 0 is recorded). ``noise_level`` sets the
    :class:`~rgmt.transforms.CommandNoise` jitter level for this rollout (``None``: leave it as
    it is); the previous level is restored afterwards. ``seed`` reseeds the env and transforms
    first, so records at different noise levels start identically. The rollout stops at the
    clip's last frame if that comes before ``steps``.
    """
    net = _attention_net(actor)
    backbone = actor_backbone(actor)
    base = env.base_env
    library = base.motion_library
    c = _clip_index(library, clip)
    length = int(library.clip_length[c])
    if not 0 <= frame < length - 1:
        raise ValueError(f"frame {frame} is outside clip {library.clip_names[c]!r} ({length} frames)")
    horizon = min(int(steps), length - 1 - frame)
    if horizon < int(steps):
        warnings.warn(
            f"clip {library.clip_names[c]!r} has {length} frames: recording {horizon} steps instead of {steps}",
            stacklevel=3,  # past torch.no_grad's wrapper, at the caller
        )
    noise = find_transform(env, CommandNoise)
    if noise_level is not None and noise is None:
        raise ValueError("the env has no CommandNoise transform to set the noise level on")
    old_level = noise.level if noise is not None else None
    if seed is not None:
        base.set_seed(seed)
        seed_transforms(env.transform, seed)
    weights, masks, frames, fell = [], [], [], []
    try:
        if noise_level is not None:
            noise.level = float(noise_level)
        td = env.reset(reset_clip=c, reset_frame=frame)
        with set_interaction_type(InteractionType.DETERMINISTIC):
            for _ in range(horizon):
                td = actor(td)
                weights.append(_weights(td, net, backbone)[0])
                masks.append(_mask(td)[0])
                frames.append(int(td[K.MOTION_FRAME].reshape(-1)[0]))
                td = env.step(td)
                fell.append(bool(td["next", "info", "fell"].reshape(-1)[0]))
                td = env.step_mdp(td)
    finally:
        if noise is not None:
            noise.level = old_level
    return AttentionRecord(
        weights=torch.stack(weights).float().cpu().numpy(),
        mask=torch.stack(masks).cpu().numpy(),
        frames=np.asarray(frames, dtype=np.int64),
        fell=np.asarray(fell, dtype=bool),
        clip=library.clip_names[c],
        noise_level=float(noise.level if noise_level is None else noise_level),
        step_dt=float(base.step_dt),
    )


def _weights(td: TensorDictBase, net: TrackingActorNet, backbone) -> torch.Tensor:
    """``[B, heads, W]`` from the actor's output, or recomputed if it does not write them."""
    if K.ATTENTION_WEIGHTS in td:
        return td[K.ATTENTION_WEIGHTS]
    if backbone is None:
        raise ValueError("cannot find the actor's TrackingActorNet inputs to recompute the attention weights")
    name = {key: arg for arg, key in net.INPUT_KEYS.items()}
    _, _, _, w = net.embed(**{name[k]: td.get(k) for k in backbone.in_keys})
    return w


def _mask(td: TensorDictBase) -> torch.Tensor:
    window = td[K.COMMAND_WINDOW]
    if K.COMMAND_WINDOW_MASK in td:
        return td[K.COMMAND_WINDOW_MASK].bool()
    return torch.ones(window.shape[:-1], dtype=torch.bool, device=window.device)


def attention_noise_comparison(
    actor,
    env,
    clip: int | str = 0,
    steps: int = 200,
    noise_level: float = 5.0,
    frame: int = 0,
    seed: int = 0,
) -> tuple[AttentionRecord, AttentionRecord]:
    """``(clean, noisy)``: the same rollout start without and with command noise ``noise_level``."""
    clean = record_attention(actor, env, clip, steps, noise_level=0.0, frame=frame, seed=seed)
    noisy = record_attention(actor, env, clip, steps, noise_level=noise_level, frame=frame, seed=seed)
    return clean, noisy


def _label(rec: AttentionRecord) -> str:
    head = f"{rec.clip}: command noise level {rec.noise_level:g}"
    if rec.noise_level == 0:
        head = f"{rec.clip}: clean commands"
    if rec.fell.any():
        head += f" (fell at {rec.time_s[int(np.argmax(rec.fell))]:.2f} s)"
    return head


def plot_attention(
    records: Sequence[AttentionRecord],
    path: str | Path,
    per_head: bool = False,
    title: str | None = None,
    vmax: float | None = None,
    dpi: int = 120,
) -> Path:
    """Heatmaps of ``records`` side by side (shared colour scale) and their window profiles.

    Row 0: the head-averaged weights of each record (x: time in s, y: window offset in frames,
    +L = furthest future frame at the top), then the time-averaged profile over the window of
    all records in one panel. With ``per_head``, one more row per head. Padding frames (outside
    the clip) are shaded grey, a fall is marked by a red line. The colour scale is shared by all
    panels, up to ``vmax`` (default: the 99.5th percentile of all weights). Returns ``path``.
    """
    if not records:
        raise ValueError("no attention records to plot")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = len(records)
    heads = max(r.heads for r in records)
    rows = 1 + (heads if per_head else 0)
    panels = [[r.mean_weights for r in records]]
    if per_head:
        panels += [[r.weights[:, h] if h < r.heads else None for r in records] for h in range(heads)]
    values = np.concatenate([p.ravel() for row in panels for p in row if p is not None])
    top = float(values.max())
    if vmax is None:
        # a robust shared scale: a few sharp peaks (noisy commands) would otherwise flatten the rest
        vmax = max(float(np.quantile(values, 0.995)), 1e-6)
    fig, axes = plt.subplots(
        rows, n + 1, figsize=(4.6 * n + 3.8, 2.8 * rows + 0.5), squeeze=False, layout="constrained",
        gridspec_kw={"width_ratios": [1.0] * n + [0.7]},
    )
    image = None
    for i, row in enumerate(panels):
        for j, (rec, data) in enumerate(zip(records, row)):
            ax = axes[i, j]
            if data is None:
                ax.axis("off")
                continue
            L = rec.half_window
            t_end = rec.steps * rec.step_dt
            extent = (0.0, t_end, -L - 0.5, L + 0.5)
            image = ax.imshow(data.T, origin="lower", aspect="auto", extent=extent, cmap="viridis",
                              vmin=0.0, vmax=vmax, interpolation="nearest")
            pad = ~rec.mask.T
            if pad.any():
                ax.imshow(np.where(pad, 1.0, np.nan), origin="lower", aspect="auto", extent=extent,
                          cmap="Greys", vmin=0.0, vmax=2.0, alpha=0.6, interpolation="nearest")
            ax.axhline(0.0, color="white", lw=0.6, ls=":", alpha=0.8)
            if rec.fell.any():
                ax.axvline(rec.time_s[int(np.argmax(rec.fell))], color="red", lw=1.0)
            ax.set_ylabel("window offset [frames]" if j == 0 else "", fontsize=8)
            ax.set_xlabel("time [s]" if i == rows - 1 else "", fontsize=8)
            ax.tick_params(labelsize=7)
            name = _label(rec) if i == 0 else f"head {i - 1}"
            ax.set_title(name if i == 0 else f"{_label(rec).split(':')[0]} · {name}", fontsize=9)
    ax = axes[0, n]
    for rec in records:
        level = "clean" if rec.noise_level == 0 else f"noise {rec.noise_level:g}"
        ax.plot(rec.profile(), rec.offsets, marker="o", ms=3, lw=1.2, label=level)
    ax.axhline(0.0, color="grey", lw=0.6, ls=":")
    ax.axvline(1.0 / (2 * records[0].half_window + 1), color="black", lw=0.8, ls="--", label="uniform")
    ax.set_xlabel("mean weight (over time, heads)", fontsize=8)
    ax.set_ylabel("window offset [frames]", fontsize=8)
    ax.set_title("window profile", fontsize=9)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    L = records[0].half_window
    ax.set_ylim(-L - 0.5, L + 0.5)
    for i in range(1, rows):
        axes[i, n].axis("off")
    if image is not None:
        bar = fig.colorbar(image, ax=axes[:, :n].ravel().tolist(), shrink=1.0 if rows == 1 else 0.4, aspect=20,
                           extend="max" if top > vmax else "neither")
        bar.set_label("attention weight", fontsize=8)
        bar.ax.tick_params(labelsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def save_records(records: Sequence[AttentionRecord], path: str | Path, names: Sequence[str] | None = None) -> Path:
    """All records in one ``.npz``: ``{name}_weights [T, heads, W]``, ``{name}_mask``, ``{name}_frames``,
    ``{name}_fell``, ``{name}_noise_level``, plus ``offsets``, ``step_dt`` and ``clip``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(names) if names is not None else [f"record{i}" for i in range(len(records))]
    arrays: dict[str, np.ndarray] = {}
    for name, rec in zip(names, records):
        arrays.update({
            f"{name}_weights": rec.weights, f"{name}_mask": rec.mask, f"{name}_frames": rec.frames,
            f"{name}_fell": rec.fell, f"{name}_noise_level": np.float64(rec.noise_level),
        })
    if records:
        arrays.update(offsets=records[0].offsets, step_dt=np.float64(records[0].step_dt), clip=np.str_(records[0].clip))
    np.savez_compressed(path, **arrays)
    return path
