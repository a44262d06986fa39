"""The reference CPU backend (``sim="mujoco_threads"``): ``mj_step`` per world from a Python thread pool.

One ``MjData`` per world; each thread owns a contiguous chunk of worlds. ``mj_step`` releases the
GIL, but the Python work between calls does not, so it does not scale with cores, and the
default ``"mujoco"`` backend (:mod:`rgmt.envs.sim.mujoco_batch`) replaced it. It stays as the
reference that backend is tested against (``tests/test_sim_batch.py``): the plainest mapping of
:class:`~rgmt.envs.sim.base.SimBackend` onto MuJoCo's C API, one live ``MjData`` per world.
"""

from __future__ import annotations

import copy
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Sequence

import mujoco
import numpy as np
import torch
from torch import Tensor

from rgmt.envs.sim.base import (CLOCK_EPOCH as _CLOCK_EPOCH, HostStateCache, ModelRandomization, SimState, armature_rows,
                                state_from_mujoco)


class MujocoCpuBackend(HostStateCache):
    """CPU MuJoCo, multi-threaded over worlds. See the module docstring for the interface."""

    def __init__(
        self,
        model: mujoco.MjModel,
        num_envs: int,
        decimation: int = 4,
        device: torch.device | str = "cpu",
        num_threads: int | None = None,
        max_joint_velocity: float = 200.0,
        per_env_models: bool = False,
    ):
        self.model = model
        self.num_envs = int(num_envs)
        self.decimation = int(decimation)
        self.physics_dt = float(model.opt.timestep)
        self.device = torch.device(device)
        self.max_joint_velocity = float(max_joint_velocity)
        # Per-env model copies allow domain randomisation of model parameters (friction, mass, gains).
        self.models: list[mujoco.MjModel] = [copy.deepcopy(model) for _ in range(num_envs)] if per_env_models else [model] * num_envs
        self.datas = [mujoco.MjData(m) for m in self.models]
        nb = model.nbody
        n = self.num_envs
        # Host buffers the worker threads write into; torch views share their memory.
        self._qpos = np.zeros((n, model.nq))
        self._qvel = np.zeros((n, model.nv))
        self._xpos = np.zeros((n, nb, 3))
        self._xquat = np.zeros((n, nb, 4))
        self._cvel = np.zeros((n, nb, 6))
        self._root_com = np.zeros((n, 3))
        self._cfrc = np.zeros((n, nb, 6))
        self._bad = np.zeros(n, dtype=bool)
        self._ctrl = np.zeros((n, model.nu))
        self._ctrl_prev, self._delay = np.zeros((n, model.nu)), None  # a step's late targets (step's delay)
        self._xfrc = np.zeros((n, nb, 6))
        self._use_xfrc = False  # write xfrc rows in this step
        self._xfrc_set = False  # the last step applied a wrench
        self._state: SimState | None = None
        threads = num_threads or min(os.cpu_count() or 1, n)
        self.num_threads = max(1, min(int(threads), n))
        self._chunks = [c for c in np.array_split(np.arange(n), self.num_threads) if len(c)]
        self._pool = ThreadPoolExecutor(max_workers=self.num_threads, thread_name_prefix="rgmt-sim")
        for d, m in zip(self.datas, self.models):
            mujoco.mj_resetData(m, d)
            d.time = _CLOCK_EPOCH
        self.forward(np.arange(n))

    # ------------------------------------------------------------------ worker helpers
    def _read(self, i: int) -> None:
        d = self.datas[i]
        self._qpos[i] = d.qpos
        self._qvel[i] = d.qvel
        self._xpos[i] = d.xpos
        self._xquat[i] = d.xquat
        self._cvel[i] = d.cvel
        self._root_com[i] = d.subtree_com[1]
        self._cfrc[i] = d.cfrc_ext

    def _step_chunk(self, chunk: np.ndarray) -> None:
        # MuJoCo silently resets a world whose state or accelerations went bad (mjWARN_BADQACC /
        # BADQPOS / BADQVEL); that reset sets d.time back to 0, and our clocks start at
        # _CLOCK_EPOCH, so a clock below its value before the step means the world was reset.
        # (Cheaper than reading warning counters, Python work under the GIL. NaN / exploding
        # velocities are checked for all worlds at once in step().)
        for i in chunk:
            d, m = self.datas[i], self.models[i]
            if self._use_xfrc:
                d.xfrc_applied[:] = self._xfrc[i]
            t0 = d.time
            late = int(self._delay[i]) if self._delay is not None else 0
            if late:  # the previous target drives the physics steps before the new one arrives
                d.ctrl[:] = self._ctrl_prev[i]
                mujoco.mj_step(m, d, nstep=late)
            if late < self.decimation:
                d.ctrl[:] = self._ctrl[i]
                mujoco.mj_step(m, d, nstep=self.decimation - late)
            mujoco.mj_rnePostConstraint(m, d)  # fills cfrc_ext (contact forces per body)
            self._bad[i] = d.time < t0
            self._read(i)

    def _forward_chunk(self, ids: np.ndarray) -> None:
        for i in ids:
            d, m = self.datas[i], self.models[i]
            mujoco.mj_forward(m, d)
            mujoco.mj_rnePostConstraint(m, d)
            self._read(i)

    def _settle_chunk(self, args) -> None:
        ids, ctrl, num_steps, clearance = args
        for k, i in enumerate(ids):
            d, m = self.datas[i], self.models[i]
            if clearance is not None:  # xpos is current: every state write ends with mj_forward
                d.qpos[2] += clearance[k] - d.xpos[1:, 2].min()
            d.ctrl[:] = ctrl[k]
            d.xfrc_applied[:] = 0.0
            for _ in range(num_steps):
                mujoco.mj_step(m, d)
            d.qvel[:] = np.clip(np.nan_to_num(d.qvel), -self.max_joint_velocity, self.max_joint_velocity)
            mujoco.mj_forward(m, d)
            mujoco.mj_rnePostConstraint(m, d)
            self._read(i)

    def _map(self, fn, items: Sequence) -> None:
        self._state = None  # every call that runs workers changes the worlds
        for _ in self._pool.map(fn, items):
            pass

    def _split(self, ids: np.ndarray) -> list[np.ndarray]:
        return [c for c in np.array_split(ids, min(self.num_threads, len(ids))) if len(c)]

    # ------------------------------------------------------------------ interface
    def step(self, ctrl: Tensor, xfrc: Tensor | None = None, ctrl_prev: Tensor | None = None,
             delay: Tensor | None = None) -> Tensor:
        self._ctrl[:] = ctrl.detach().to("cpu", torch.float64).numpy()
        self._delay = None if delay is None else np.clip(delay.detach().cpu().numpy().astype(np.int64), 0, self.decimation)
        if delay is not None:
            self._ctrl_prev = ctrl_prev.detach().to("cpu", torch.float64).numpy()
        # no wrench (None) is a zero wrench: a world's MjData keeps the last one, so clear it once
        self._use_xfrc = xfrc is not None or self._xfrc_set
        self._xfrc_set = xfrc is not None
        if xfrc is not None:
            self._xfrc[:] = xfrc.detach().to("cpu", torch.float64).numpy()
        elif self._use_xfrc:
            self._xfrc[:] = 0.0
        self._map(self._step_chunk, self._chunks)
        bad = self._bad | ~np.isfinite(self._qpos).all(1) | ~np.isfinite(self._qvel).all(1)
        bad |= np.abs(np.nan_to_num(self._qvel, nan=0.0)).max(1) > self.max_joint_velocity
        return torch.from_numpy(bad).to(self.device)

    def forward(self, env_ids) -> None:
        ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        if len(ids):
            self._map(self._forward_chunk, self._split(ids))

    def _set_chunk(self, args) -> None:
        ids, q, v, reset = args
        for k, i in enumerate(ids):
            d, m = self.datas[i], self.models[i]
            if reset:
                mujoco.mj_resetData(m, d)  # clears warm starts, warnings, applied forces
                d.time = _CLOCK_EPOCH
            d.qpos[:] = q[k]
            d.qvel[:] = v[k]
            mujoco.mj_forward(m, d)
            mujoco.mj_rnePostConstraint(m, d)
            self._read(i)

    def set_state(self, env_ids: Tensor, qpos: Tensor, qvel: Tensor, reset: bool = True) -> None:
        ids = env_ids.detach().cpu().numpy().astype(np.int64).reshape(-1)
        if not len(ids):
            return
        q = qpos.detach().to("cpu", torch.float64).numpy()
        v = qvel.detach().to("cpu", torch.float64).numpy()
        parts = np.array_split(np.arange(len(ids)), min(self.num_threads, len(ids)))
        self._map(self._set_chunk, [(ids[p], q[p], v[p], reset) for p in parts if len(p)])

    def settle(self, env_ids: Tensor, ctrl: Tensor, num_steps: int, clearance: Tensor | None = None) -> None:
        """``clearance`` [k] (m): lift each world first so that its lowest body origin is that
        high above the floor (no start inside it), in the same worker pass as the settling."""
        ids = env_ids.detach().cpu().numpy().astype(np.int64).reshape(-1)
        if not len(ids) or (num_steps <= 0 and clearance is None):
            return
        c = ctrl.detach().to("cpu", torch.float64).numpy()
        h = None if clearance is None else clearance.detach().to("cpu", torch.float64).numpy().reshape(-1)
        parts = np.array_split(np.arange(len(ids)), min(self.num_threads, len(ids)))
        self._map(self._settle_chunk, [(ids[p], c[p], int(num_steps), None if h is None else h[p]) for p in parts if len(p)])

    def _convert_state(self, rows: np.ndarray | None = None) -> SimState:
        return state_from_mujoco(self._qpos, self._qvel, self._xpos, self._xquat, self._cvel, self._root_com,
                                 self._cfrc, self.device, rows)

    def randomize_model(self, params: ModelRandomization) -> None:
        """Write per-world parameters into the per-world model copies (startup only)."""
        if self.models[0] is self.model and self.num_envs > 0:
            raise RuntimeError("randomize_model needs per-world models: build the backend with per_env_models=True")
        base = self.model
        geoms = params.geom_ids.cpu().numpy()
        np64 = lambda t: t.detach().to("cpu", torch.float64).numpy()  # noqa: E731
        friction, com, mass = np64(params.foot_friction), np64(params.com_offset), np64(params.mass_scale)
        kp, kd, b = np64(params.kp_scale), np64(params.kd_scale), params.com_body
        armature = None if params.armature_scale is None else armature_rows(params.armature_scale, base)
        for i, m in enumerate(self.models):  # once at startup; the hot path never edits models
            m.geom_friction[geoms, 0] = friction[i]
            m.body_ipos[b] = base.body_ipos[b] + com[i]
            m.body_mass[1:] = base.body_mass[1:] * mass[i, 1:]
            m.body_inertia[1:] = base.body_inertia[1:] * mass[i, 1:, None]
            m.actuator_gainprm[:, 0] = base.actuator_gainprm[:, 0] * kp[i]
            m.actuator_biasprm[:, 1] = base.actuator_biasprm[:, 1] * kp[i]
            m.actuator_biasprm[:, 2] = base.actuator_biasprm[:, 2] * kd[i]
            if params.added_mass is not None:
                m.body_mass[b] += np64(params.added_mass)[i]
            if params.effort_scale is not None:
                m.actuator_forcerange[:] = base.actuator_forcerange * np64(params.effort_scale)[i][:, None]
            if armature is not None:
                m.dof_armature[6:] = base.dof_armature[6:] * armature[i]

    def world_model(self, index: int) -> mujoco.MjModel:
        return self.models[index]

    def world_data(self, index: int) -> mujoco.MjData:
        return self.datas[index]

    def close(self) -> None:
        self._pool.shutdown(wait=True)

    def __del__(self):  # pragma: no cover - interpreter shutdown order varies
        try:
            self._pool.shutdown(wait=False)
        except Exception:
            pass
