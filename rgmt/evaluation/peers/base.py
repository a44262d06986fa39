"""A released tracker (a *peer*) run in its own simulation setup under rgmt's evaluation protocol.

A peer brings what makes it itself: its MuJoCo model, its physics and policy rates, its control
law, its observation and how a reference state maps onto its robot. The evaluator brings what
makes the numbers comparable with rgmt's rows (:mod:`rgmt.evaluation.rollout`): the same clips
and segments, each started from the reference state of its first frame, the paper's fall
criterion (root height off the reference by > 0.2 m), and success, survival, E_MPJPE, E_MPKPE,
E_vel and E_acc over the bodies the peer's model and rgmt's share by name, sampled on the
library's grid (50 Hz) whatever the peer's own rates.

Timing: reference frame ``k`` of a segment is current during ``[k, k+1) · reference_dt``; the
peer's policy runs ``reference_dt / policy_dt`` times in that interval (so a 100 Hz policy sees
each 50 Hz frame twice, as a streamed reference would give it), each policy period being
``policy_dt / physics_dt`` physics steps. After the interval the robot is compared with frame
``k + 1``, as rgmt's env does after a control step.

Noise: command noise (Table I, :class:`rgmt.transforms.CommandNoise`) corrupts the reference
command g_t before the peer turns it into its own reference observation, so only the terms
the peer reads are affected (which ones: the peer's :meth:`Peer.reference_observation`).
rgmt's observation noise models rgmt's proprioception and is not applied to peers. Without
command noise a peer's rollout is deterministic: every seed gives the same episodes, so the
first seed's rollouts are reused for the others.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from rgmt.envs.streams import KeyedStreams
from rgmt.envs.terminations import fell
from rgmt.evaluation import metrics
from rgmt.evaluation.rollout import EvaluationConfig, EvaluationResult, Segment, chosen_clips, keys_of, plan_segments, resolve_config, summarise
from rgmt.motion.library import MotionLibrary
from rgmt.robot import g1

__all__ = ["Peer", "PeerError", "ReferenceFrames", "evaluate_peer", "pd_actuated_model"]


class PeerError(ValueError):
    """A peer's files are missing or do not fit its adapter (names the file and the problem)."""

    def __init__(self, path, problem: str):
        self.path, self.problem = str(path), problem
        super().__init__(f"{path}: {problem}")


@dataclass
class ReferenceFrames:
    """Reference quantities of one frame per env, float64 numpy (rgmt conventions: wxyz, world
    positions, ``command`` = the paper's g_t, possibly noisy)."""

    root_pos: np.ndarray  # [N, 3]
    root_quat: np.ndarray  # [N, 4]
    root_lin_vel_w: np.ndarray  # [N, 3]
    root_ang_vel_w: np.ndarray  # [N, 3]
    joint_pos: np.ndarray  # [N, 29]
    joint_vel: np.ndarray  # [N, 29]
    command: np.ndarray  # [N, 38] = [v_ref_b, w_ref_b, g_ref_b, q_ref]
    body_pos_w: np.ndarray  # [N, B, 3] in the library's body order
    clip: np.ndarray | None = None  # [N] which clip and frame of the library these are (for windows)
    frame: np.ndarray | None = None

    @classmethod
    def gather(cls, library: MotionLibrary, clip: torch.Tensor, frame: torch.Tensor, noise=None, rows=None) -> "ReferenceFrames":
        """Frames ``frame`` of clips ``clip`` (clamped to each clip); ``noise`` a CommandNoise for g_t
        (``rows``: the episodes these are, for its keyed streams)."""
        f = library.get(clip, frame, keys=("root_pos", "root_quat", "joint_pos", "joint_vel", "command", "body_pos_w",
                                           "body_lin_vel_w", "body_ang_vel_w"))
        root = library.body_names.index(g1.ROOT_BODY)
        command = f["command"]
        if noise is not None and noise.level != 0.0:
            command = noise.noisy(command, 1, rows)
        np64 = lambda x: x.detach().cpu().numpy().astype(np.float64)  # noqa: E731
        return cls(np64(f["root_pos"]), np64(f["root_quat"]), np64(f["body_lin_vel_w"][:, root]), np64(f["body_ang_vel_w"][:, root]),
                   np64(f["joint_pos"]), np64(f["joint_vel"]), np64(command), np64(f["body_pos_w"]),
                   clip.detach().cpu().numpy(), frame.detach().cpu().numpy())


