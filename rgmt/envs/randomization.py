"""Domain randomisation: per-world model parameters at startup, velocity pushes at intervals.

Model parameters (foot friction, torso COM, link masses, PD gains, a torso payload, the motors'
torque limits, the joints' armature; the payload and torque limits one value per world) are drawn once per world when
the env is built, as BeyondMimic does ("startup" events), so the step and reset paths stay free
of model edits. Pushes add a random root velocity to the worlds whose push timer ran out.

MuJoCo's derived constants (``body_subtreemass``, ``dof_invweight0`` ...; ``mj_setConst``) keep
their nominal values: the dynamics read masses and inertias directly, and the constants only
scale constraint softness. Measured: a G1 standing 0.5 s with every mass x1.1 moves its joints
4e-5 rad differently with and without ``mj_setConst``.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
import torch
from torch import Tensor

from rgmt.envs.config import DomainRandomizationConfig
from rgmt.envs.sim.base import ModelRandomization
from rgmt.envs.streams import KeyedStreams

Rand = Callable[..., Tensor]  # rand(rows [k], shape=()) -> U[0, 1) [k, *shape]
from rgmt.robot import g1


def draw_model_randomization(cfg: DomainRandomizationConfig, n: int, nbody: int, nu: int, foot_geoms, torso: int,
                             generator: torch.Generator | None = None, streams: KeyedStreams | None = None) -> ModelRandomization:
    """Per-world model parameters for ``n`` worlds of a model with ``nbody`` bodies and ``nu``
    actuators (pure: the env's backends and the peers' simulations apply the same draws), from
    ``generator`` or, where given, from per-world keyed ``streams`` (:mod:`rgmt.envs.streams`)."""
    if (generator is None) == (streams is None):
        raise ValueError("draw_model_randomization takes a generator or keyed streams")
    device = generator.device if streams is None else streams.device

    def u(lo, hi, *shape):
        if streams is not None:
            return lo + (hi - lo) * streams.uniform(shape[1:], dtype=torch.float64)
        return lo + (hi - lo) * torch.rand(*shape, generator=generator, dtype=torch.float64, device=device)

    return ModelRandomization(
        geom_ids=torch.as_tensor(np.asarray(foot_geoms), dtype=torch.long, device=device),
        foot_friction=u(*cfg.foot_friction, n),
        com_body=int(torso),
        com_offset=torch.stack([u(-b, b, n) for b in cfg.torso_com_offset], dim=-1),
        mass_scale=u(*cfg.mass_scale, n, nbody),
        kp_scale=u(*cfg.kp_scale, n, nu),
        kd_scale=u(*cfg.kd_scale, n, nu),
        added_mass=u(*cfg.torso_added_mass, n) if tuple(cfg.torso_added_mass) != (0.0, 0.0) else None,
        effort_scale=u(*cfg.effort_scale, n, 1).expand(n, nu).contiguous() if tuple(cfg.effort_scale) != (1.0, 1.0) else None,
        # drawn last, so that the other draws of a config without it keep their streams
        armature_scale=u(*cfg.armature_scale, n, nu) if tuple(cfg.armature_scale) != (1.0, 1.0) else None,
    )


def check_latency_share(share: float) -> float:
    """``share`` as a float, or a ValueError where it is not a share of resets in [0, 1]."""
    if not 0.0 <= share <= 1.0:
        raise ValueError(f"latency share must be in [0, 1], got {share}")
    return float(share)


def draw_latency(k: int, lo: int, hi: int, share: float = 1.0, *, device=None, generator: torch.Generator | None = None,
                 streams: KeyedStreams | None = None, rows: Tensor | None = None) -> Tensor:
    """``k`` per-env delays in control steps: ``U{lo..hi}`` for a ``share`` of them, ``lo`` for the rest.

    ``share`` is the latency curriculum's phase-in (:class:`rgmt.objectives.CurriculumConfig`): a
    policy fine-tuned at once under a full step of latency each way lost most of its tracking
    (``docs/results/robustness.md``). At ``share == 1`` it draws exactly what ``torch.randint`` alone
    would, so runs without the curriculum keep their random streams. ``streams`` (keyed per row,
    :mod:`rgmt.envs.streams`) with ``rows`` (the k row indices) replace the generator.
    """
    check_latency_share(share)
    if streams is not None:
        d = streams.randint(lo, hi + 1, (), rows).to(device)
        if share < 1.0 and hi > lo:
            d = torch.where(streams.uniform((), rows).to(device) < share, d, torch.full_like(d, lo))
        return d
    d = torch.randint(lo, hi + 1, (k,), device=device, generator=generator)
    if share < 1.0 and hi > lo:
        late = torch.rand(k, device=device, generator=generator) < share
        d = torch.where(late, d, torch.full_like(d, lo))
    return d


def drawn_values(params: ModelRandomization) -> dict[str, np.ndarray]:
    """The drawn values by their config names (numpy), for reports."""
    return {k: getattr(params, f).cpu().numpy() for k, f in (
        ("foot_friction", "foot_friction"), ("torso_com_offset", "com_offset"), ("mass_scale", "mass_scale"),
        ("kp_scale", "kp_scale"), ("kd_scale", "kd_scale"), ("torso_added_mass", "added_mass"),
        ("effort_scale", "effort_scale"), ("armature_scale", "armature_scale")) if getattr(params, f) is not None}


class DomainRandomizer:
    def __init__(self, cfg: DomainRandomizationConfig, sim, step_dt: float, device: torch.device):
        self.cfg = cfg
        self.sim = sim
        self.step_dt = step_dt
        self.device = device
        self.push_timer = torch.zeros(sim.num_envs, device=device)
        self.push_bound = torch.tensor(cfg.push_lin_vel + cfg.push_ang_vel, device=device)  # made once: a copy to a GPU waits
        model = sim.model
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) or "" for i in range(model.ngeom)]
        self.foot_geoms = np.array([i for i, n in enumerate(names) if "_foot" in n and n.endswith("_collision")])
        self.torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.ANCHOR_BODY)
        self.drawn: dict[str, np.ndarray] = {}

    def randomize_models(self, generator: torch.Generator | None = None, streams: KeyedStreams | None = None) -> dict[str, np.ndarray]:
        """Draw per-world parameters on the generator's device (the env's), or from per-world keyed
        streams, and hand them to the backend (before the resets that should see them)."""
        model = self.sim.model
        params = draw_model_randomization(self.cfg, self.sim.num_envs, model.nbody, model.nu, self.foot_geoms, int(self.torso),
                                          generator, streams)
        self.sim.randomize_model(params)
        self.drawn = drawn_values(params)
        return self.drawn

    def _draw_timer(self, ids: Tensor, rand: Rand) -> Tensor:
        lo, hi = self.cfg.push_interval_s
        return lo + (hi - lo) * rand(ids)

    def on_reset(self, ids: Tensor, rand: Rand) -> None:
        """``rand(rows, shape)``: U[0, 1) [len(rows), *shape], the env's draws (``G1TrackingEnv._rand``)."""
        self.push_timer[ids] = self._draw_timer(ids, rand)

    def after_step(self, rand: Rand) -> Tensor:
        """Push the worlds whose timer expired; returns their mask. Drawn for every world and
        applied where due, so a GPU step reads nothing back."""
        self.push_timer -= self.step_dt
        due = self.push_timer <= 0
        n, nv = self.sim.num_envs, self.sim.model.nv
        every = torch.arange(n, device=self.device)
        dqvel = torch.zeros(n, nv, device=self.device)
        dqvel[:, :6] = (rand(every, (6,)) * 2 - 1) * self.push_bound
        self.sim.push(due, dqvel)
        self.push_timer = torch.where(due, self._draw_timer(every, rand), self.push_timer)
        return due
