"""The simulator interface the env talks to, and the batched state it reads.

The env talks to physics only through :class:`SimBackend`, a deliberately small interface:

=========================  ====================================================================
``step(ctrl, xfrc,          ``decimation`` physics steps with joint targets ``ctrl`` [N, nu] and
ctrl_prev, delay)``         external body wrenches ``xfrc`` [N, nbody, 6] (world frame, force
                            then torque, as MuJoCo's ``xfrc_applied``); returns ``unstable`` [N].
                            With ``delay`` [N] (physics steps, 0..decimation) the first
                            ``delay[i]`` steps of world ``i`` are driven by ``ctrl_prev[i]``: a
                            target that arrives within the control step (sensor-to-torque latency)
``set_state(ids, q, v)``    overwrite qpos/qvel of rows ``ids`` and recompute their kinematics
                            (``reset=True`` also clears warm starts, warnings and forces)
``settle(ids, ctrl, n, h)`` let rows ``ids`` fall/settle for ``n`` physics steps (recovery starts),
                            first lifted so that their lowest body origin is ``h`` [k] above z = 0
``randomize_model(r)``      write per-world model parameters (:class:`ModelRandomization`) once,
                            before the first reset
``state``                   a :class:`SimState` of batched tensors on the env's device
``state_rows(ids)``         the same for rows ``ids`` only
``world_model(i)``          host ``MjModel`` / ``MjData`` of world ``i`` with its current state and
``world_data(i)``           kinematics (rendering and inspection; never on the hot path)
=========================  ====================================================================

Backends live beside this module, one per file; :func:`rgmt.envs.sim.make_sim_backend` picks one
by name (``G1TrackingEnvConfig.sim``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np
import torch
from torch import Tensor

# Simulated time a world starts from (s). MuJoCo's automatic reset of a diverged world sets d.time to 0,
# so a clock below its value before a step reveals that reset.
CLOCK_EPOCH = 1.0e4


@dataclass
class SimState:
    """Batched physics state as torch tensors (world frame, wxyz quaternions)."""

    qpos: Tensor  # [N, nq]
    qvel: Tensor  # [N, nv] (free joint: linear world, angular body frame; MuJoCo convention)
    body_pos_w: Tensor  # [N, nbody-1, 3] bodies 1.. (world body dropped)
    body_quat_w: Tensor  # [N, nbody-1, 4]
    body_lin_vel_w: Tensor  # [N, nbody-1, 3] velocity of each body's origin
    body_ang_vel_w: Tensor  # [N, nbody-1, 3]
    contact_force: Tensor  # [N, nbody-1] norm of the external contact force on each body (N)

    def rows(self, ids: Tensor) -> "SimState":
        return SimState(**{k: v[ids] for k, v in self.__dict__.items()})


@dataclass
class ModelRandomization:
    """Per-world model parameters drawn by :class:`~rgmt.envs.randomization.DomainRandomizer`.

    ``geom_ids`` are the foot collision geoms whose sliding friction is replaced; scales multiply
    the nominal model's values (masses and inertias together, so the radius of gyration is kept).
    """

    geom_ids: Tensor  # [G] long
    foot_friction: Tensor  # [N] sliding friction of those geoms
    com_body: int  # body whose COM is offset (the torso)
    com_offset: Tensor  # [N, 3] m
    mass_scale: Tensor  # [N, nbody] (index 0, the world body, is ignored)
    kp_scale: Tensor  # [N, nu]
    kd_scale: Tensor  # [N, nu]
    # a payload on com_body: kg added to its mass at its (offset) COM, so its inertia about the COM
    # stays (a compact load); None: none
    added_mass: Tensor | None = None  # [N]
    effort_scale: Tensor | None = None  # [N, nu] multiplies the actuators' force limits; None: nominal
    armature_scale: Tensor | None = None  # [N, nv - 6] multiplies each joint dof's armature; None: nominal


class SimBackend(Protocol):
    """What the env needs from a simulator: N worlds of one model, stepped a control step at a time,
    their state read and written as batched torch tensors (``mujoco``, ``mujoco_threads``, ``warp``)."""

    num_envs: int
    decimation: int
    physics_dt: float
    device: torch.device
    model: mujoco.MjModel

    def step(self, ctrl: Tensor, xfrc: Tensor | None = None, ctrl_prev: Tensor | None = None,
             delay: Tensor | None = None) -> Tensor: ...

    def set_state(self, env_ids: Tensor, qpos: Tensor, qvel: Tensor, reset: bool = True) -> None: ...

    def settle(self, env_ids: Tensor, ctrl: Tensor, num_steps: int, clearance: Tensor | None = None) -> None: ...

    def push(self, mask: Tensor, dqvel: Tensor) -> None:
        """Add ``dqvel`` [N, nv] to the velocities of the rows where ``mask`` [N] (an interval push:
        no reset, the other rows untouched). A GPU backend must not read ``mask`` back."""
        ...

    @property
    def state(self) -> SimState: ...

    def randomize_model(self, params: ModelRandomization) -> None: ...

    def state_rows(self, env_ids: Tensor) -> SimState: ...

    def world_model(self, index: int) -> mujoco.MjModel: ...

    def world_data(self, index: int) -> mujoco.MjData: ...

    def close(self) -> None: ...


def state_from_mujoco(qpos, qvel, xpos, xquat, cvel, root_com, cfrc_ext, device, rows=None) -> SimState:
    """A :class:`SimState` from MuJoCo's own per-world arrays (numpy, worlds first), rows ``rows``.

    Shared by the CPU backends so that equal MuJoCo numbers give equal states. ``cvel`` is the
    spatial velocity at the tree root's subtree COM (``root_com`` [N, 3]); it is shifted to each
    body origin here. ``contact_force`` is the norm of the force part of ``cfrc_ext``.
    """
    sel = slice(None) if rows is None else rows
    t = lambda a: torch.from_numpy(np.asarray(a[sel], dtype=np.float32)).to(device)  # noqa: E731
    xp = t(xpos)[:, 1:]
    cv = t(cvel)[:, 1:]
    ang = cv[..., :3]
    lin = cv[..., 3:] + torch.linalg.cross(ang, xp - t(root_com).unsqueeze(1))
    return SimState(
        qpos=t(qpos),
        qvel=t(qvel),
        body_pos_w=xp,
        body_quat_w=t(xquat)[:, 1:],
        body_lin_vel_w=lin,
        body_ang_vel_w=ang,
        contact_force=t(cfrc_ext)[:, 1:, 3:].norm(dim=-1),
    )


def armature_rows(scale: Tensor, model: mujoco.MjModel) -> np.ndarray:
    """``ModelRandomization.armature_scale`` as numpy [N, nv - 6], checked against the model's joint dofs."""
    a = scale.detach().to("cpu", torch.float64).numpy()
    if a.shape[-1] != model.nv - 6:
        raise ValueError(f"armature_scale has {a.shape[-1]} values per world; the model has {model.nv - 6} joint dofs")
    return a