class Peer(ABC):
    """The interface a released tracker implements to be evaluated (see the module docstring).

    ``model`` is the peer's own MuJoCo model with the physics step it is evaluated with;
    ``physics(data, ctrl)`` advances one policy period under the peer's control law. Batch
    methods take ``rows``, the indices of the envs concerned, so a peer can keep per-env state
    (histories, last actions) for a batch set up by :meth:`reset`.
    """

    name: str = "peer"
    config_type: type  # its config dataclass (constructor's ``config``): one --NAME.FIELD recipe flag per field
    physics_dt: float
    policy_dt: float
    reference_dt: float
    model: mujoco.MjModel
    source: str  # where the peer's files came from (for reports and errors)

    @property
    def decimation(self) -> int:
        """Physics steps per policy call."""
        return int(round(self.policy_dt / self.physics_dt))

    @property
    def policy_per_reference(self) -> int:
        """Policy calls per reference frame."""
        return int(round(self.reference_dt / self.policy_dt))

    @abstractmethod
    def start_state(self, ref: ReferenceFrames) -> tuple[np.ndarray, np.ndarray]:
        """The peer's ``(qpos [N, nq], qvel [N, nv])`` for the reference states ``ref``."""

    @abstractmethod
    def reset(self, n: int) -> None:
        """Start a batch of ``n`` episodes (clear histories and last actions)."""

    @abstractmethod
    def reference_observation(self, ref: ReferenceFrames) -> np.ndarray:
        """The peer's reference (command) observation [N, M] from rgmt's reference frames."""

    @abstractmethod
    def act(self, rows: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, reference_obs: np.ndarray) -> np.ndarray:
        """One policy call for envs ``rows``: the controls [R, nu] to hold for one policy period."""

    def pose_ctrl(self, joint_pos: np.ndarray) -> np.ndarray:
        """The controls [N, nu] that hold the joints at ``joint_pos`` [N, 29]: a peer's act() for
        joint targets, and what the motors hold before a late first command arrives. The default
        serves a peer whose PD is in its actuators (``self.actuators`` from :func:`pd_actuated_model`)."""
        actuators = getattr(self, "actuators", None)
        if actuators is None:
            raise NotImplementedError(f"peer {self.name!r} does not say which controls hold a pose (Peer.pose_ctrl), "
                                      "so it cannot be run under action latency")
        ctrl = np.empty((len(joint_pos), self.model.nu))
        ctrl[:, actuators] = joint_pos
        return ctrl

    def physics(self, data: mujoco.MjData, ctrl: np.ndarray, nstep: int | None = None) -> None:
        """``nstep`` physics steps (default: one policy period) with ``ctrl`` held (override for a
        control law that needs Python at physics rate; the default expects it inside the model's
        actuators). Sensor-to-torque latency splits a period into two calls."""
        data.ctrl[:] = ctrl
        mujoco.mj_step(self.model, data, nstep=self.decimation if nstep is None else int(nstep))

    def body_ids(self, names) -> tuple[np.ndarray, list[int]]:
        """Model body ids of those ``names`` the peer's model has, and their positions in ``names``."""
        ids, kept = [], []
        for i, n in enumerate(names):
            b = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, n)
            if b >= 0:
                ids.append(b)
                kept.append(i)
        return np.array(ids, dtype=int), kept

    def describe(self) -> dict:
        return {"peer": self.name, "source": self.source, "physics_dt": self.physics_dt, "policy_dt": self.policy_dt,
                "reference_dt": self.reference_dt}


