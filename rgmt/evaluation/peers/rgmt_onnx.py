"""An exported rgmt policy run as a peer: on another MuJoCo model of the G1, under the protocol.

rgmt's env simulates rgmt's own model. To ask how a policy does on someone else's model of the
robot (TWIST2's, with torque motors at 1 ms physics, the way the real G1's motor drivers run
their PD), the policy leaves the env: its ONNX export runs through the torch-free runner's policy
side (:class:`rgmt.deploy.mujoco_runner.OnnxTracker`: the same observation, history, heading
input and control law as on the robot), one per episode, inside the peer evaluator. The model's
actuators become the PD of the policy's metadata (kp, kd, torque limits), computed by MuJoCo at
the model's own physics step; the policy acts every ``control_dt``.

The command window comes from the library at the episode's frame (the offline convention of
:class:`rgmt.transforms.CommandWindow`); command noise is not applied here.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import torch

from rgmt.deploy.npmath import quat_apply_inverse
from rgmt.evaluation.peers.base import Peer, PeerError, ReferenceFrames, pd_actuated_model
from rgmt.motion.library import MotionLibrary
from rgmt.robot import g1

__all__ = ["RgmtOnnxPeer"]


class RgmtOnnxPeer(Peer):
    """``onnx_path`` (an rgmt export) on the model ``model_path`` (see the module docstring)."""

    config_type = dict  # no recipe flags of its own

    def __init__(self, onnx_path: str | Path, model_path: str | Path, library: MotionLibrary, name: str | None = None):
        from rgmt.deploy.mujoco_runner import OnnxTracker

        self.tracker = OnnxTracker(onnx_path)
        m = self.meta = self.tracker.meta
        if tuple(m.joint_names) != g1.JOINT_NAMES:
            raise PeerError(onnx_path, "the policy's joints are not rgmt's 29 JOINT_NAMES in order")
        self.model, self.actuators = pd_actuated_model(model_path, np.asarray(m.kp, float), np.asarray(m.kd, float),
                                                       np.asarray(m.effort_limit, float))
        self.physics_dt = float(self.model.opt.timestep)
        self.policy_dt = self.reference_dt = float(m.control_dt)
        if abs(self.policy_dt / self.physics_dt - round(self.policy_dt / self.physics_dt)) > 1e-6:
            raise PeerError(model_path, f"its physics step {self.physics_dt} s does not divide the policy's {self.policy_dt} s")
        self.library = library
        self.name = name or f"{Path(onnx_path).parent.name or Path(onnx_path).stem}@{Path(model_path).stem}"
        self.source = f"{onnx_path} on {model_path}"
        self.onnx_path, self.model_path = str(onnx_path), str(model_path)
        self.lower = np.asarray(m.start_joint_lower if m.start_joint_lower is not None else self.model.jnt_range[1:, 0], float)
        self.upper = np.asarray(m.start_joint_upper if m.start_joint_upper is not None else self.model.jnt_range[1:, 1], float)
        self.episodes: list = []

    def start_state(self, ref: ReferenceFrames) -> tuple[np.ndarray, np.ndarray]:
        qpos = np.concatenate([ref.root_pos, ref.root_quat, np.clip(ref.joint_pos, self.lower, self.upper)], axis=-1)
        qvel = np.concatenate([ref.root_lin_vel_w, quat_apply_inverse(ref.root_quat, ref.root_ang_vel_w), ref.joint_vel], axis=-1)
        return qpos, qvel

    def reset(self, n: int) -> None:
        self.episodes = []
        for _ in range(n):  # one history per episode, one ONNX session for all
            t = copy.copy(self.tracker)
            t.history, t._feeds, t.last_action = None, None, np.zeros_like(self.tracker.last_action)
            self.episodes.append(t)

    def reference_observation(self, ref: ReferenceFrames) -> np.ndarray:
        """Per env: the command window [W·38], its mask [W], q_ref [29] and the reference root quaternion [4], flat."""
        clip, frame = torch.as_tensor(ref.clip, device=self.library.device), torch.as_tensor(ref.frame, device=self.library.device)
        window, valid = self.library.window(clip, frame, self.meta.window_half_length)
        cmd = window["command"].detach().cpu().numpy().astype(np.float64)
        return np.concatenate([cmd.reshape(len(cmd), -1), valid.cpu().numpy().astype(np.float64), ref.joint_pos, ref.root_quat], axis=-1)

    def act(self, rows: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, reference_obs: np.ndarray) -> np.ndarray:
        W = 2 * self.meta.window_half_length + 1
        targets = np.empty((len(rows), len(self.actuators)))
        for j, i in enumerate(rows):
            r = reference_obs[j]
            window, mask = r[: W * 38].reshape(W, 38), r[W * 38 : W * 39] > 0.5
            q_ref, ref_quat = r[W * 39 : W * 39 + 29], r[W * 39 + 29 :]
            target, _, _ = self.episodes[i].step(qpos[j, 3:7], qvel[j, 3:6], qpos[j, 7:], qvel[j, 6:], (window, mask, q_ref, ref_quat))
            targets[j] = target
        return self.pose_ctrl(targets)

    def describe(self) -> dict:
        return {**super().describe(), "onnx": self.onnx_path, "model": self.model_path}