def delay_segments(delay: np.ndarray, decimation: int) -> list[tuple[int, int, np.ndarray]]:
    """A control step with per-world target delays ``delay`` [N] (physics steps) as runs of physics
    steps in which every world holds one control: ``(first, count, late)`` with ``late`` [N] the
    worlds still on their previous target. Only the distinct delays cut the step, so a batch
    with no delay (or all worlds at one) is a single run."""
    d = np.clip(np.asarray(delay, dtype=np.int64).reshape(-1), 0, decimation)
    cuts = sorted({0, decimation} | set(d[(d > 0) & (d < decimation)].tolist()))
    return [(a, b - a, d > a) for a, b in zip(cuts[:-1], cuts[1:])]


class HostStateCache:
    """``state`` / ``state_rows`` for CPU backends: host buffers are converted to torch once per
    change of the worlds (every call that changes them sets ``self._state = None``)."""

    _state: SimState | None = None

    def _convert_state(self, rows: np.ndarray | None = None) -> SimState:
        raise NotImplementedError

    def push(self, mask: Tensor, dqvel: Tensor) -> None:
        """``SimBackend.push`` as a write of the pushed rows only (reading the mask is free on the host)."""
        ids = mask.reshape(-1).nonzero().squeeze(-1)
        if ids.numel() == 0:
            return
        st = self.state_rows(ids)
        self.set_state(ids, st.qpos, st.qvel + dqvel[ids].to(st.qvel), reset=False)

    @property
    def state(self) -> SimState:
        """Batched state, converted once per change of the worlds (cached until the next change)."""
        if self._state is None:
            self._state = self._convert_state()
        return self._state

    def state_rows(self, env_ids: Tensor) -> SimState:
        """The state of rows ``env_ids`` only (cheaper than ``state`` right after a few resets)."""
        if self._state is not None:
            return self._state.rows(env_ids)
        return self._convert_state(env_ids.detach().cpu().numpy())