def pd_actuated_model(path, kp: np.ndarray, kd: np.ndarray, torque_limit: np.ndarray,
                      physics_dt: float | None = None) -> tuple[mujoco.MjModel, np.ndarray]:
    """A G1 model from ``path`` whose actuators compute ``clip(kp (ctrl - q) - kd q̇, ±torque_limit)``
    at every physics step (``ctrl`` = the joint targets, per joint in rgmt's JOINT_NAMES order),
    whatever they were (torque motors, position servos); returns it and the actuator of each joint.
    ``physics_dt`` replaces its timestep (None: its own). A model whose joints or actuators are
    not the G1's 29 is a :class:`PeerError` naming the file."""
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except Exception as err:
        raise PeerError(path, f"MuJoCo cannot load the model ({err})") from None
    if model.njnt < 1 or model.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
        raise PeerError(path, "the model's first joint must be the free root joint")
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(1, model.njnt)]
    if tuple(names) != g1.JOINT_NAMES or list(model.jnt_qposadr[1:]) != list(range(7, 7 + g1.NUM_JOINTS)):
        raise PeerError(path, f"the model's hinge joints are not rgmt's 29 JOINT_NAMES in order (got {names})")
    by_joint = {}
    for a in range(model.nu):
        if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
            by_joint[names[model.actuator_trnid[a, 0] - 1]] = a
    missing = [j for j in g1.JOINT_NAMES if j not in by_joint]
    if missing or model.nu != g1.NUM_JOINTS:
        raise PeerError(path, f"expected one actuator per joint ({g1.NUM_JOINTS}), missing for {missing}, {model.nu} actuators")
    act = np.array([by_joint[j] for j in g1.JOINT_NAMES])
    if physics_dt is not None:
        model.opt.timestep = physics_dt
    model.actuator_gaintype[act] = mujoco.mjtGain.mjGAIN_FIXED
    model.actuator_biastype[act] = mujoco.mjtBias.mjBIAS_AFFINE
    model.actuator_gainprm[act] = 0.0
    model.actuator_biasprm[act] = 0.0
    model.actuator_gainprm[act, 0] = kp
    model.actuator_biasprm[act, 1] = -kp
    model.actuator_biasprm[act, 2] = -kd
    model.actuator_gear[act] = 0.0
    model.actuator_gear[act, 0] = 1.0
    model.actuator_ctrllimited[act] = 0
    model.actuator_forcelimited[act] = 1
    model.actuator_forcerange[act] = np.stack([-torque_limit, torque_limit], axis=-1)
    return model, act


def _check_rates(peer: Peer, library: MotionLibrary) -> None:
    if abs(1.0 / library.fps - peer.reference_dt) > 1e-9:
        raise ValueError(f"peer {peer.name!r} reads a reference every {peer.reference_dt} s; the library is at {library.fps} fps")
    for a, b, what in ((peer.policy_dt, peer.physics_dt, "policy period / physics step"), (peer.reference_dt, peer.policy_dt, "reference period / policy period")):
        if abs(a / b - round(a / b)) > 1e-6 or round(a / b) < 1:
            raise ValueError(f"peer {peer.name!r}: {what} = {a / b} is not a whole number")
    if abs(peer.model.opt.timestep - peer.physics_dt) > 1e-12:
        raise ValueError(f"peer {peer.name!r}: model timestep {peer.model.opt.timestep} differs from its physics dt {peer.physics_dt}")


def _unstable(data: mujoco.MjData) -> bool:
    """MuJoCo reset the state silently (bad accelerations) or the state is not finite."""
    return bool(data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0) or not np.isfinite(data.qpos).all()


