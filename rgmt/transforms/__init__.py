"""TorchRL transforms that turn the env's raw observations into the paper's policy inputs.

Each is an ordinary :class:`torchrl.envs.transforms.Transform` usable with ``TransformedEnv`` /
``Compose`` on any env that writes the keys of :mod:`rgmt.keys`:

* :class:`ObservationNoise`: ``proprio`` → ``actor_proprio`` (uniform sensor noise, actor only);
* :class:`ObservationDelay`: ``actor_proprio`` as it was a few control steps ago (latency);
* :class:`ProprioHistory`: ``actor_proprio`` → ``proprio_history`` [K+1, D], newest last;
* :class:`CommandWindow`: ``motion_clip``/``motion_frame`` → ``command_window`` [2L+1, 38] and
  ``command_window_mask``, offline or streaming (causal / look-ahead / delayed);
* :class:`CommandNoise`: the paper's Table I jitter on the window, with a settable level;
* :func:`make_paper_transforms`: the four in the paper's order.

The stack uses TorchRL's usual root + ``"next"`` layout by default; ``root_only=True`` (the
trainer's) stores actor-only outputs once per collected step; see :mod:`rgmt.transforms.history`
and :func:`torchrl_layout`.
"""

from rgmt.transforms.command_noise import CommandNoise, CommandNoiseConfig
from rgmt.transforms.command_window import CommandWindow
from rgmt.transforms.factory import TransformsConfig, find_transform, key_transforms, make_paper_transforms, seed_transforms
from rgmt.transforms.history import ProprioHistory, RootOnlyOutputs, torchrl_layout
from rgmt.transforms.observation_delay import ObservationDelay
from rgmt.transforms.observation_noise import ObservationNoise, ObservationNoiseConfig, SeededNoise

__all__ = [
    "CommandNoise",
    "CommandNoiseConfig",
    "CommandWindow",
    "ObservationDelay",
    "ObservationNoise",
    "ObservationNoiseConfig",
    "ProprioHistory",
    "RootOnlyOutputs",
    "SeededNoise",
    "TransformsConfig",
    "find_transform",
    "make_paper_transforms",
    "seed_transforms",
    "key_transforms",
    "torchrl_layout",
]
