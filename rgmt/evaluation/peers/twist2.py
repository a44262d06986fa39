"""TWIST2 (amazon-far/TWIST2, MIT), a released general tracker for the 29-DoF G1, as a peer.

Written from the facts of its sim-to-sim setup (``deploy_real/server_low_level_g1_sim.py``,
``deploy_real/server_motion_lib.py`` and ``deploy_real/data_utils/params.py`` at commit
d5c7108; summarised in ``shared/peers/twist2/README.md``); none of its code is used. The peer
folder holds the released ONNX policy and the MuJoCo model that script simulates, with its
meshes; they are read from there and never copied into rgmt.

* Physics: their model at dt 0.001 s (PGS, 50 iterations, as the XML says); policy at 100 Hz
  (every 10 physics steps); reference at 50 Hz, each frame seen by two policy calls.
* Control law at physics rate: ``tau = clip(kp (target - q) - kd q̇, ±tau_max)`` with
  ``target = default_q + 0.5 clip(a, ±10)``. It runs inside MuJoCo: each motor becomes an
  actuator with gain kp, bias (0, -kp, -kd) and force range ±tau_max, which is the same
  torque (the joints' ``actuatorfrcrange`` still applies); ``tests/test_peers.py`` checks it
  against the formula stepped in Python.
* Reference (mimic) observation m_t (35), from rgmt's command g_t and root height:
  v_ref x, y in the reference root frame (g_t[0:2]); root height; roll, pitch (from the
  reference gravity g_t[6:9], equal to their Euler angles of the root quaternion); yaw rate =
  ω_ref z in the root frame (g_t[5]); reference joints (g_t[9:38]).
* Proprioception p_t (92): qvel[3:6] · 0.25; roll, pitch of the base; q − default_q;
  q̇ · 0.05 with the four ankle entries zeroed; the last raw (unclipped) action.
* Input (1432) = [f_t, f_{t−10} … f_{t−1}, m_t] with f = [m, p] (127), the history zero-filled
  at the start of an episode.

Command noise mapping (Table I → m_t): linear-velocity jitter x, y → v_ref x, y; angular
velocity jitter z → yaw rate; gravity jitter → roll and pitch (through the noisy gravity
vector); joint jitter → reference joints. Root height has no Table I term and stays clean;
linear velocity z and angular velocity x, y are not read by TWIST2.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from rgmt.deploy.npmath import quat_apply_inverse
from rgmt.evaluation.peers.base import Peer, PeerError, ReferenceFrames, pad_rows, pd_actuated_model
from rgmt.robot import g1

__all__ = ["Twist2", "Twist2Config", "Twist2Observation", "roll_pitch_from_quat", "roll_pitch_from_gravity"]

_LEG_KP = (100.0, 100.0, 100.0, 150.0, 40.0, 40.0)
_LEG_KD = (2.0, 2.0, 2.0, 4.0, 2.0, 2.0)
_ARM_KP = (40.0, 40.0, 40.0, 40.0, 4.0, 4.0, 4.0)
_ARM_KD = (5.0, 5.0, 5.0, 5.0, 0.2, 0.2, 0.2)
_LEG_Q0 = (-0.2, 0.0, 0.0, 0.4, -0.2, 0.0)


@dataclass
class Twist2Config:
    """TWIST2's sim-to-sim facts (their script's numbers; joint order = rgmt's JOINT_NAMES)."""

    onnx_file: str = "twist2_1017_20k.onnx"
    model_file: str = "g1_sim2sim_29dof.xml"
    physics_dt: float = 0.001
    policy_dt: float = 0.01
    reference_dt: float = 0.02
    kp: tuple[float, ...] = _LEG_KP * 2 + (150.0,) * 3 + _ARM_KP * 2
    kd: tuple[float, ...] = _LEG_KD * 2 + (4.0,) * 3 + _ARM_KD * 2
    torque_limit: tuple[float, ...] | None = None  # None: the kp table, as their script does
    default_joint_pos: tuple[float, ...] = _LEG_Q0 * 2 + (0.0,) * 3 + (0.0, 0.4, 0.0, 1.2, 0.0, 0.0, 0.0) + (0.0, -0.4, 0.0, 1.2, 0.0, 0.0, 0.0)
    action_scale: float = 0.5
    action_clip: float = 10.0
    ang_vel_scale: float = 0.25
    joint_vel_scale: float = 0.05
    zeroed_joint_vel: tuple[int, ...] = (4, 5, 10, 11)  # ankles
    history_length: int = 10
    default_reference_height: float = 0.8  # their idle mimic obs: zero velocities, 0.8 m, default joints
    start_root_height: float = 0.793  # their sim's reset pose
    start_joint_pos: tuple[float, ...] = field(default=_LEG_Q0 * 2 + (0.0,) * 3 + (0.0, 0.2, 0.0, 1.2, 0.0, 0.0, 0.0) + (0.0, -0.2, 0.0, 1.2, 0.0, 0.0, 0.0))

    MIMIC_DIM = 35
    PROPRIO_DIM = 92

    @property
    def frame_dim(self) -> int:
        return self.MIMIC_DIM + self.PROPRIO_DIM

    @property
    def input_dim(self) -> int:
        return self.frame_dim * (self.history_length + 1) + self.MIMIC_DIM


