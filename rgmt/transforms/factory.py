"""The paper's standard observation stack, built one way for training, evaluation and export.

Order matters and is fixed here:

1. :class:`ObservationNoise` ``proprio → actor_proprio`` (noise *before* the history, so the
   history holds the observations the actor actually saw);
   then, only with ``TransformsConfig.observation_delay_steps``, :class:`ObservationDelay` on
   ``actor_proprio`` in place (observation latency);
2. :class:`ProprioHistory` ``actor_proprio → proprio_history`` [K+1, 93];
3. :class:`CommandWindow` ``motion_clip, motion_frame → command_window [2L+1, 38], mask``;
4. :class:`CommandNoise` on ``command_window`` in place (the actor's window; the critic's
   ``command`` stays exact);
5. only with ``TransformsConfig.ref_root_orientation``: an :class:`ObservationNoise`
   ``ref_root_orientation → actor_ref_root_orientation``, and the actor reads it (last, so the seeds
   of 1-4 do not move when it is switched on).

Layout. By default the stack follows TorchRL's usual layout: every output is written at the root
and in ``"next"`` of each step, so ``torchrl.envs.utils.check_env_specs`` passes on it and it runs
inside ``SerialEnv``/``ParallelEnv`` workers. ``TransformsConfig(root_only=True)`` (what the
trainer uses, :class:`rgmt.training.config.TrainConfig`) stores the actor-only outputs
(``actor_proprio``, ``proprio_history``, ``command_window`` and its mask) once per collected
step, at the root only (see :mod:`rgmt.transforms.history`): 0.57x the memory per collected
step for the same step time (``docs/results/benchmarks.md#transform-memory``). A root-only stack is
refused inside a batched env's worker (the worker does not run the post-step hook that drops
the ``"next"`` copies): put it around the ``SerialEnv``/``ParallelEnv`` instead, and wrap
``check_env_specs`` on it in :func:`rgmt.transforms.torchrl_layout`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn
from torchrl.envs.transforms import Compose

from rgmt import keys as K
from rgmt.motion.library import MotionLibrary
from rgmt.transforms.command_noise import CommandNoise, CommandNoiseConfig
from rgmt.transforms.command_window import CommandWindow
from rgmt.transforms.history import ProprioHistory
from rgmt.transforms.observation_delay import ObservationDelay
from rgmt.transforms.observation_noise import ObservationNoise, ObservationNoiseConfig, SeededNoise

__all__ = ["TransformsConfig", "make_paper_transforms", "seed_transforms", "key_transforms", "find_transform"]


@dataclass
class TransformsConfig:
    """Everything :func:`make_paper_transforms` builds from (every number a field)."""

    history_length: int = 10  # K + 1 (the paper: K = 9)
    window_half_length: int = 10  # L (the paper: 10, 21 frames)
    lookahead: int | None = None  # streaming mode: newest available offset (None: offline window)
    history_padding: str = "same"
    observation_noise: ObservationNoiseConfig = field(default_factory=ObservationNoiseConfig)
    command_noise: CommandNoiseConfig = field(default_factory=lambda: CommandNoiseConfig(level=0.0))
    noisy_command_key: str | None = None  # also write the noisy current command under this key
    # observation latency (ObservationDelay): the actor reads actor_proprio lo-hi control steps late,
    # drawn per env at reset; (0, 0): none, and the stack is the paper's
    observation_delay_steps: tuple[int, int] = (0, 0)
    # Not in the paper: the actor also observes the reference root orientation in the robot root
    # frame, i.e. its heading error (BeyondMimic's actor reads the same of its torso anchor,
    # motion_anchor_ori_b, with ±0.05 noise). The paper's g_t holds no heading, so its policies
    # can only turn open-loop (docs/results/turn.md).
    ref_root_orientation: bool = False
    ref_root_orientation_noise: float = 0.05
    root_only: bool = False  # True: actor-only outputs stored once per collected step (the trainer's layout)
    seed: int | None = None


def make_paper_transforms(
    env=None,
    command_noise_level: float | None = None,
    *,
    config: TransformsConfig | None = None,
    library: MotionLibrary | None = None,
    observation_noise_level: float | None = None,
    seed: int | None = None,
    root_only: bool | None = None,
) -> Compose:
    """The paper's transform stack as a :class:`~torchrl.envs.transforms.Compose`.

    Args:
        env: the env it will wrap (optional): its ``motion_library`` is used when ``library`` is
            not given; with neither, :class:`CommandWindow` takes the parent env's at first use.
        command_noise_level: Table I jitter level (default ``config.command_noise.level``, 0.0);
            the :class:`CommandNoise` is always in the stack so sweeps can set ``level`` later.
        config: :class:`TransformsConfig`.
        library: the motion library for the window.
        observation_noise_level: overrides ``config.observation_noise.level`` (default 1.0).
        seed: seeds the noise transforms (``seed``, ``seed + 1``); default ``config.seed``.
        root_only: overrides ``config.root_only`` (default False, TorchRL's usual layout; True
            saves rollout memory, see the module docstring).

    Example:
        >>> env = TransformedEnv(base_env, make_paper_transforms(base_env, command_noise_level=2.0))
    """
    cfg = config if config is not None else TransformsConfig()
    if library is None and env is not None:
        library = getattr(env, "motion_library", None)
    seed = cfg.seed if seed is None else seed
    root_only = cfg.root_only if root_only is None else bool(root_only)
    delay = tuple(int(v) for v in cfg.observation_delay_steps)
    stack = Compose(
        ObservationNoise(cfg.observation_noise, level=observation_noise_level, root_only=root_only),
        *([ObservationDelay(delay)] if delay[1] > 0 else []),
        ProprioHistory(cfg.history_length, padding=cfg.history_padding, root_only=root_only),
        CommandWindow(library, cfg.window_half_length, lookahead=cfg.lookahead, root_only=root_only),
        CommandNoise(
            command_noise_level,
            config=cfg.command_noise,
            current_key=cfg.noisy_command_key,
            root_only=root_only,
        ),
    )
    if cfg.ref_root_orientation:
        stack.append(ObservationNoise(
            cfg.observation_noise, level=observation_noise_level, in_key=K.REF_ROOT_ORIENTATION,
            out_key=K.ACTOR_REF_ROOT_ORIENTATION, root_only=root_only, offset_level=0.0,
            scale=torch.full((K.REF_ROOT_ORIENTATION_DIM,), float(cfg.ref_root_orientation_noise)),
        ))
    if seed is not None:
        seed_transforms(stack, seed)
    return stack


def seed_transforms(module: nn.Module, seed: int) -> int:
    """Seed every noise transform in ``module`` (an env, a ``Compose`` or one transform) with
    consecutive seeds from ``seed``; returns the next free seed."""
    for m in module.modules():
        if isinstance(m, SeededNoise):
            seed = m.set_seed(seed)
    return seed


def key_transforms(module: nn.Module, streams) -> None:
    """Give every noise transform in ``module`` its own child of ``streams`` (keyed per env row,
    :class:`rgmt.envs.streams.KeyedStreams`), named by its class and place in the stack; ``None``
    puts them back on their generators."""
    noise = [m for m in module.modules() if isinstance(m, SeededNoise)]
    for i, m in enumerate(noise):
        m.set_streams(None if streams is None else streams.child(f"{i}:{type(m).__name__}"))


def find_transform(module: nn.Module, cls: type):
    """The first transform of type ``cls`` inside ``module`` (e.g. to set ``CommandNoise.level``)."""
    for m in module.modules():
        if isinstance(m, cls):
            return m
    raise LookupError(f"no {cls.__name__} in {type(module).__name__}")
