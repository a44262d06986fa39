"""A single-robot Gymnasium interface over :class:`~rgmt.envs.G1TrackingEnv`, for users outside TorchRL.

Registered as ``"rgmt/G1Tracking-v0"`` when :mod:`rgmt.envs` is imported::

    import gymnasium, rgmt.envs
    env = gymnasium.make("rgmt/G1Tracking-v0", motions="clips/", render_mode="rgb_array")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

(``gymnasium.make("rgmt.envs:rgmt/G1Tracking-v0")`` imports :mod:`rgmt.envs` itself.)

It is the same code as the batched TorchRL env, with ``num_envs=1``: the same physics, rewards,
terminations, start-state noise and fall-recovery starts. Observations are a ``Dict`` of float32
vectors ``proprio`` (93), ``command`` (38) and ``privileged`` (P); the action is the residual
around the reference joint positions, ``Box(-action_clip, action_clip, (29,))``. ``info`` holds
every reward term and per-step statistic of the TorchRL env's ``info/*`` (as Python floats and
bools) plus ``motion_clip``, ``motion_frame`` and ``is_recovery``. The env truncates itself at the
episode time limit and at the end of the clip (no ``TimeLimit`` wrapper is needed), and it does
not reset itself: call :meth:`reset` after ``terminated or truncated``.

``reset(seed=s)`` reseeds the underlying env's generator (start clip/frame, start-state noise,
recovery starts), so the same seed gives the same episode. ``reset(options={"clip": c, "frame": f})``
starts at a chosen clip (index or name) and frame instead of a sampled one (start noise still
applies unless the config turns it off).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import gymnasium
import mujoco
import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDict

from rgmt import keys
from rgmt.envs.config import G1TrackingEnvConfig
from rgmt.envs.tracking_env import INFO_BOOL_KEYS, INFO_FLOAT_KEYS, G1TrackingEnv
from rgmt.motion.library import MotionLibrary

__all__ = ["G1TrackingGymEnv", "ENV_ID"]

ENV_ID = "rgmt/G1Tracking-v0"
OBS_KEYS = (keys.PROPRIO, keys.COMMAND, keys.PRIVILEGED)


class G1TrackingGymEnv(gymnasium.Env):
    """One G1 tracking reference motions, as a ``gymnasium.Env`` (see the module docstring).

    Args:
        motions: as for :class:`G1TrackingEnv` (``None``: the bundled clips; a MotionLibrary; a saved
            library ``.pt``; motion files or folders).
        config: a :class:`G1TrackingEnvConfig` (defaults to the training config).
        model_path: a custom G1 MJCF path.
        model: a custom G1 ``MjModel`` (instead of ``model_path``).
        seed: initial seed of the env's generator (``reset(seed=...)`` overrides it).
        render_mode: ``None`` or ``"rgb_array"`` (offscreen frames with the reference as a ghost).
        width: frame width, passed to :class:`rgmt.viz.render.RolloutRenderer`.
        height: frame height, passed on likewise.
        camera: the camera, passed on likewise.
        device: torch device of the underlying env (observations are returned as numpy either way).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        motions: MotionLibrary | str | Path | Sequence[str | Path] | None = None,
        config: G1TrackingEnvConfig | None = None,
        model_path: str | Path | None = None,
        model: mujoco.MjModel | None = None,
        seed: int | None = None,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        camera: str | int | None = "tracking",
        device: torch.device | str = "cpu",
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.env = G1TrackingEnv(motions, num_envs=1, device=device, config=config, model_path=model_path, seed=seed, model=model)
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / self.env.step_dt)))
        self._render_kwargs = dict(width=width, height=height, camera=camera)
        self._renderer = None
        spec = self.env.observation_spec
        self.observation_space = spaces.Dict(
            {k: spaces.Box(-np.inf, np.inf, shape=(int(spec[k].shape[-1]),), dtype=np.float32) for k in OBS_KEYS}
        )
        clip = float(self.env.config.action_clip)
        self.action_space = spaces.Box(-clip, clip, shape=(keys.NUM_ACTIONS,), dtype=np.float32)

    # ------------------------------------------------------------------ properties
    @property
    def tracking_env(self) -> G1TrackingEnv:
        """The underlying batched TorchRL env (batch size 1)."""
        return self.env

    @property
    def motion_library(self) -> MotionLibrary:
        return self.env.motion_library

    # ------------------------------------------------------------------ conversion
    def _obs(self, td: TensorDict) -> dict[str, np.ndarray]:
        return {k: td.get(k)[0].detach().to("cpu", torch.float32).numpy().copy() for k in OBS_KEYS}

    def _info(self, td: TensorDict, with_terms: bool) -> dict[str, Any]:
        info: dict[str, Any] = {
            "motion_clip": int(td.get(keys.MOTION_CLIP)[0]),
            "motion_frame": int(td.get(keys.MOTION_FRAME)[0]),
            "is_recovery": bool(td.get(keys.RECOVERY)[0]),
        }
        if with_terms:
            info.update({k: float(td.get(("info", k))[0]) for k in INFO_FLOAT_KEYS})
            info.update({k: bool(td.get(("info", k))[0]) for k in INFO_BOOL_KEYS})
        return info

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env.set_seed(int(seed), static_seed=True)
        options = dict(options or {})
        start = {}
        if "clip" in options or "frame" in options:
            lib = self.env.motion_library
            clip = options.get("clip", 0)
            if isinstance(clip, str):
                if clip not in lib.clip_names:
                    raise KeyError(f"no clip named {clip!r} (have {lib.clip_names})")
                clip = lib.clip_names.index(clip)
            start = {"reset_clip": int(clip), "reset_frame": int(options.get("frame", 0))}  # range-checked by the env
        td = self.env.reset(**start)
        return self._obs(td), self._info(td, with_terms=False)

    def step(self, action):
        a = torch.as_tensor(np.asarray(action, dtype=np.float32).reshape(1, keys.NUM_ACTIONS), device=self.env.device)
        out = self.env.step(TensorDict({keys.ACTION: a}, batch_size=[1], device=self.env.device)).get("next")
        reward = float(out.get("reward")[0])
        terminated = bool(out.get("terminated")[0])
        truncated = bool(out.get("truncated")[0])
        return self._obs(out), reward, terminated, truncated, self._info(out, with_terms=True)

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called with render_mode=None; make the env with render_mode='rgb_array' to get frames"
            )
            return None
        if self._renderer is None:
            from rgmt.viz.render import RolloutRenderer, gl_available, gl_unavailable_reason

            if not gl_available():
                raise RuntimeError(
                    "G1TrackingGymEnv.render() needs an OpenGL backend for mujoco.Renderer, and none works here "
                    f"({gl_unavailable_reason()}). On a headless Linux machine use EGL (GPU driver or Mesa "
                    "libegl1) or OSMesa (apt-get install libosmesa6) and set MUJOCO_GL=egl or MUJOCO_GL=osmesa."
                )
            self._renderer = RolloutRenderer(self.env, **self._render_kwargs)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if getattr(self, "env", None) is not None and not getattr(self.env, "is_closed", False):
            self.env.close()
        super().close()
