"""The GPU backend: all worlds in one MuJoCo Warp ``Model``/``Data`` on the env's device.

Same interface and semantics as :class:`~rgmt.envs.sim.mujoco_threads.MujocoCpuBackend` (the
reference), built from the same ``MjModel`` (same solver, iterations, timestep); MJWarp computes
in float32. What differs, and why:

* **Views, streams.** The batched state is torch views of the Warp arrays (``wp.to_torch``, no
  copies). Torch work stays on torch's current stream; Warp launches run on Warp's stream for the
  device. Each call that launches Warp work first makes Warp's stream wait for torch's and then
  torch's wait for Warp's (``torch.cuda.ExternalStream`` on Warp's stream, events on the device,
  no host synchronisation), so the env reads and writes the views in order.
* **One graph per step.** The whole decimation (``decimation`` × ``mjw.step`` and one
  ``rne_postconstraint`` for the contact forces, plus the recovery bank's steps) is captured once
  as a CUDA graph and replayed, and so is the kinematics pass after state writes. Every write is
  in place (randomised model fields included), so array addresses never change and a graph is
  captured once per variant (bank live or not). The first use of each runs the same calls
  uncaptured (compiling the kernels). On Warp's CPU device the same code records and replays a
  Warp CPU graph (bit-identical to the plain calls, less Python per step), so the tests run the
  capture path too; only the streams are CUDA's alone.
* **Resets on the device.** ``set_state`` writes the rows with index ops on the views, clears those
  rows' warm starts, applied forces and overflow flags, and recomputes kinematics (kinematics,
  COM, velocities) for the batch; every other row's body state is restored afterwards, so a reset
  never moves another world. The contact forces of a reset row read zero until its next step (the
  env reads them only in ``step``); a recovery start from the bank carries the bank's forces.
* **Recovery starts from a bank** (see :meth:`MujocoWarpBackend.settle`): on the GPU one physics
  step moves every world, so settling a few rows in the main batch would cost ``settle_steps``
  full-batch steps. A side ``Data`` of ``bank_size`` worlds holds dropped poses settling in the
  background (stepped inside the same graph each control step); a settle request hands out the
  longest-settled bank states, moved to the requesting rows' position and heading (a flat floor
  makes that exact), and refills those bank slots with the requests themselves, so the starts
  follow the env's own distribution of random fallen poses, dropped and settled as on the CPU.
  ``recovery="exact"`` settles the requested poses themselves in the side batch instead
  (``settle_steps`` small-batch steps per call: exact, slower).
* **Overflow.** Contact and constraint buffers are sized per world (``nconmax``, ``njmax``); the
  per-world overflow flags MJWarp sets are read on the device after each step: such a world counts
  as unstable (and is reset), and every ``overflow_check_interval`` steps the host reads one flag
  and warns naming the setting to raise.
* **Divergence.** MJWarp does not reset diverged worlds itself; a world with NaN or
  ``|qvel| > max_joint_velocity`` is flagged in the returned ``unstable`` mask on the device.
"""

from __future__ import annotations

import copy
import math
import os
import warnings

import mujoco
import numpy as np
import torch
from torch import Tensor

from rgmt.envs.sim.base import CLOCK_EPOCH, ModelRandomization, SimState, armature_rows
from rgmt.math.quaternion import quat_apply, quat_from_euler_xyz, quat_mul, quat_yaw

# model fields written by randomize_model; one copy per world when per_env_models is set
_RANDOMIZED_FIELDS = ("geom_friction", "body_ipos", "body_mass", "body_inertia", "actuator_gainprm", "actuator_biasprm",
                      "actuator_forcerange", "dof_armature")
_INSTALL_HINT = "install them with `pip install 'rgmt[gpu]'` (or `pip install mujoco-warp warp-lang`), or use --env.sim mujoco"


def import_warp():
    """``(warp, mujoco_warp)``, or an ImportError that names the fix."""
    try:
        import mujoco_warp as mjw
        import warp as wp
    except ImportError as e:
        raise ImportError(f"sim='warp' needs the packages mujoco-warp and warp-lang ({e}); {_INSTALL_HINT}") from e
    if not os.environ.get("RGMT_WARP_VERBOSE"):  # Warp prints a line per kernel module loaded (hundreds)
        wp.config.quiet = True
        wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    return wp, mjw