def roll_pitch_from_quat(q: np.ndarray) -> np.ndarray:
    """Roll and pitch [..., 2] of wxyz quaternions (ZYX Euler angles, pitch clipped at ±π/2)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    return np.stack([roll, pitch], axis=-1)


def roll_pitch_from_gravity(g: np.ndarray) -> np.ndarray:
    """Roll and pitch [..., 2] from gravity in the body frame: g_b = (sin θ, −sin φ cos θ, −cos φ cos θ).

    Equal to :func:`roll_pitch_from_quat` for a unit gravity; a jittered (non-unit) one is
    normalised for the pitch."""
    n = np.linalg.norm(g, axis=-1).clip(1e-9)
    roll = np.arctan2(-g[..., 1], -g[..., 2])
    pitch = np.arcsin(np.clip(g[..., 0] / n, -1.0, 1.0))
    return np.stack([roll, pitch], axis=-1)


def _load_model(path: Path, cfg: Twist2Config) -> tuple[mujoco.MjModel, np.ndarray]:
    """Their model with the PD law in its actuators; returns it and the actuator of each joint."""
    kp, kd = np.asarray(cfg.kp, dtype=float), np.asarray(cfg.kd, dtype=float)
    tau = np.asarray(cfg.torque_limit if cfg.torque_limit is not None else cfg.kp, dtype=float)
    if not (kp.shape == kd.shape == tau.shape == (g1.NUM_JOINTS,)):
        raise ValueError(f"Twist2Config: kp, kd and torque_limit need {g1.NUM_JOINTS} values")
    return pd_actuated_model(path, kp, kd, tau, cfg.physics_dt)


def _check_onnx(path: Path, cfg: Twist2Config, num_threads: int):
    try:
        import onnxruntime as ort
    except ImportError as err:  # pragma: no cover - depends on the install
        raise ImportError("the TWIST2 peer needs onnxruntime: pip install 'rgmt[deploy]'") from err
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(num_threads)
    opts.inter_op_num_threads = 1
    try:
        session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as err:
        raise PeerError(path, f"onnxruntime cannot load the policy ({err})") from None
    inputs, outputs = session.get_inputs(), session.get_outputs()
    if len(inputs) != 1 or len(outputs) < 1:
        raise PeerError(path, f"expected one input and one output, got inputs {[i.name for i in inputs]}, outputs {[o.name for o in outputs]}")
    width = inputs[0].shape[-1] if inputs[0].shape else None
    if isinstance(width, int) and width != cfg.input_dim:
        raise PeerError(path, f"input {inputs[0].name!r} takes {width} floats; TWIST2's observation has {cfg.input_dim}")
    out_width = outputs[0].shape[-1] if outputs[0].shape else None
    if isinstance(out_width, int) and out_width != g1.NUM_JOINTS:
        raise PeerError(path, f"output {outputs[0].name!r} has {out_width} values; TWIST2 acts on {g1.NUM_JOINTS} joints")
    try:
        (y,) = session.run([outputs[0].name], {inputs[0].name: np.zeros((1, cfg.input_dim), np.float32)})[:1]
    except Exception as err:
        raise PeerError(path, f"the policy does not run on a [1, {cfg.input_dim}] input ({err})") from None
    if y.shape != (1, g1.NUM_JOINTS):
        raise PeerError(path, f"the policy returns shape {tuple(y.shape)}; expected [1, {g1.NUM_JOINTS}]")
    return session, inputs[0].name, outputs[0].name


class Twist2Observation:
    """TWIST2's observation for a batch of envs: the 35-float mimic obs from rgmt's reference,
    the 92-float proprioception and the 10-frame history (numpy only; no peer files needed)."""

    def __init__(self, config: Twist2Config | None = None):
        self.config = c = config or Twist2Config()
        self.default_q = np.asarray(c.default_joint_pos, dtype=np.float64)
        self._vel_mask = np.ones(g1.NUM_JOINTS)
        self._vel_mask[list(c.zeroed_joint_vel)] = 0.0
        self.reset(1)

    def reset(self, n: int) -> None:
        self.history = np.zeros((n, self.config.history_length, self.config.frame_dim), dtype=np.float32)
        self.last_action = np.zeros((n, g1.NUM_JOINTS), dtype=np.float32)

    def mimic(self, ref: ReferenceFrames) -> np.ndarray:
        """m_t [N, 35] from the (possibly noisy) command g_t and the reference root height."""
        g = ref.command
        return np.concatenate([g[:, 0:2], ref.root_pos[:, 2:3], roll_pitch_from_gravity(g[:, 6:9]), g[:, 5:6], g[:, 9:38]], axis=-1)

    def default_mimic(self, n: int = 1) -> np.ndarray:
        """Their idle mimic obs (standing still at 0.8 m in the default pose) [n, 35]."""
        m = np.concatenate([[0.0, 0.0, self.config.default_reference_height, 0.0, 0.0, 0.0], self.default_q])
        return np.repeat(m[None], n, axis=0)

    def proprio(self, qpos: np.ndarray, qvel: np.ndarray, last_action: np.ndarray) -> np.ndarray:
        """p_t [N, 92] from MuJoCo's free-joint qpos/qvel (angular velocity in the body frame)."""
        c = self.config
        return np.concatenate([
            qvel[:, 3:6] * c.ang_vel_scale, roll_pitch_from_quat(qpos[:, 3:7]), qpos[:, 7:] - self.default_q,
            qvel[:, 6:] * c.joint_vel_scale * self._vel_mask, last_action,
        ], axis=-1)

    def __call__(self, rows: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, mimic: np.ndarray) -> np.ndarray:
        """The 1432-float input for envs ``rows`` (reads, does not update, the history)."""
        frame = np.concatenate([mimic, self.proprio(qpos, qvel, self.last_action[rows])], axis=-1).astype(np.float32)
        return np.concatenate([frame, self.history[rows].reshape(len(rows), -1), mimic.astype(np.float32)], axis=-1)

    def push(self, rows: np.ndarray, obs: np.ndarray, raw_action: np.ndarray) -> None:
        """After a policy call: the frame f_t joins the history (oldest out), the raw action is remembered."""
        frame = obs[:, : self.config.frame_dim]
        self.history[rows] = np.concatenate([self.history[rows, 1:], frame[:, None]], axis=1)
        self.last_action[rows] = raw_action


