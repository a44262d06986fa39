"""The default CPU backend: every world's control step runs inside MuJoCo's own C thread pool.

Built on :class:`mujoco.batch.Batch` (MuJoCo >= 4.0): each world is one row of
``mjSTATE_INTEGRATION`` state (time, qpos, qvel, warm start, ctrl, xfrc_applied, ...), so warm
starts and the assist wrench are carried per world without Python touching a world; one call
steps all worlds ``decimation`` times on ``nthread`` C threads with the GIL released, and copies
out, in the same pass, the derived fields the env reads (``xpos``, ``xquat``, ``cvel``,
``subtree_com``, ``cfrc_ext``). Resets, pushes and recovery settling are calls on subsets of rows.
Per-world model parameters are the batch's expanded model fields.

Why not ``mujoco.rollout`` with sensors added for the body poses, velocities and contact forces:
a rollout returns ``mjSTATE_FULLPHYSICS``, which has no warm start, so every control step would
start the constraint solver cold (different physics from a continued ``mj_step``), and the added
sensors would change ``nsensordata`` of the model the env and the renderer see. The batch copies
MuJoCo's own arrays out instead and is bit-identical to a loop of ``mj_step`` per world
(``tests/test_sim_batch.py`` checks it against :class:`~rgmt.envs.sim.mujoco_threads.MujocoCpuBackend`).

Contact forces come from ``cfrc_ext``, which ``mj_step`` fills only when the model has a sensor
that needs ``mj_rnePostConstraint`` (rgmt's G1 has its IMU accelerometer); a model without one is
refused with a clear error rather than read as zero contact.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
import torch
from mujoco import batch as mj_batch
from torch import Tensor

from rgmt.envs.sim.base import (CLOCK_EPOCH, HostStateCache, ModelRandomization, SimState, armature_rows, delay_segments,
                                state_from_mujoco)

# sensors whose evaluation makes mj_step run mj_rnePostConstraint (and so fill cfrc_ext)
_RNE_POST_SENSORS = {
    int(mujoco.mjtSensor.mjSENS_ACCELEROMETER), int(mujoco.mjtSensor.mjSENS_FORCE), int(mujoco.mjtSensor.mjSENS_TORQUE),
    int(mujoco.mjtSensor.mjSENS_FRAMELINACC), int(mujoco.mjtSensor.mjSENS_FRAMEANGACC),
}
_DERIVED = ("xpos", "xquat", "cvel", "subtree_com", "cfrc_ext")


def computes_contact_forces(model: mujoco.MjModel) -> bool:
    """Whether ``mj_step`` fills ``cfrc_ext`` for ``model`` (an enabled acceleration-stage sensor)."""
    if model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_SENSOR):
        return False
    return any(int(t) in _RNE_POST_SENSORS for t in model.sensor_type)


def _np(x: Tensor) -> np.ndarray:
    return x.detach().to("cpu", torch.float64).numpy()


class MujocoBatchBackend(HostStateCache):
    """CPU MuJoCo stepped by :class:`mujoco.batch.Batch`. See the module docstring."""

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
        if not computes_contact_forces(model):
            raise ValueError(
                "the 'mujoco' simulator backend reads contact forces from cfrc_ext, which mj_step computes only for "
                "models with an enabled accelerometer, force, torque, framelinacc or frameangacc sensor; add one "
                "(e.g. <accelerometer site=.../>, as rgmt's G1 has on its pelvis IMU) or use sim='mujoco_threads'"
            )
        self.model = model
        self.num_envs = n = int(num_envs)
        self.decimation = int(decimation)
        self.physics_dt = float(model.opt.timestep)
        self.device = torch.device(device)
        self.max_joint_velocity = float(max_joint_velocity)
        self.per_env_models = bool(per_env_models)
        threads = num_threads or min(os.cpu_count() or 1, n)
        self.num_threads = max(1, min(int(threads), n))
        self.batch = b = mj_batch.Batch(model, n, nthread=self.num_threads)
        # derived fields are copied out only once bound: bind them before the first call
        self._out = {k: b.bind(k) for k in _DERIVED}
        self._qpos, self._qvel, self._time = b.bind("qpos"), b.bind("qvel"), b.bind("time")
        self._ctrl, self._xfrc = b.bind("ctrl"), b.bind("xfrc_applied")
        self._xfrc_set = False  # whether any xfrc row may be non-zero
        self._raised = np.zeros(n, dtype=bool)  # MuJoCo raised in a reset or settle: flagged at the next step
        self._state: SimState | None = None
        self._models: dict[int, mujoco.MjModel] = {}
        self._datas: dict[int, mujoco.MjData] = {}
        self.datas = _WorldRows(self)
        # a reset world's row (mj_resetData), written with numpy instead of a batch call; the
        # randomised fields (friction, masses, COM, gains) do not enter it
        d = mujoco.MjData(model)
        spec = int(mujoco.mjtState.mjSTATE_INTEGRATION)
        self._reset_row = np.zeros(mujoco.mj_stateSize(model, spec))
        mujoco.mj_getState(model, d, self._reset_row, spec)
        self._reset_row[b._component(mujoco.mjtState.mjSTATE_TIME)[0]] = CLOCK_EPOCH
        if self._reset_row.shape != b.state.shape[1:]:
            raise RuntimeError(f"batch state rows hold {b.state.shape[1]} numbers, mjSTATE_INTEGRATION {self._reset_row.size}")
        b.state[:] = self._reset_row
        self._call(b.forward, None)

    # ------------------------------------------------------------------ helpers
    def _call(self, fn, ids: np.ndarray | None, **kwargs) -> np.ndarray:
        """Run a batch call on rows ``ids``; returns the rows MuJoCo raised in (they kept their state)."""
        self._state = None  # every call changes the worlds
        try:
            fn(ids=ids, **kwargs)
        except mj_batch.SimulationError as err:
            raised = np.asarray(err.ids, dtype=np.int64)
            self._raised[raised] = True
            return raised
        return np.zeros(0, dtype=np.int64)

    def _rows(self, env_ids: Tensor) -> tuple[np.ndarray, np.ndarray]:
        """Sorted row ids (the batch needs them sorted) and the order that sorts the caller's rows."""
        ids = env_ids.detach().cpu().numpy().astype(np.int64).reshape(-1)
        order = np.argsort(ids, kind="stable")
        ids = ids[order]
        if len(ids) > 1 and not (ids[1:] > ids[:-1]).all():
            raise ValueError(f"env_ids must not repeat a world, got {env_ids.tolist()}")
        if len(ids) and (ids[0] < 0 or ids[-1] >= self.num_envs):
            raise IndexError(f"env_ids must be in [0, {self.num_envs}), got {env_ids.tolist()}")
        return ids, order

    # ------------------------------------------------------------------ interface
    def step(self, ctrl: Tensor, xfrc: Tensor | None = None, ctrl_prev: Tensor | None = None,
             delay: Tensor | None = None) -> Tensor:
        if xfrc is not None:
            self._xfrc[:] = _np(xfrc).reshape(self._xfrc.shape)
            self._xfrc_set = True
        elif self._xfrc_set:
            self._xfrc[:] = 0.0
            self._xfrc_set = False
        # MuJoCo silently resets a world whose state or accelerations went bad (mjWARN_BADQACC /
        # BADQPOS / BADQVEL), which sets its time back to 0; clocks start at CLOCK_EPOCH, so a
        # clock below its value before the step reveals the reset.
        t0 = self._time.copy()
        if delay is None:
            self._ctrl[:] = _np(ctrl)
            self._call(self.batch.step, None, nstep=self.decimation)
        else:  # one batch call per run of physics steps in which no world's target changes
            new, prev = _np(ctrl), _np(ctrl_prev)
            for _, count, late in delay_segments(delay.detach().cpu().numpy(), self.decimation):
                self._ctrl[:] = np.where(late[:, None], prev, new)
                self._call(self.batch.step, None, nstep=count)
        q, v = self._qpos, self._qvel
        bad = (self._time < t0) | ~np.isfinite(q).all(1) | ~np.isfinite(v).all(1)
        bad |= np.abs(np.nan_to_num(v, nan=0.0)).max(1) > self.max_joint_velocity
        # an mju_error in a world (this step, or its last reset or settling): it kept its old
        # state, so it is reported unstable and the env resets it
        bad |= self._raised
        self._raised[:] = False
        return torch.from_numpy(bad).to(self.device)

    def set_state(self, env_ids: Tensor, qpos: Tensor, qvel: Tensor, reset: bool = True) -> None:
        ids, order = self._rows(env_ids)
        if not len(ids):
            return
        if reset:  # clears warm starts, controls and applied forces, as mj_resetData
            self.batch.state[ids] = self._reset_row
            self.batch.warning[ids] = 0
        self._qpos[ids] = _np(qpos)[order]
        self._qvel[ids] = _np(qvel)[order]
        self._call(self.batch.forward, ids)

    def settle(self, env_ids: Tensor, ctrl: Tensor, num_steps: int, clearance: Tensor | None = None) -> None:
        """``clearance`` [k] (m): lift each world first so that its lowest body origin is that
        high above the floor (no start inside it), then ``num_steps`` physics steps, one call."""
        ids, order = self._rows(env_ids)
        if not len(ids) or (num_steps <= 0 and clearance is None):
            return
        if clearance is not None:  # xpos is current: every state write ends with mj_forward
            h = _np(clearance).reshape(-1)[order]
            self._qpos[ids, 2] += h - self._out["xpos"][ids, 1:, 2].min(1)
        self._ctrl[ids] = _np(ctrl)[order]
        self._xfrc[ids] = 0.0
        if num_steps > 0:  # the forward pass at the new state in the same call
            self._call(self.batch.step, ids, nstep=int(num_steps), stage=mujoco.mjtStage.mjSTAGE_ACC)
        v = self._qvel[ids]
        clipped = np.clip(np.nan_to_num(v), -self.max_joint_velocity, self.max_joint_velocity)
        redo = ids[(clipped != v).any(1) | (num_steps <= 0)]
        if len(redo):
            self._qvel[ids] = clipped
            self._call(self.batch.forward, redo)

    def _convert_state(self, rows: np.ndarray | None = None) -> SimState:
        o = self._out
        return state_from_mujoco(self._qpos, self._qvel, o["xpos"], o["xquat"], o["cvel"], o["subtree_com"][:, 1],
                                 o["cfrc_ext"], self.device, rows)

    def randomize_model(self, params: ModelRandomization) -> None:
        """Write per-world parameters into the batch's expanded model fields (startup only)."""
        if not self.per_env_models and self.num_envs > 0:
            raise RuntimeError("randomize_model needs per-world models: build the backend with per_env_models=True")
        base, b = self.model, self.batch
        geoms = params.geom_ids.cpu().numpy()
        friction, com, mass = _np(params.foot_friction), _np(params.com_offset), _np(params.mass_scale)
        kp, kd, body = _np(params.kp_scale), _np(params.kd_scale), params.com_body
        b.expand("geom_friction")[:, geoms, 0] = friction[:, None]
        b.expand("body_ipos")[:, body] = base.body_ipos[body] + com
        b.expand("body_mass")[:, 1:] = base.body_mass[1:] * mass[:, 1:]
        b.expand("body_inertia")[:, 1:] = base.body_inertia[1:] * mass[:, 1:, None]
        b.expand("actuator_gainprm")[:, :, 0] = base.actuator_gainprm[:, 0] * kp
        bias = b.expand("actuator_biasprm")
        bias[:, :, 1] = base.actuator_biasprm[:, 1] * kp
        bias[:, :, 2] = base.actuator_biasprm[:, 2] * kd
        if params.added_mass is not None:
            b.expand("body_mass")[:, body] += _np(params.added_mass)
        if params.effort_scale is not None:
            b.expand("actuator_forcerange")[:] = base.actuator_forcerange * _np(params.effort_scale)[:, :, None]
        if params.armature_scale is not None:
            b.expand("dof_armature")[:, 6:] = base.dof_armature[6:] * armature_rows(params.armature_scale, base)
        self._models.clear()

    def world_model(self, index: int) -> mujoco.MjModel:
        """World ``index``'s model (nominal plus its randomised fields), built once (rendering)."""
        if index not in self._models:
            self._models[index] = self.batch.get_model(int(index))
        return self._models[index]

    def world_data(self, index: int) -> mujoco.MjData:
        """A snapshot of world ``index`` with its kinematics (rendering; writes to it are not
        simulated: write state through ``datas[index]`` or :meth:`set_state`)."""
        m = self.world_model(index)
        d = self._datas.get(index)
        d = self._datas[index] = self.batch.get_data(int(index), d)
        mujoco.mj_forward(m, d)
        return d

    def close(self) -> None:
        """Free the batch (its threads and rows); the bound arrays are views into it, so they go first."""
        self._models.clear()
        self._datas.clear()
        self._out = self._qpos = self._qvel = self._time = self._ctrl = self._xfrc = None
        self.batch = None


class _WorldRows:
    """``backend.datas[i]``: world ``i``'s rows of the batch, with MjData's field names.

    State fields (qpos, qvel, ctrl, ...) are writable views: a write is the world's state at the
    next call, as a write to a world's MjData is for the thread backend. Derived fields (xpos,
    cfrc_ext, ...) are those of the world's last call.
    """

    def __init__(self, backend: MujocoBatchBackend):
        self._backend = backend

    def __len__(self) -> int:
        return self._backend.num_envs

    def __getitem__(self, index: int) -> "_WorldRow":
        if not -len(self) <= index < len(self):
            raise IndexError(f"world {index} out of range for {len(self)} worlds")
        return _WorldRow(self._backend, index % len(self))


class _WorldRow:
    def __init__(self, backend: MujocoBatchBackend, index: int):
        object.__setattr__(self, "_b", backend)
        object.__setattr__(self, "_i", index)

    def __getattr__(self, name: str) -> np.ndarray:
        return self._b.batch.bind(name)[self._i]

    def __setattr__(self, name: str, value) -> None:
        self._b.batch.bind(name)[self._i] = value
        self._b._state = None
