"""A batched ``gymnasium.vector.VectorEnv`` over :class:`~rgmt.envs.G1TrackingEnv`, for CleanRL-,
Stable-Baselines3- or rsl_rl-style code.

    import gymnasium, rgmt.envs
    envs = gymnasium.make_vec("rgmt/G1Tracking-v0", num_envs=64, motions="clips/")
    obs, info = envs.reset(seed=0)                 # a dict of [64, D] float32 numpy arrays
    obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())

``make_vec`` uses this class (the id's ``vector_entry_point``): one batched simulator steps all
``num_envs`` robots in one call, instead of gymnasium's ``SyncVectorEnv`` over ``num_envs``
one-robot envs. ``vectorization_mode="sync"`` still builds the latter.

Autoreset: ``AutoresetMode.SAME_STEP`` (``metadata["autoreset_mode"]``). The TorchRL env resets
finished rows inside the step call (``step_and_maybe_reset``), so every call is a real
transition: for a row with ``terminated | truncated`` the returned observation is already the
first of its next episode, and the last observation of the finished one is in
``info["final_obs"]`` (an object array, ``None`` for rows that did not finish, as gymnasium's
``SyncVectorEnv`` gives it), its step info in ``info["final_info"]``. gymnasium's default
``NEXT_STEP`` would spend one call per episode end on a dummy transition (reward 0, action
ignored). ``autoreset_mode=AutoresetMode.DISABLED`` leaves finished rows alone until
``reset(options={"reset_mask": mask})``.

Observations (``observations=``): ``"raw"`` (default) the env's ``proprio`` (93), ``command``
(38) and ``privileged``; ``"paper"`` adds the paper's actor inputs from
:func:`rgmt.transforms.make_paper_transforms` (``actor_proprio``, ``proprio_history`` [K+1, 93],
``command_window`` [2L+1, 38], ``command_window_mask`` [2L+1] bool, and
``actor_ref_root_orientation`` [6] where ``transforms_config.ref_root_orientation``). Info keys hold ``[N]``
arrays of every reward term and per-step statistic of the TorchRL env (``info/*``) plus
``motion_clip``, ``motion_frame`` and ``is_recovery``, each with gymnasium's ``_key`` mask.

Arrays are numpy (rewards float32). For torch tensors on the env's device without the numpy round trip, wrap it
in :class:`TorchVectorEnv` (gymnasium's own ``NumpyToTorch`` also works but converts through
numpy and needs ``array_api_compat``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import mujoco
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space
from tensordict import TensorDictBase
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import step_mdp

from rgmt import keys
from rgmt.envs.config import G1TrackingEnvConfig
from rgmt.envs.tracking_env import INFO_BOOL_KEYS, INFO_FLOAT_KEYS, G1TrackingEnv
from rgmt.motion.library import MotionLibrary

__all__ = ["G1TrackingVectorEnv", "TorchVectorEnv", "OBSERVATION_SETS"]

RAW_KEYS = (keys.PROPRIO, keys.COMMAND, keys.PRIVILEGED)
PAPER_KEYS = RAW_KEYS + (keys.ACTOR_PROPRIO, keys.PROPRIO_HISTORY, keys.COMMAND_WINDOW, keys.COMMAND_WINDOW_MASK)
OBSERVATION_SETS = {"raw": RAW_KEYS, "paper": PAPER_KEYS}
EPISODE_KEYS = (keys.MOTION_CLIP, keys.MOTION_FRAME, keys.RECOVERY)  # describe the episode now running
STEP_KEYS = tuple(("info", k) for k in INFO_FLOAT_KEYS + INFO_BOOL_KEYS)  # describe the transition


class G1TrackingVectorEnv(VectorEnv):
    """``num_envs`` G1s tracking reference motions as one gymnasium ``VectorEnv`` (see the module docstring).

    Args:
        num_envs: robots simulated together.
        motions: as for :class:`G1TrackingEnv`.
        config: as for :class:`G1TrackingEnv`.
        model_path: as for :class:`G1TrackingEnv`.
        model: as for :class:`G1TrackingEnv`.
        device: as for :class:`G1TrackingEnv`.
        seed: initial seed (``reset(seed=...)`` overrides it).
        observations: ``"raw"`` or ``"paper"`` (the paper's transform stack on top).
        transforms_config: a :class:`rgmt.transforms.TransformsConfig` for ``"paper"``.
        autoreset_mode: ``AutoresetMode.SAME_STEP`` (default) or ``AutoresetMode.DISABLED``.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        motions: MotionLibrary | str | Path | Sequence[str | Path] | None = None,
        config: G1TrackingEnvConfig | None = None,
        model_path: str | Path | None = None,
        model: mujoco.MjModel | None = None,
        seed: int | None = None,
        device: torch.device | str = "cpu",
        observations: str = "raw",
        transforms_config=None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
    ):
        if observations not in OBSERVATION_SETS:
            raise ValueError(f"observations must be one of {sorted(OBSERVATION_SETS)}, got {observations!r}")
        mode = AutoresetMode(autoreset_mode)
        if mode == AutoresetMode.NEXT_STEP:
            raise ValueError(
                "G1TrackingVectorEnv supports AutoresetMode.SAME_STEP (default) and DISABLED; NEXT_STEP would step finished "
                "rows once more for nothing. Use gymnasium.make_vec(..., vectorization_mode='sync') for NEXT_STEP."
            )
        if transforms_config is not None and observations != "paper":
            raise ValueError("transforms_config is only used with observations='paper'")
        self.num_envs = int(num_envs)
        self.metadata = dict(self.metadata, autoreset_mode=mode)
        self.autoreset_mode = mode
        self.observations = observations
        self.obs_keys = OBSERVATION_SETS[observations]
        base = G1TrackingEnv(motions, num_envs=self.num_envs, device=device, config=config, model_path=model_path,
                             seed=seed, model=model)
        self.base_env = base
        if observations == "paper":
            from rgmt.transforms import TransformsConfig, make_paper_transforms

            tcfg = transforms_config if transforms_config is not None else TransformsConfig()
            stack = make_paper_transforms(base, config=tcfg, seed=0 if seed is None else seed + 1, root_only=False)
            self.env = TransformedEnv(base, stack)  # usual layout: final observations come from "next"
            if tcfg.ref_root_orientation:  # the heading-error input of such an actor
                self.obs_keys = self.obs_keys + (keys.ACTOR_REF_ROOT_ORIENTATION,)
        else:
            self.env = base
        self.device = base.device
        spec = self.env.observation_spec
        single = {}
        for k in self.obs_keys:
            s = spec[k]
            shape = tuple(int(d) for d in s.shape[1:])
            if s.dtype == torch.bool:
                single[k] = spaces.Box(0, 1, shape=shape, dtype=np.bool_)
            else:
                single[k] = spaces.Box(-np.inf, np.inf, shape=shape, dtype=np.float32)
        self.single_observation_space = spaces.Dict(single)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        clip = float(base.config.action_clip)
        self.single_action_space = spaces.Box(-clip, clip, shape=(keys.NUM_ACTIONS,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._td: TensorDictBase | None = None
        self._finished = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)  # DISABLED mode

    # ------------------------------------------------------------------ properties
    @property
    def tracking_env(self) -> G1TrackingEnv:
        """The underlying batched TorchRL env."""
        return self.base_env

    @property
    def motion_library(self) -> MotionLibrary:
        return self.base_env.motion_library

    # ------------------------------------------------------------------ torch core
    def _obs_t(self, td: TensorDictBase) -> dict[str, torch.Tensor]:
        return {k: td.get(k) for k in self.obs_keys}

    def _info_t(self, td: TensorDictBase, names) -> dict[str, torch.Tensor]:
        n = self.num_envs
        return {(k[-1] if isinstance(k, tuple) else k): td.get(k).reshape(n) for k in names}

    def _start_kwargs(self, options: dict) -> dict:
        if "clip" not in options and "frame" not in options:
            return {}
        clip = options.get("clip", 0)
        names = self.motion_library.clip_names
        if isinstance(clip, str) or (isinstance(clip, (list, tuple)) and clip and isinstance(clip[0], str)):
            wanted = [clip] if isinstance(clip, str) else list(clip)
            missing = [c for c in wanted if c not in names]
            if missing:
                raise KeyError(f"no clip named {missing} (have {names})")
            clip = [names.index(c) for c in wanted]
        return {"reset_clip": torch.as_tensor(clip), "reset_frame": torch.as_tensor(options.get("frame", 0))}

    def reset_tensors(self, *, seed: int | None = None, options: dict | None = None):
        """:meth:`reset` with torch tensors on the env's device."""
        if seed is not None and not isinstance(seed, (int, np.integer)):
            raise TypeError(f"reset(seed=...) takes one int for the whole batch (it seeds the batched env), got {seed!r}")
        super().reset(seed=None if seed is None else int(seed))
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        unknown = set(options) - {"clip", "frame"}
        if unknown:
            raise KeyError(f"unknown reset options {sorted(unknown)} (have 'clip', 'frame', 'reset_mask')")
        if seed is not None:
            self.env.set_seed(int(seed), static_seed=True)
            if self.env is not self.base_env:
                from rgmt.transforms import seed_transforms

                seed_transforms(self.env, int(seed) + 1)
        start = self._start_kwargs(options)
        if mask is not None:
            if self._td is None:
                raise RuntimeError("reset(options={'reset_mask': ...}) needs a full reset() first")
            m = torch.as_tensor(np.asarray(mask), device=self.device).reshape(self.num_envs).bool()
            td = self._td.clone().set("_reset", m.unsqueeze(-1))
            self._td = self.env.reset(td, **start)
            self._finished &= ~m
        else:
            self._td = self.env.reset(**start)
            self._finished.zero_()
        return self._obs_t(self._td), self._info_t(self._td, EPISODE_KEYS)

    def step_tensors(self, actions: torch.Tensor):
        """:meth:`step` with torch tensors on the env's device: ``(obs, reward, terminated,
        truncated, info)``; in SAME_STEP mode ``info["final_obs"]`` is a dict of ``[N, ...]``
        tensors (the finished rows' last observations, other rows unspecified) with mask
        ``info["_final_obs"]``, and ``info["final_info"]`` the step info of all rows."""
        if self._td is None:
            raise RuntimeError("call reset() before step()")
        a = torch.as_tensor(actions, device=self.device, dtype=torch.float32)
        if a.shape != (self.num_envs, keys.NUM_ACTIONS):
            raise ValueError(f"actions must have shape {(self.num_envs, keys.NUM_ACTIONS)}, got {tuple(a.shape)}")
        td = self._td.set(keys.ACTION, a)
        if self.autoreset_mode == AutoresetMode.DISABLED:
            if bool(self._finished.any()):
                raise RuntimeError(
                    f"envs {self._finished.nonzero().flatten().tolist()} finished their episode and autoreset is DISABLED: "
                    "call reset(options={'reset_mask': mask}) for them before the next step"
                )
            stored = self.env.step(td)
            self._td = step_mdp(stored, keep_other=True)
        else:
            stored, self._td = self.env.step_and_maybe_reset(td)
        nxt = stored.get("next")
        n = self.num_envs
        reward = nxt.get("reward").reshape(n)
        terminated = nxt.get("terminated").reshape(n)
        truncated = nxt.get("truncated").reshape(n)
        done = terminated | truncated
        step_info = self._info_t(nxt, STEP_KEYS + EPISODE_KEYS)
        if self.autoreset_mode == AutoresetMode.DISABLED:
            self._finished = done.clone()
            return self._obs_t(self._td), reward, terminated, truncated, step_info
        info = self._info_t(self._td, EPISODE_KEYS)  # the episode running now (the new one on finished rows)
        info.update({k: v for k, v in step_info.items() if k not in info})
        info["final_obs"], info["_final_obs"] = self._obs_t(nxt), done
        info["final_info"] = step_info
        return self._obs_t(self._td), reward, terminated, truncated, info

    # ------------------------------------------------------------------ gymnasium API (numpy)
    @staticmethod
    def _np(t: torch.Tensor) -> np.ndarray:
        return t.detach().to("cpu").numpy().copy()

    def _np_obs(self, obs: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
        return {k: self._np(v) for k, v in obs.items()}

    def _np_info(self, info: dict[str, torch.Tensor], mask: np.ndarray | None = None) -> dict[str, Any]:
        full = np.ones(self.num_envs, dtype=np.bool_) if mask is None else mask
        out: dict[str, Any] = {}
        for k, v in info.items():
            out[k], out["_" + k] = self._np(v), full
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.reset_tensors(seed=seed, options=options)
        return self._np_obs(obs), self._np_info(info)

    def step(self, actions):
        obs, reward, terminated, truncated, info = self.step_tensors(torch.as_tensor(np.asarray(actions, dtype=np.float32)))
        terminated, truncated = self._np(terminated), self._np(truncated)
        out_obs = self._np_obs(obs)
        if self.autoreset_mode == AutoresetMode.DISABLED:
            return out_obs, self._np(reward), terminated, truncated, self._np_info(info)
        done = terminated | truncated
        final_obs = info.pop("final_obs")
        info.pop("_final_obs")
        final_info = info.pop("final_info")
        running = {k: info.pop(k) for k in EPISODE_KEYS}
        out_info = self._np_info(running)
        out_info.update(self._np_info(info, mask=~done))  # this step's terms belong to the finished episode there
        if done.any():
            # gymnasium's SAME_STEP format: one entry per finished row (a loop over those rows only)
            finished = self._np_obs(final_obs)
            fo = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done):
                fo[i] = {k: v[i] for k, v in finished.items()}
            out_info["final_obs"], out_info["_final_obs"] = fo, done
            out_info["final_info"], out_info["_final_info"] = self._np_info(final_info, mask=done), done
        return out_obs, self._np(reward), terminated, truncated, out_info

    def close_extras(self, **kwargs):
        if not getattr(self.base_env, "is_closed", True):
            self.env.close()

    def __repr__(self) -> str:
        return (f"G1TrackingVectorEnv(num_envs={self.num_envs}, observations={self.observations!r}, "
                f"autoreset={self.autoreset_mode.value})")


class TorchVectorEnv(VectorWrapper):
    """Torch tensors in and out (on the env's device) for a :class:`G1TrackingVectorEnv`, with no
    numpy round trip: observations are dicts of ``[N, ...]`` tensors, rewards and flags ``[N]``
    tensors, and ``info["final_obs"]`` a dict of batched tensors masked by ``info["_final_obs"]``.

    >>> envs = TorchVectorEnv(gymnasium.make_vec("rgmt/G1Tracking-v0", num_envs=64))
    >>> obs, info = envs.reset(seed=0); obs["proprio"].shape
    torch.Size([64, 93])
    """

    def __init__(self, env: VectorEnv):
        super().__init__(env)
        if not isinstance(env.unwrapped, G1TrackingVectorEnv):
            raise TypeError(f"TorchVectorEnv wraps a G1TrackingVectorEnv, got {type(env.unwrapped).__name__}")

    @property
    def device(self) -> torch.device:
        return self.env.unwrapped.device

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return self.env.unwrapped.reset_tensors(seed=seed, options=options)

    def step(self, actions: torch.Tensor):
        return self.env.unwrapped.step_tensors(actions)