class Twist2(Peer):
    """TWIST2 in its own MuJoCo setup (see the module docstring)."""

    name = "twist2"
    config_type = Twist2Config

    def __init__(self, peer_dir: str | Path, config: Twist2Config | None = None, num_threads: int = 1):
        self.config = cfg = config or Twist2Config()
        d = Path(peer_dir)
        if not d.is_dir():
            raise PeerError(d, "TWIST2 peer folder not found (it should hold the released ONNX policy, its MuJoCo XML and meshes/)")
        onnx, xml = d / cfg.onnx_file, d / cfg.model_file
        for f, what in ((onnx, "the released ONNX policy"), (xml, "the MuJoCo model of their sim-to-sim script")):
            if not f.is_file():
                raise PeerError(f, f"file not found ({what})")
        self.source = str(d)
        self.physics_dt, self.policy_dt, self.reference_dt = cfg.physics_dt, cfg.policy_dt, cfg.reference_dt
        self.session, self._in, self._out = _check_onnx(onnx, cfg, num_threads)
        self.model, self.actuators = _load_model(xml, cfg)
        self.onnx_path, self.model_path = str(onnx), str(xml)
        self.obs = Twist2Observation(cfg)
        self.joint_lower = self.model.jnt_range[1:, 0].copy()
        self.joint_upper = self.model.jnt_range[1:, 1].copy()

    # ------------------------------------------------------------------ reference and state
    def reference_observation(self, ref: ReferenceFrames) -> np.ndarray:
        return self.obs.mimic(ref)

    def default_start_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Their sim's reset pose (upright at 0.793 m, zero velocities)."""
        qpos = np.concatenate([[0.0, 0.0, self.config.start_root_height, 1.0, 0.0, 0.0, 0.0], self.config.start_joint_pos])
        return qpos, np.zeros(self.model.nv)

    def start_state(self, ref: ReferenceFrames) -> tuple[np.ndarray, np.ndarray]:
        q = np.clip(ref.joint_pos, self.joint_lower, self.joint_upper)
        qpos = np.concatenate([ref.root_pos, ref.root_quat, q], axis=-1)
        # free-joint velocity: linear in the world frame, angular in the body frame (MuJoCo)
        qvel = np.concatenate([ref.root_lin_vel_w, quat_apply_inverse(ref.root_quat, ref.root_ang_vel_w), ref.joint_vel], axis=-1)
        return qpos, qvel

    # ------------------------------------------------------------------ policy
    def reset(self, n: int) -> None:
        self.obs.reset(n)

    def act(self, rows: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, reference_obs: np.ndarray) -> np.ndarray:
        obs = self.obs(rows, qpos, qvel, reference_obs)
        (raw,) = self.session.run([self._out], {self._in: pad_rows(obs)})
        raw = raw[: len(obs)]
        self.obs.push(rows, obs, raw)
        c = self.config
        return self.pose_ctrl(self.obs.default_q + c.action_scale * np.clip(raw, -c.action_clip, c.action_clip))

    def describe(self) -> dict:
        return {**super().describe(), "onnx": self.onnx_path, "model": self.model_path, "config": dataclasses.asdict(self.config)}