def warp_device(wp, device: torch.device):
    """The Warp device matching a torch device, or a clear error when CUDA is not usable."""
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise RuntimeError(f"sim='warp' on {device}: torch sees no CUDA device (torch {torch.__version__}); "
                               "install a CUDA build of torch, or run on --device cpu")
        if not wp.is_cuda_available():
            raise RuntimeError(f"sim='warp' on {device}: warp-lang {wp.__version__} finds no CUDA driver; "
                               "install an NVIDIA driver that matches warp-lang's CUDA, or run on --device cpu")
        return wp.get_device(f"cuda:{device.index if device.index is not None else torch.cuda.current_device()}")
    if device.type == "cpu":
        return wp.get_device("cpu")
    raise ValueError(f"sim='warp' runs on cpu or cuda devices, not {device}")


class MujocoWarpBackend:
    """MuJoCo Warp, all worlds batched on one device. See the module docstring."""

    def __init__(
        self,
        model: mujoco.MjModel,
        num_envs: int,
        decimation: int = 4,
        device: torch.device | str = "cpu",
        num_threads: int | None = None,  # unused: Warp parallelises over worlds itself
        max_joint_velocity: float = 200.0,
        per_env_models: bool = False,
        nconmax: int = 64,
        njmax: int = 320,
        graph: bool = True,
        overflow_check_interval: int = 50,
        recovery: str = "bank",
        recovery_bank_size: int = 0,
    ):
        wp, mjw = import_warp()
        self._wp, self._mjw = wp, mjw
        if recovery not in ("bank", "exact"):
            raise ValueError(f"warp recovery must be 'bank' or 'exact', got {recovery!r}")
        self.model = model
        self.num_envs = n = int(num_envs)
        self.decimation = int(decimation)
        self.physics_dt = float(model.opt.timestep)
        device = torch.device(device)
        if device.type == "cuda" and device.index is None and torch.cuda.is_available():
            device = torch.device("cuda", torch.cuda.current_device())
        self.device = device
        self.max_joint_velocity = float(max_joint_velocity)
        self.per_env_models = bool(per_env_models)
        self.nconmax, self.njmax = int(nconmax), int(njmax)
        self.recovery = recovery
        self.bank_size = int(recovery_bank_size) if recovery_bank_size > 0 else max(8, min(512, n // 8))
        self.overflow_check_interval = max(1, int(overflow_check_interval)) if device.type == "cuda" else 1
        self._wpdev = warp_device(wp, device)
        self._cuda = device.type == "cuda"
        self._use_graph = bool(graph)
        self._host_models: dict[int, mujoco.MjModel] = {}
        self._ctrl_steps = self._ctrl_step_views = None  # per-physics-step controls, made at the first delayed step
        self._host_datas: dict[int, tuple[mujoco.MjModel, mujoco.MjData]] = {}

        with wp.ScopedDevice(self._wpdev):
            batch = {f: n for f in _RANDOMIZED_FIELDS} if self.per_env_models else None
            self.wm = mjw.put_model(model, batch_sizes=batch)
            self.wm.opt.warn_overflow = 0  # flags are still set; this backend reports them itself
            self.wd = mjw.make_data(model, nworld=n, nconmax=self.nconmax, njmax=self.njmax)
            self.bd = mjw.make_data(model, nworld=self.bank_size, nconmax=self.nconmax, njmax=self.njmax)
        if self._cuda:
            self._wstream = self._wpdev.stream
            self._wstream_torch = wp.stream_to_torch(self._wstream)
            wp.synchronize_device(self._wpdev)  # the uploads above ran on Warp's stream; torch reads next
        self.v = self._views(self.wd)  # torch views of the main batch (the env may read them)
        self._bv = self._views(self.bd)
        f32 = dict(device=device, dtype=torch.float32)
        # physics steps each bank slot has settled: known on the host (all changes are), so picking
        # the slots to hand out needs no read from the device
        self._bank_age = np.zeros(self.bank_size)
        self._bank_start = torch.zeros(self.bank_size, 3, **f32)  # x, y, heading of each slot's drop
        self._bank_live = False
        self._bank_steps = 0  # settle_steps of the requests the bank serves
        self._graphs: dict[tuple, object] = {}
        self._warm: set[tuple] = set()
        self._overflow_bits = torch.zeros(n, dtype=torch.int32, device=device)
        self._steps_since_check = 0
        self.overflow_count = 0  # overflow reports so far (read by tests and logs)
        from mujoco_warp import OverflowType as O

        self._overflow_mask = int(O.NEFC | O.NJMAX_NNZ | O.BROADPHASE | O.NARROWPHASE | O.CCD)
        self._overflow_names = {int(O.NEFC): "constraint rows (nefc > njmax): raise G1TrackingEnvConfig.warp.njmax (--env.warp.njmax)",
                                int(O.NJMAX_NNZ): "constraint Jacobian non-zeros: raise G1TrackingEnvConfig.warp.njmax (--env.warp.njmax)",
                                int(O.BROADPHASE): "broadphase pairs: raise G1TrackingEnvConfig.warp.nconmax (--env.warp.nconmax)",
                                int(O.NARROWPHASE): "contacts: raise G1TrackingEnvConfig.warp.nconmax (--env.warp.nconmax)",
                                int(O.CCD): "CCD contacts: raise G1TrackingEnvConfig.warp.nconmax (--env.warp.nconmax)"}
        self._state: SimState | None = None
        self._xfrc_set = False
        # every world starts at MuJoCo's default state (qpos0) with current kinematics, as the CPU backend
        self.v["time"].fill_(CLOCK_EPOCH)
        self._bv["time"].fill_(CLOCK_EPOCH)
        self._launch(self._kinematics)
        self._launch(self._kinematics_bank)

    # ------------------------------------------------------------------ plumbing
    def _views(self, d) -> dict[str, Tensor]:
        t = self._wp.to_torch
        names = ("qpos", "qvel", "ctrl", "xfrc_applied", "qacc_warmstart", "qfrc_applied", "time", "overflow",
                 "xpos", "xquat", "cvel", "subtree_com", "cfrc_ext")
        return {k: t(getattr(d, k), requires_grad=False) for k in names}

    def _launch(self, fn, key: tuple | None = None) -> None:
        """Run ``fn`` (Warp launches only); replayed from a graph when ``key`` is given. On CUDA it
        runs on Warp's stream, ordered after and before torch's current stream."""
        wp = self._wp
        if not self._cuda:
            with wp.ScopedDevice(self._wpdev):
                self._run(fn, key, None)
            return
        ts = torch.cuda.current_stream(self.device)
        self._wstream_torch.wait_stream(ts)
        with wp.ScopedDevice(self._wpdev), wp.ScopedStream(self._wstream):
            self._run(fn, key, self._wstream)
        ts.wait_stream(self._wstream_torch)

    def _run(self, fn, key: tuple | None, stream) -> None:
        """``fn`` plainly, or its graph: the first use runs uncaptured (compiling and loading the
        kernels), the second captures (CUDA graph; Warp's recorded graph on its CPU device, where
        capturing does not execute), every use from then on replays the capture."""
        wp = self._wp
        if key is None or not self._use_graph:
            fn()
        elif key not in self._warm:
            fn()
            self._warm.add(key)
        else:
            graph = self._graphs.get(key)
            if graph is None:
                # the warm-up run loaded every module fn uses: no load-all at capture
                with wp.ScopedCapture(device=self._wpdev, stream=stream, force_module_load=False) as capture:
                    fn()
                graph = self._graphs[key] = capture.graph
            wp.capture_launch(graph, stream=stream)

    def _kinematics(self) -> None:
        mjw, m, d = self._mjw, self.wm, self.wd
        mjw.kinematics(m, d)
        mjw.com_pos(m, d)
        mjw.com_vel(m, d)

    def _kinematics_bank(self) -> None:
        mjw, m, d = self._mjw, self.wm, self.bd
        mjw.kinematics(m, d)
        mjw.com_pos(m, d)
        mjw.com_vel(m, d)

    def _physics(self) -> None:
        mjw, m = self._mjw, self.wm
        for _ in range(self.decimation):
            mjw.step(m, self.wd)
        mjw.rne_postconstraint(m, self.wd)  # cfrc_ext: contact forces per body, as mj_rnePostConstraint
        if self._bank_live and self.recovery == "bank":
            for _ in range(self.decimation):
                mjw.step(m, self.bd)
            mjw.rne_postconstraint(m, self.bd)

    def _physics_delayed(self) -> None:
        """``_physics`` with a control per physics step, from ``_ctrl_steps`` (a late target)."""
        wp, mjw, m = self._wp, self._mjw, self.wm
        for ctrl in self._ctrl_steps:
            wp.copy(self.wd.ctrl, ctrl)
            mjw.step(m, self.wd)
        mjw.rne_postconstraint(m, self.wd)
        if self._bank_live and self.recovery == "bank":
            for _ in range(self.decimation):
                mjw.step(m, self.bd)
            mjw.rne_postconstraint(m, self.bd)

    def _settle_bank(self, num_steps: int):
        def run():
            for _ in range(num_steps):
                self._mjw.step(self.wm, self.bd)
            self._mjw.rne_postconstraint(self.wm, self.bd)
        return run

    # ------------------------------------------------------------------ interface
    def step(self, ctrl: Tensor, xfrc: Tensor | None = None, ctrl_prev: Tensor | None = None,
             delay: Tensor | None = None) -> Tensor:
        v = self.v
        v["ctrl"].copy_(ctrl.detach())
        physics, name = self._physics, "step"
        if delay is not None:  # each physics step's control, made on the device (nothing read back)
            if self._ctrl_steps is None:
                self._ctrl_steps = [self._wp.zeros_like(self.wd.ctrl) for _ in range(self.decimation)]
                self._ctrl_step_views = [self._wp.to_torch(c, requires_grad=False) for c in self._ctrl_steps]
            late = delay.to(self.device).reshape(-1, 1)
            new, prev = ctrl.detach().to(self.device, torch.float32), ctrl_prev.detach().to(self.device, torch.float32)
            for s, view in enumerate(self._ctrl_step_views):
                view.copy_(torch.where(late > s, prev, new))
            physics, name = self._physics_delayed, "step_delayed"
        if xfrc is not None:  # no wrench (None) is a zero wrench, as in the CPU backends
            v["xfrc_applied"].copy_(xfrc.detach())
        elif self._xfrc_set:
            v["xfrc_applied"].zero_()
        self._xfrc_set = xfrc is not None
        self._launch(physics, key=(name, self._bank_live and self.recovery == "bank"))
        self._state = None
        if self._bank_live and self.recovery == "bank":
            self._bank_age += self.decimation
        q, qv = v["qpos"], v["qvel"]
        bad = ~torch.isfinite(q).all(1) | ~torch.isfinite(qv).all(1)
        bad |= torch.nan_to_num(qv, nan=0.0).abs().amax(1) > self.max_joint_velocity
        ovf = v["overflow"] & self._overflow_mask
        self._overflow_bits |= ovf
        v["overflow"].zero_()
        self._steps_since_check += 1
        if self._steps_since_check >= self.overflow_check_interval:
            self._report_overflow()
        return bad | (ovf != 0)

    def _report_overflow(self) -> None:
        """One host read per ``overflow_check_interval`` steps: warn naming the setting to raise."""
        self._steps_since_check = 0
        flagged = self._overflow_bits != 0
        if not bool(flagged.any()):
            return
        bits = 0
        for bit in self._overflow_names:  # rare path: a few more reads are fine
            if bool(((self._overflow_bits & bit) != 0).any()):
                bits |= bit
        worlds = int(flagged.sum())
        self._overflow_bits.zero_()
        self.overflow_count += 1
        what = "; ".join(msg for bit, msg in self._overflow_names.items() if bits & bit)
        warnings.warn(f"MuJoCo Warp buffers overflowed in {worlds} world(s) (flagged unstable and reset): {what} "
                      f"(now nconmax={self.nconmax}, njmax={self.njmax} per world)", RuntimeWarning, stacklevel=3)

    def _write_rows(self, ids: Tensor, qpos: Tensor, qvel: Tensor, reset: bool) -> None:
        """Write rows and recompute kinematics; the other rows' body state is kept bit for bit."""
        v = self.v
        v["qpos"][ids] = qpos.to(self.device, torch.float32)
        v["qvel"][ids] = qvel.to(self.device, torch.float32)
        if reset:
            for k in ("qacc_warmstart", "qfrc_applied", "xfrc_applied", "overflow", "cfrc_ext"):
                v[k][ids] = 0
            v["time"][ids] = CLOCK_EPOCH
            self._overflow_bits[ids] = 0
        rows = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        rows[ids] = True
        self._update_kinematics(rows)

    def _update_kinematics(self, rows: Tensor) -> None:
        """Kinematics of the rows where ``rows`` [N] (just written); the others' body state is kept
        bit for bit (it belongs to the state before their last step)."""
        v = self.v
        keep = {k: v[k].clone() for k in ("xpos", "xquat", "cvel", "subtree_com")}
        self._launch(self._kinematics, key=("kinematics",))
        for k, old in keep.items():
            v[k].copy_(torch.where(rows.reshape(-1, *([1] * (old.dim() - 1))), v[k], old))
        self._state = None

    def push(self, mask: Tensor, dqvel: Tensor) -> None:
        """``set_state(ids, qpos[ids], qvel[ids] + dqvel[ids], reset=False)`` for ``ids`` where
        ``mask``, bit for bit, as masked writes of all rows: nothing read back, every step."""
        v = self.v
        m = mask.to(self.device).reshape(-1)
        v["qvel"].copy_(torch.where(m[:, None], v["qvel"] + dqvel.to(self.device, torch.float32), v["qvel"]))
        self._update_kinematics(m)

    def set_state(self, env_ids: Tensor, qpos: Tensor, qvel: Tensor, reset: bool = True) -> None:
        ids = env_ids.to(self.device).long().reshape(-1)
        if ids.numel() == 0:
            return
        self._write_rows(ids, qpos, qvel, reset)

    def settle(self, env_ids: Tensor, ctrl: Tensor, num_steps: int, clearance: Tensor | None = None) -> None:
        """Recovery starts for rows ``env_ids`` (their state was just written by ``set_state``).

        Bank mode: each row gets the state of the longest-settled bank slot (settled for
        ``num_steps`` physics steps or more with its own joint targets as ``ctrl``), rotated about
        z and moved so that its drop point and heading are the row's; the slot is then refilled
        with the row's requested pose (lifted to ``clearance``) and settles in the background. The
        first call fills the whole bank from its requests and settles it once (a one-off
        ``num_steps`` steps of the bank); a call that needs more slots than have settled
        ``num_steps`` steps first steps the bank for the missing steps, so a start is always
        settled. A slot is ready ``num_steps / decimation`` control steps after its refill, so the
        bank serves ``bank_size * decimation / num_steps`` recovery starts per control step (34 at
        the default 512 slots) without catching up; a call with more rows than slots (the first
        reset of a large batch) hands some slots to several rows, each moved to its own place.
        Exact mode settles the requested poses themselves.
        """
        ids = env_ids.to(self.device).long().reshape(-1)
        k = ids.numel()
        if k == 0 or (num_steps <= 0 and clearance is None):
            return
        v = self.v
        q = v["qpos"][ids].clone()
        if clearance is not None:  # kinematics are current: every state write ends with them
            q[:, 2] += clearance.to(self.device, torch.float32).reshape(-1) - v["xpos"][ids, 1:, 2].amin(1)
        ctrl = ctrl.to(self.device, torch.float32)
        if num_steps <= 0:  # only the lift, as the CPU backend: velocities kept (made finite, clipped)
            v["xfrc_applied"][ids] = 0
            qv = torch.nan_to_num(v["qvel"][ids]).clamp(-self.max_joint_velocity, self.max_joint_velocity)
            self._write_rows(ids, q, qv, reset=False)
            return
        start = torch.stack([q[:, 0], q[:, 1], quat_yaw(q[:, 3:7])], dim=-1)
        b = self.bank_size
        if self.recovery == "exact":
            for lo in range(0, k, b):  # chunks of the side batch, not worlds
                sl = slice(lo, min(k, lo + b))
                slots = torch.arange(sl.stop - sl.start, device=self.device)
                self._refill(slots, q[sl], ctrl[sl], start[sl])
                self._launch(self._settle_bank(int(num_steps)), key=("settle", int(num_steps)))
                self._hand_out(ids[sl], slots, start[sl])
            return
        if not self._bank_live or self._bank_steps != int(num_steps):
            fill = torch.arange(b, device=self.device) % k
            self._refill(torch.arange(b, device=self.device), q[fill], ctrl[fill], start[fill])
            self._launch(self._settle_bank(int(num_steps)))  # once
            self._bank_age[:] = num_steps
            self._bank_live, self._bank_steps = True, int(num_steps)
        order = np.argsort(-self._bank_age, kind="stable")[: min(k, b)]  # longest settled first
        short = int(num_steps - self._bank_age[order].min())
        if short > 0:  # more requests than settled slots: settle the whole bank the missing steps now
            self._launch(self._settle_bank(short))  # rare, and of varying length: not captured
            self._bank_age += short
        top = torch.as_tensor(order, device=self.device)
        slots = top.repeat(math.ceil(k / b))[:k] if k > b else top
        self._hand_out(ids, slots, start)
        self._refill(top, q[: top.numel()], ctrl[: top.numel()], start[: top.numel()])
        self._bank_age[order] = 0.0

    def _refill(self, slots: Tensor, qpos: Tensor, ctrl: Tensor, start: Tensor) -> None:
        bv = self._bv
        bv["qpos"][slots] = qpos
        bv["ctrl"][slots] = ctrl
        for key in ("qvel", "qacc_warmstart", "qfrc_applied", "xfrc_applied", "overflow"):
            bv[key][slots] = 0
        bv["time"][slots] = CLOCK_EPOCH
        self._bank_start[slots] = start

    def _hand_out(self, ids: Tensor, slots: Tensor, start: Tensor) -> None:
        """Rows ``ids`` take the settled states of ``slots``, moved onto their own drop point and
        heading (a rigid motion about z, which the flat floor leaves unchanged)."""
        bv = self._bv
        q = bv["qpos"][slots].clone()
        qv = torch.nan_to_num(bv["qvel"][slots]).clamp(-self.max_joint_velocity, self.max_joint_velocity)
        src = self._bank_start[slots]
        dyaw = start[:, 2] - src[:, 2]
        zero = torch.zeros_like(dyaw)
        rot = quat_from_euler_xyz(zero, zero, dyaw)
        offset = torch.cat([q[:, :2] - src[:, :2], zero[:, None]], dim=-1)
        q[:, :2] = start[:, :2] + quat_apply(rot, offset)[:, :2]
        q[:, 3:7] = quat_mul(rot, q[:, 3:7])
        qv[:, :3] = quat_apply(rot, qv[:, :3])  # world linear velocity; angular is in the body frame
        force = bv["cfrc_ext"][slots]
        force = torch.cat([quat_apply(rot[:, None], force[..., :3]), quat_apply(rot[:, None], force[..., 3:])], dim=-1)
        self._write_rows(ids, q, qv, reset=True)
        self.v["cfrc_ext"][ids] = force  # the settled contacts (only their norm is read)

    @property
    def state(self) -> SimState:
        """Batched state; qpos, qvel, body poses and angular velocities are views of the Warp arrays
        (no copies): they change with the next step or state write, so clone what must be kept."""
        if self._state is None:
            self._state = self._convert_state()
        return self._state

    def state_rows(self, env_ids: Tensor) -> SimState:
        return self.state.rows(env_ids.to(self.device))

    def _convert_state(self) -> SimState:
        v = self.v
        xpos = v["xpos"][:, 1:]
        cvel = v["cvel"][:, 1:]
        ang = cvel[..., :3]
        # cvel is the spatial velocity at the tree root's subtree COM; shift it to each body origin
        lin = cvel[..., 3:] + torch.linalg.cross(ang, xpos - v["subtree_com"][:, 1:2])
        return SimState(
            qpos=v["qpos"],
            qvel=v["qvel"],
            body_pos_w=xpos,
            body_quat_w=v["xquat"][:, 1:],
            body_lin_vel_w=lin,
            body_ang_vel_w=ang,
            contact_force=v["cfrc_ext"][:, 1:, 3:].norm(dim=-1),
        )

    def randomize_model(self, params: ModelRandomization) -> None:
        """Per-world model fields written in place on the device (addresses, and graphs, stay)."""
        if not self.per_env_models:
            raise RuntimeError("randomize_model needs per-world models: build the backend with per_env_models=True")
        t = self._wp.to_torch
        m, base, dev = self.wm, self.model, self.device
        f = lambda x: torch.as_tensor(x, device=dev, dtype=torch.float32)  # noqa: E731
        geoms = params.geom_ids.to(dev).long()
        fr = t(m.geom_friction, requires_grad=False)
        fr[:, geoms, 0] = f(params.foot_friction)[:, None]
        b = int(params.com_body)
        t(m.body_ipos, requires_grad=False)[:, b] = f(base.body_ipos[b]) + f(params.com_offset)
        mass = f(params.mass_scale)
        t(m.body_mass, requires_grad=False)[:, 1:] = f(base.body_mass[1:]) * mass[:, 1:]
        t(m.body_inertia, requires_grad=False)[:, 1:] = f(base.body_inertia[1:]) * mass[:, 1:, None]
        kp, kd = f(params.kp_scale), f(params.kd_scale)
        gain, bias = t(m.actuator_gainprm, requires_grad=False), t(m.actuator_biasprm, requires_grad=False)
        gain[:, :, 0] = f(base.actuator_gainprm[:, 0]) * kp
        bias[:, :, 1] = f(base.actuator_biasprm[:, 1]) * kp
        bias[:, :, 2] = f(base.actuator_biasprm[:, 2]) * kd
        if params.added_mass is not None:
            t(m.body_mass, requires_grad=False)[:, b] += f(params.added_mass)
        if params.effort_scale is not None:
            t(m.actuator_forcerange, requires_grad=False)[:] = f(base.actuator_forcerange) * f(params.effort_scale)[:, :, None]
        if params.armature_scale is not None:
            armature_rows(params.armature_scale, base)  # its shape checked
            t(m.dof_armature, requires_grad=False)[:, 6:] = f(base.dof_armature[6:]) * f(params.armature_scale)
        self._host_models.clear()

    def model_field(self, name: str) -> Tensor:
        """A model field as a torch view ([1 or N, ...]; inspection and tests)."""
        return self._wp.to_torch(getattr(self.wm, name), requires_grad=False)

    def world_model(self, index: int) -> mujoco.MjModel:
        """Host ``MjModel`` of world ``index`` (its randomised fields copied from the device)."""
        if not self.per_env_models:
            return self.model
        if index not in self._host_models:
            m = copy.deepcopy(self.model)
            for name in _RANDOMIZED_FIELDS:
                val = self.model_field(name)[index].detach().cpu().double().numpy()
                getattr(m, name)[:] = val[..., : getattr(m, name).shape[-1]]
            self._host_models[index] = m
        return self._host_models[index]

    def world_data(self, index: int) -> mujoco.MjData:
        """Host ``MjData`` of world ``index`` with its current state and kinematics (not the hot path)."""
        m = self.world_model(index)
        cached = self._host_datas.get(index)
        if cached is None or cached[0] is not m:
            cached = self._host_datas[index] = (m, mujoco.MjData(m))
        d = cached[1]
        d.qpos[:] = self.v["qpos"][index].detach().cpu().double().numpy()
        d.qvel[:] = self.v["qvel"][index].detach().cpu().double().numpy()
        d.ctrl[:] = self.v["ctrl"][index].detach().cpu().double().numpy()
        mujoco.mj_forward(m, d)
        return d

    def close(self) -> None:
        self._graphs.clear()
        if self._cuda:
            self._wp.synchronize_device(self._wpdev)
