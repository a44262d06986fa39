"""A named perturbation (:mod:`rgmt.evaluation.perturbations`) acting on a peer's own simulation.

The peer keeps its model, rates and control law; the perturbation changes them the way it
changes rgmt's env, with the same draws from the same distributions:

* **model** (friction, payload, motor): the domain-randomisation fields the level sets
  (``Perturbation.randomizes``; the others keep the peer's own values) are drawn per episode by
  :func:`rgmt.envs.randomization.draw_model_randomization` and written into the peer's model
  before each episode's physics (one shared ``MjModel``, its per-episode fields swapped in: a copy
  of TWIST2's meshed model takes 0.26 s). Foot friction is the foot-floor contact's: the foot
  geoms (colliding geoms of the ankle-roll bodies) get the drawn friction and a priority above
  every other geom's, so the contact takes it (TWIST2's floor has friction 1.6 at priority 1).
  kp, kd and torque limits scale the actuators' PD gains and force ranges, which is where a
  peer whose control law is in its actuators (``Peer.physics``' default) has them.
* **pushes**: root velocity kicks at uniform intervals, timed on the reference's 50 Hz grid as
  rgmt's env times them on its control steps.
* **latency**: ``d`` control steps (20 ms each) of the reference grid become
  ``d · reference_dt / policy_dt`` of the peer's policy periods: the controls reach the motors that
  much later (until the first arrive, the motors hold the start pose, ``Peer.pose_ctrl``) and the
  peer reads a state that much older.
* **sensor offsets**: per episode, joint-encoder offsets on the joint positions it reads, a gyro
  bias on its angular velocity and a tilt of its orientation about the body's x and y axes, each
  within ±(level · rgmt's offset) (the tilt uses the gravity offset as an angle, its first-order
  effect on projected gravity).
* **command noise**: as in the nominal peer protocol, through the reference command.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from rgmt.envs.config import G1TrackingEnvConfig
from rgmt.envs.randomization import draw_model_randomization
from rgmt.envs.streams import KeyedStreams
from rgmt.evaluation.perturbations import NEVER, Perturbation
from rgmt.robot import g1
from rgmt.transforms.observation_noise import ObservationNoiseConfig

__all__ = ["PeerConditions", "foot_contact_geoms"]


def foot_contact_geoms(model: mujoco.MjModel) -> np.ndarray:
    """The colliding geoms of the G1's foot (ankle-roll) bodies."""
    feet = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in g1.FOOT_BODIES]
    ids = [i for i in range(model.ngeom) if model.geom_bodyid[i] in feet and (model.geom_contype[i] or model.geom_conaffinity[i])]
    if not ids:
        raise ValueError(f"the model has no colliding geoms on {g1.FOOT_BODIES}")
    return np.array(ids)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def _tilt(roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Quaternions (wxyz) of a rotation about x by ``roll`` then about the new y by ``pitch``."""
    qx = np.stack([np.cos(roll / 2), np.sin(roll / 2), 0 * roll, 0 * roll], axis=-1)
    qy = np.stack([np.cos(pitch / 2), 0 * pitch, np.sin(pitch / 2), 0 * pitch], axis=-1)
    return _quat_mul(qx, qy)


class _ModelSwap:
    """Per-episode values of a few model fields, written into the shared model before an
    episode's physics and restored afterwards."""

    FIELDS = ("geom_friction", "geom_priority", "body_mass", "body_ipos", "actuator_gainprm", "actuator_biasprm", "actuator_forcerange")

    def __init__(self, model: mujoco.MjModel, randomizes: dict, n: int, generator: torch.Generator | None = None, streams=None):
        from rgmt.envs.config import DomainRandomizationConfig

        self.model = model
        self.nominal = {f: getattr(model, f).copy() for f in self.FIELDS}
        cfg = DomainRandomizationConfig()  # only the fields the level names are applied below
        for name, value in randomizes.items():
            setattr(cfg, name, value)
        feet = foot_contact_geoms(model)
        torso = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.ANCHOR_BODY)
        if torso < 0:
            raise ValueError(f"the peer's model has no body {g1.ANCHOR_BODY!r} for a payload or COM offset")
        p = draw_model_randomization(cfg, n, model.nbody, model.nu, feet, torso, generator, streams)
        self.values = [dict() for _ in range(n)]
        np64 = lambda x: x.detach().cpu().numpy().astype(np.float64)  # noqa: E731
        for i, v in enumerate(self.values):
            nom = self.nominal
            if "foot_friction" in randomizes:
                v["geom_friction"] = nom["geom_friction"].copy()
                v["geom_friction"][feet, 0] = float(p.foot_friction[i])
                v["geom_priority"] = nom["geom_priority"].copy()
                v["geom_priority"][feet] = int(nom["geom_priority"].max()) + 1
            if "torso_com_offset" in randomizes:
                v["body_ipos"] = nom["body_ipos"].copy()
                v["body_ipos"][torso] += np64(p.com_offset[i])
            if "mass_scale" in randomizes or "torso_added_mass" in randomizes:
                mass = nom["body_mass"].copy()
                if "mass_scale" in randomizes:
                    mass[1:] *= np64(p.mass_scale[i, 1:])
                if p.added_mass is not None:
                    mass[torso] += float(p.added_mass[i])
                v["body_mass"] = mass
            if "kp_scale" in randomizes or "kd_scale" in randomizes:
                gain, bias = nom["actuator_gainprm"].copy(), nom["actuator_biasprm"].copy()
                gain[:, 0] *= np64(p.kp_scale[i])
                bias[:, 1] *= np64(p.kp_scale[i])
                bias[:, 2] *= np64(p.kd_scale[i])
                v["actuator_gainprm"], v["actuator_biasprm"] = gain, bias
            if p.effort_scale is not None:
                v["actuator_forcerange"] = nom["actuator_forcerange"] * np64(p.effort_scale[i])[:, None]
        self.fields = sorted({f for v in self.values for f in v})

    def write(self, i: int) -> None:
        for f in self.fields:
            getattr(self.model, f)[:] = self.values[i][f]

    def restore(self) -> None:
        for f in self.fields:
            getattr(self.model, f)[:] = self.nominal[f]