@torch.no_grad()
def pad_rows(x: np.ndarray, rows: int = 16) -> np.ndarray:
    """``x`` [R, ...] padded with its last row to at least ``rows`` rows (a multiple of it): a
    policy's output for a row then does not depend on how many episodes are still running beside
    it (CPU kernels take another path for a handful of rows; :class:`rgmt.evaluation.policies.RowInvariantPolicy`)."""
    m = max(rows, -(-len(x) // rows) * rows)
    return x if m == len(x) else np.concatenate([x, np.repeat(x[-1:], m - len(x), axis=0)])


def _roll_peer_batch(peer: Peer, library: MotionLibrary, segs: list[Segment], seed: int, noise_level: float, progress: bool,
                     perturbation=None, probe=None) -> list[dict]:
    """Roll one batch of segments (one MjData each) and return per-episode metric sums and counts,
    the same fields as :func:`rgmt.evaluation.rollout._roll_batch` writes; ``perturbation`` acts
    on the peer's simulation (:class:`~rgmt.evaluation.peers.conditions.PeerConditions`),
    ``probe`` is a :class:`~rgmt.evaluation.probe.RolloutProbe`."""
    from rgmt.evaluation.peers.conditions import PeerConditions
    from rgmt.transforms import CommandNoise

    n = len(segs)
    model = peer.model
    clip = torch.tensor([s.clip for s in segs], device=library.device)
    start = torch.tensor([s.start for s in segs], device=library.device)
    steps = np.array([s.steps for s in segs])
    ids, kept = peer.body_ids(library.body_names)
    names = [library.body_names[i] for i in kept]
    kp = [names.index(b) for b in g1.KEYPOINT_BODIES]
    root = names.index(g1.ROOT_BODY)
    noise = CommandNoise(noise_level, seed=seed) if noise_level else None
    keys = keys_of(segs, library, seed)
    if noise is not None:  # each segment's noise from its own stream, as in rgmt's evaluator
        noise.set_streams(KeyedStreams(keys).child("command_noise"))

    datas = [mujoco.MjData(model) for _ in range(n)]
    qpos, qvel = peer.start_state(ReferenceFrames.gather(library, clip, start))
    for d, qp, qv in zip(datas, qpos, qvel):
        d.qpos[:], d.qvel[:] = qp, qv
        mujoco.mj_forward(model, d)
    peer.reset(n)
    cond = PeerConditions(peer, perturbation, n, seed, qpos, qvel, keys=keys) if perturbation is not None else None

    root_id = int(ids[root])

    def positions(frame: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Robot and reference body positions, then robot and reference root quaternions."""
        ref = library.get(clip, frame, keys=("body_pos_w", "body_quat_w"))
        return (torch.from_numpy(np.stack([d.xpos[ids] for d in datas])),
                ref["body_pos_w"][:, kept].to("cpu", torch.float64),
                torch.from_numpy(np.stack([d.xquat[root_id] for d in datas])),
                ref["body_quat_w"][:, kept[root]].to("cpu", torch.float64))

    alive = np.ones(n, dtype=bool)
    success = np.ones(n, dtype=bool)
    errors = metrics.SegmentErrors(*positions(start)[:2], kp, root)
    frame = start.clone()  # the reference frame current in each episode (a probe may hold it)
    held = torch.zeros(n, dtype=torch.bool, device=library.device)
    horizon = int(steps.max())
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=horizon, desc=f"{peer.name} seed {seed} ({n} segments)", leave=False)
    try:
        for t in range(horizon):
            active = (alive | (probe is not None and probe.keep_fallen)) & (t < steps)
            rows = np.flatnonzero(active)
            if rows.size == 0:
                break
            if probe is not None:
                kick = probe.kick(t, torch.from_numpy(np.stack([d.qpos[3:7] for d in datas])))
                for i in rows if kick is not None else ():
                    datas[i].qvel[:6] += kick[i].numpy()
            idx = torch.from_numpy(rows).to(library.device)
            ref = ReferenceFrames.gather(library, clip[idx], frame[idx], noise, rows=torch.from_numpy(rows))
            ref_obs = peer.reference_observation(ref)
            for _ in range(peer.policy_per_reference):
                qp = np.stack([datas[i].qpos for i in rows])
                qv = np.stack([datas[i].qvel for i in rows])
                if cond is not None:
                    qp, qv = cond.read(rows, qp, qv)
                ctrl = peer.act(rows, qp, qv, ref_obs)
                if cond is not None:
                    ctrl = cond.send(rows, ctrl)
                # one C call per env and policy period: each env is the peer's own continuous simulation
                # (mujoco.rollout would restart every period from a state without the solver's warm start)
                for j, i in enumerate(rows):
                    if cond is not None:
                        cond.physics(i, datas[i], ctrl[j])
                    else:
                        peer.physics(datas[i], ctrl[j])
            if cond is not None:
                cond.after_frame(rows, datas)
            broken = np.zeros(n, dtype=bool)
            for i in rows:
                broken[i] = _unstable(datas[i])
                mujoco.mj_kinematics(model, datas[i])  # body poses of the state reached, not of the last step's start
            frame = torch.where(held, frame, frame + 1)
            bp, rp, bq, rq = positions(frame)
            if probe is not None:
                probe.observe(t, bp, rp, bq)
                h = probe.hold(t)
                held = held if h is None else h.to(held)
            root_now = torch.from_numpy(np.stack([d.qpos[:3] for d in datas]))
            ref_root = library.get(clip, frame, keys=("root_pos",))["root_pos"].to("cpu", torch.float64)
            fallen = fell(root_now, ref_root).numpy() | broken
            in_seg = t < steps
            success &= ~(fallen & alive & in_seg)
            alive &= ~fallen
            errors.add(bp, rp, torch.from_numpy(alive & in_seg), bq, rq)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        if cond is not None:
            cond.close()
    return errors.rows(segs, seed, success)


def evaluate_peer(
    peer: Peer,
    library: MotionLibrary,
    config: EvaluationConfig | None = None,
    subsets: list[str] | None = None,
    **overrides,
) -> EvaluationResult:
    """Roll ``peer`` over every clip of ``library`` with the protocol of :func:`rgmt.evaluation.evaluate`.

    ``config.command_noise_level`` (None = 0) corrupts the reference command as in rgmt's
    evaluation; ``observation_noise_level`` and ``noisy_pd_anchor`` do not apply to peers and
    are recorded as such in ``meta``. ``config.perturbation`` (a named perturbation) acts on the
    peer's own model and state (:mod:`rgmt.evaluation.peers.conditions`).
    """
    cfg = resolve_config(config, overrides, library, subsets)
    pert = cfg.perturbation
    if pert is not None:
        cfg = pert.apply_evaluation(cfg)
    _check_rates(peer, library)
    ids, kept = peer.body_ids(library.body_names)
    missing_kp = [b for b in g1.KEYPOINT_BODIES if b not in [library.body_names[i] for i in kept]]
    if missing_kp:
        raise ValueError(f"peer {peer.name!r} ({peer.source}): its model lacks the keypoint bodies {missing_kp}")
    unmatched = [b for i, b in enumerate(library.body_names) if i not in kept]
    level = float(cfg.command_noise_level or 0.0)
    chosen = chosen_clips(library, cfg)
    segs = plan_segments(library, cfg.segment_s, cfg.max_segments_per_clip, chosen)
    episodes: list[dict] = []
    first: list[dict] | None = None
    for seed in cfg.seeds:
        if level == 0.0 and pert is None and first is not None:  # deterministic: the same rollouts for every seed
            episodes += [dict(e, seed=int(seed), repeat_of=int(cfg.seeds[0])) for e in first]  # not new evidence: n counts them once
            continue
        rows: list[dict] = []
        for i in range(0, len(segs), cfg.max_envs):
            rows += _roll_peer_batch(peer, library, segs[i : i + cfg.max_envs], int(seed), level, cfg.progress, pert)
        first = first if first is not None else rows
        episodes += rows
    result = summarise(episodes, library, chosen, cfg.seeds, subsets)
    result.meta = {"segment_s": cfg.segment_s, "seeds": list(cfg.seeds), "observation_noise_level": None, "command_noise_level": level,
                   "noisy_pd_anchor": None, "fps": library.fps, "segments": len(segs), **peer.describe(),
                   "bodies_compared": len(kept), "bodies_not_in_peer_model": unmatched}
    if pert is not None:
        result.meta["perturbation"] = {"family": pert.family, "level": pert.level, "describe": pert.describe}
    return result