class PeerConditions:
    """One perturbation on one batch of ``n`` peer episodes (see the module docstring); the peer
    evaluator calls :meth:`read`, :meth:`send`, :meth:`physics` and :meth:`after_frame`."""

    def __init__(self, peer, perturbation: Perturbation, n: int, seed: int, start_qpos: np.ndarray, start_qvel: np.ndarray,
                 keys: torch.Tensor | None = None):
        """``keys``: the episodes' segment keys (:func:`rgmt.envs.streams.segment_keys`); every draw
        then comes from each episode's own stream, as in rgmt's evaluator. None: one seeded
        generator for the batch."""
        from rgmt.evaluation.rollout import EvaluationConfig
        from rgmt.training.environment import evaluation_env_config

        self.peer, self.n = peer, n
        env = perturbation.apply_env(evaluation_env_config(G1TrackingEnvConfig()))
        knobs = perturbation.apply_evaluation(EvaluationConfig())
        generator = torch.Generator().manual_seed(int(seed))
        rng = np.random.default_rng(int(seed))
        self.streams = None if keys is None else KeyedStreams(keys.cpu(), "peer")
        st = self.streams
        per_step = peer.reference_dt / peer.policy_dt  # policy periods per 20 ms control step
        model_fields = {k: v for k, v in perturbation.randomizes.items() if not k.startswith("push_")}
        self.swap = (_ModelSwap(peer.model, model_fields, n, None if st else generator, st.child("model") if st else None)
                     if model_fields else None)
        dr = env.domain_randomization
        self.push_bound = None
        if dr.enabled and tuple(dr.push_interval_s) != NEVER:
            self.push_interval = tuple(dr.push_interval_s)
            self.push_bound = np.array(tuple(dr.push_lin_vel) + tuple(dr.push_ang_vel))
            self.push_timer = self._uniform("push_timer", (), None, *self.push_interval) if st else rng.uniform(*self.push_interval, n)
        lo, hi = (int(v) for v in env.action_delay_steps)
        drawn = st.child("action_delay").randint(lo, hi + 1).numpy() if st else rng.integers(lo, hi + 1, n)
        self.action_delay = np.round(drawn * per_step).astype(int)
        # sensor-to-torque latency (env.physics_delay_steps, rgmt's physics steps) in the peer's own
        # physics steps: whole policy periods join the action delay, the rest splits a period
        self.physics_late = np.zeros(n, dtype=int)
        plo, phi = (int(v) for v in env.physics_delay_steps)
        if phi > 0:
            drawn = st.child("physics_delay").randint(plo, phi + 1).numpy() if st else rng.integers(plo, phi + 1, n)
            late = np.round(drawn * g1.PHYSICS_DT / peer.physics_dt).astype(int)
            periods, self.physics_late = np.divmod(late, peer.decimation)
            self.action_delay = self.action_delay + periods
        self.observation_delay = int(round(knobs.observation_delay_steps * per_step))
        self.rng = rng
        # what the motors hold until the first controls arrive, and the states the peer has read
        joints = start_qpos[:, 7:]
        self.sent = np.repeat(peer.pose_ctrl(joints)[:, None], int(self.action_delay.max()) + 1, axis=1) if self.action_delay.any() else None
        self.applied = peer.pose_ctrl(joints) if self.physics_late.any() else None  # what drives the late physics steps
        self.seen = (np.repeat(start_qpos[:, None], self.observation_delay + 1, axis=1),
                     np.repeat(start_qvel[:, None], self.observation_delay + 1, axis=1)) if self.observation_delay else None
        level = float(knobs.sensor_offset_level)
        self.offsets = None
        if level:
            o = ObservationNoiseConfig()
            if st:
                u = lambda b, *shape: self._uniform("sensor_offsets", shape[1:], None, -1.0, 1.0) * b * level  # noqa: E731
            else:
                u = lambda b, *shape: rng.uniform(-1.0, 1.0, shape) * b * level  # noqa: E731
            self.offsets = {"joint": u(o.offset_joint_pos, n, g1.NUM_JOINTS), "gyro": u(o.offset_ang_vel, n, 3),
                            "tilt": _tilt(u(o.offset_gravity, n), u(o.offset_gravity, n))}
        self.pushed = np.zeros(n, dtype=int)

    # ------------------------------------------------------------------ what the peer reads and sends
    def read(self, rows: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The state the peer's sensors report for envs ``rows`` (late, offset)."""
        if self.seen is not None:
            hp, hv = self.seen
            hp[rows] = np.concatenate([qpos[:, None], hp[rows, :-1]], axis=1)
            hv[rows] = np.concatenate([qvel[:, None], hv[rows, :-1]], axis=1)
            qpos, qvel = hp[rows, -1].copy(), hv[rows, -1].copy()
        if self.offsets is not None:
            qpos, qvel = qpos.copy(), qvel.copy()
            qpos[:, 7:] += self.offsets["joint"][rows]
            qvel[:, 3:6] += self.offsets["gyro"][rows]
            qpos[:, 3:7] = _quat_mul(qpos[:, 3:7], self.offsets["tilt"][rows])
        return qpos, qvel

    def send(self, rows: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
        """The controls that reach the motors of envs ``rows`` now."""
        if self.sent is None:
            return ctrl
        self.sent[rows] = np.concatenate([ctrl[:, None], self.sent[rows, :-1]], axis=1)
        return self.sent[rows, self.action_delay[rows]]

    def physics(self, i: int, data: mujoco.MjData, ctrl: np.ndarray) -> None:
        if self.swap is not None:
            self.swap.write(i)
        late = int(self.physics_late[i])
        if late:  # the previous control drives the physics steps before this one lands
            self.peer.physics(data, self.applied[i], nstep=late)
            self.peer.physics(data, ctrl, nstep=self.peer.decimation - late)
            self.applied[i] = ctrl
        else:
            self.peer.physics(data, ctrl)

    def after_frame(self, rows: np.ndarray, datas: list) -> None:
        """After a reference frame's physics: the pushes that are due."""
        if self.push_bound is None:
            return
        self.push_timer[rows] -= self.peer.reference_dt
        due = rows[self.push_timer[rows] <= 0]
        if self.streams is not None and due.size:  # each episode's pushes from its own stream
            kicks = self._uniform("push", (6,), due, -1.0, 1.0)
            timers = self._uniform("push_timer", (), due, *self.push_interval)
            for j, i in enumerate(due):
                datas[i].qvel[:6] += kicks[j] * self.push_bound
                self.push_timer[i] = timers[j]
                self.pushed[i] += 1
            return
        for i in due:
            datas[i].qvel[:6] += self.rng.uniform(-1.0, 1.0, 6) * self.push_bound
            self.push_timer[i] = self.rng.uniform(*self.push_interval)
            self.pushed[i] += 1

    def _uniform(self, name: str, shape: tuple, rows, lo: float, hi: float) -> np.ndarray:
        """U(lo, hi) [len(rows) or n, *shape] from the stream ``name`` of the episodes ``rows``."""
        idx = None if rows is None else torch.as_tensor(np.asarray(rows), dtype=torch.long)
        return lo + (hi - lo) * self.streams.child(name).uniform(tuple(shape), idx, dtype=torch.float64).numpy()

    def close(self) -> None:
        """Give the shared model back its own values."""
        if self.swap is not None:
            self.swap.restore()

    def describe(self) -> dict:
        return {"model_fields": self.swap.fields if self.swap else [], "action_delay_policy_periods": sorted(set(self.action_delay.tolist())),
                "physics_delay_steps": sorted(set(self.physics_late.tolist())),
                "observation_delay_policy_periods": self.observation_delay, "sensor_offsets": self.offsets is not None,
                "pushes": self.push_bound is not None}

