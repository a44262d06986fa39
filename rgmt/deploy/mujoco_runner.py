"""Drive plain MuJoCo with an exported policy: numpy + onnxruntime + mujoco, nothing else.

This is what a person deploying rgmt writes: read the ONNX file and its metadata, build the
observation exactly as the metadata describes it, turn actions into PD targets, step physics,
and (here) measure tracking against the reference with the same metrics as the training code's
evaluation. Running it on the policy that ``recipes/evaluate.py --onnx`` evaluates is a
sim-to-sim check of our own env: the two must agree (``tests/test_deploy.py``).

    python -m rgmt.deploy.mujoco_runner --onnx export/policy.onnx --reference ref.npz

(``ref.npz`` from ``MotionLibrary.export_reference``, e.g. ``python -m rgmt.motion reference``.)
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import mujoco
import numpy as np

from rgmt.deploy.metadata import PolicyMetadata, read_metadata
from rgmt.deploy.npmath import projected_gravity, quat_apply_inverse, quat_conjugate, quat_mul, quat_to_tangent_normal, quat_yaw
from rgmt.deploy.reference import ReferenceClip, load_reference
from rgmt.errors import IncompatiblePolicyError, require_file, run_main

# A command source: control step k -> (command window [2L+1, 38], mask [2L+1], q_ref [29],
# reference root quaternion now [4] wxyz, read only by policies with uses_ref_root_orientation).
CommandSource = Callable[[int], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]


class OnnxTracker:
    """The policy side of the loop: history, ONNX inference, action → joint targets."""

    def __init__(self, onnx_path: str | Path, num_threads: int = 1):
        import onnxruntime as ort

        self.meta: PolicyMetadata = read_metadata(onnx_path)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(num_threads)
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(onnx_path), opts, providers=["CPUExecutionProvider"])
        m = self.meta
        self.default_joint_pos = np.asarray(m.default_joint_pos, dtype=np.float64)
        self.action_scale = np.asarray(m.action_scale, dtype=np.float64)
        self.history: np.ndarray | None = None
        self.last_action = np.zeros(len(m.joint_names), dtype=np.float32)
        self._feeds: dict | None = None

    def reset(self) -> None:
        self.history = None
        self.last_action[:] = 0.0

    def observe(self, root_quat: np.ndarray, ang_vel_b: np.ndarray, joint_pos: np.ndarray, joint_vel: np.ndarray) -> np.ndarray:
        """o_t in the metadata's ``proprio_layout``: the one implementation every runner uses.

        ``root_quat`` (wxyz) and ``ang_vel_b`` are the pelvis orientation and body-frame angular
        velocity (MuJoCo's free-joint ``qpos[3:7]`` / ``qvel[3:6]``, or the G1's pelvis IMU
        quaternion and gyro); joints are in the metadata's ``joint_names`` order.
        """
        return np.concatenate([
            projected_gravity(np.asarray(root_quat, dtype=np.float64)), ang_vel_b, joint_pos - self.default_joint_pos,
            joint_vel, self.last_action,
        ]).astype(np.float32)

    def proprio(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """:meth:`observe` from free-joint qpos/qvel (MuJoCo conventions)."""
        return self.observe(qpos[3:7], qvel[3:6], qpos[7:], qvel[6:])

    def step(self, root_quat, ang_vel_b, joint_pos, joint_vel, command) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One control step from a measured state and a command ``(window, mask, q_ref, ref_root_quat)``
        (a :data:`CommandSource`'s value): ``(q_target [29], action [29], observation)``.

        The plain-MuJoCo runner and the robot controller (:mod:`rgmt.deploy.controller`) both call
        this, so the observation, the heading-error input and the control law exist once.
        """
        window, mask, q_ref, ref_root_quat = command
        obs = self.observe(root_quat, ang_vel_b, joint_pos, joint_vel)
        orientation = self.ref_root_orientation(root_quat, ref_root_quat) if self.meta.uses_ref_root_orientation else None
        action = self.act(obs, window, mask, orientation)
        return self.targets(q_ref, action), action, obs

    def _push(self, obs: np.ndarray) -> np.ndarray:
        k = self.meta.history_length
        if self.history is None:
            self.history = np.repeat(obs[None], k, axis=0)
            if self.meta.history_padding == "zeros":
                self.history[:-1] = 0.0
        else:
            self.history = np.concatenate([self.history[1:], obs[None]], axis=0)
        return self.history

    @staticmethod
    def ref_root_orientation(root_quat: np.ndarray, ref_root_quat: np.ndarray) -> np.ndarray:
        """The reference root orientation in the robot root frame (``REF_ROOT_ORIENTATION_LAYOUT``)."""
        return quat_to_tangent_normal(quat_mul(quat_conjugate(root_quat), ref_root_quat)).astype(np.float32)

    def act(self, obs: np.ndarray, window: np.ndarray, mask: np.ndarray, ref_root_orientation: np.ndarray | None = None) -> np.ndarray:
        """The clipped action for this step (also remembered as the next step's ``last_action``)."""
        feeds = {"proprio_history": self._push(obs)[None], "command_window": window[None].astype(np.float32), "actor_proprio": obs[None]}
        if self.meta.uses_mask:
            feeds["command_window_mask"] = mask[None].astype(bool)
        if self.meta.uses_ref_root_orientation:
            if ref_root_orientation is None:
                raise ValueError("this policy reads the reference root orientation (uses_ref_root_orientation); pass it to act()")
            feeds["actor_ref_root_orientation"] = np.asarray(ref_root_orientation, dtype=np.float32)[None]
        self._feeds = feeds
        (action,) = self.session.run(["action"], feeds)
        a = np.clip(action[0], -self.meta.action_clip, self.meta.action_clip).astype(np.float32)
        self.last_action = a
        return a

    def warm_up(self) -> None:
        """Run the last step's inputs through the network again, changing nothing: after 20 ms idle
        the first inference takes about twice as long (caches), so a robot loop calls this just
        before it waits for the state it will act on (:mod:`rgmt.deploy.controller`)."""
        if self._feeds is not None:
            self.session.run(["action"], self._feeds)

    def targets(self, q_ref: np.ndarray, action: np.ndarray) -> np.ndarray:
        return q_ref + self.action_scale * action


@dataclass
class RunResult:
    clip: str
    steps: int
    success: bool
    fell_at_step: int | None
    mpjpe_mm: float
    mpkpe_mm: float
    vel_mm_per_frame: float
    acc_mm_per_frame2: float
    heading_deg: float


class TrackingMetrics:
    """Running sums of the evaluation metrics (definitions: ``rgmt.evaluation.metrics``)."""

    def __init__(self, root: int, keypoints: np.ndarray):
        self.root, self.kp = root, keypoints
        self.sums = dict.fromkeys(("mpjpe", "mpkpe", "vel", "acc", "heading"), 0.0)
        self.counts = dict.fromkeys(("pos", "vel", "acc"), 0)
        self.hist: list[tuple[np.ndarray, np.ndarray]] = []

    def add(self, bp: np.ndarray, rp: np.ndarray, root_quat: np.ndarray, ref_root_quat: np.ndarray, count_position: bool = True) -> None:
        if count_position:
            d = float(quat_yaw(root_quat) - quat_yaw(ref_root_quat))
            self.sums["heading"] += np.degrees(abs((d + np.pi) % (2 * np.pi) - np.pi))
            rel = (bp - bp[self.root]) - (rp - rp[self.root])
            self.sums["mpjpe"] += 1000.0 * np.linalg.norm(rel, axis=-1).mean()
            self.sums["mpkpe"] += 1000.0 * np.linalg.norm(bp[self.kp] - rp[self.kp], axis=-1).mean()
            self.counts["pos"] += 1
        self.hist = (self.hist + [(bp[self.kp], rp[self.kp])])[-3:]
        if len(self.hist) >= 2:
            (b1, r1), (b2, r2) = self.hist[-2:]
            self.sums["vel"] += 1000.0 * np.linalg.norm((b2 - b1) - (r2 - r1), axis=-1).mean()
            self.counts["vel"] += 1
        if len(self.hist) == 3:
            (b0, r0), (b1, r1), (b2, r2) = self.hist
            self.sums["acc"] += 1000.0 * np.linalg.norm((b2 - 2 * b1 + b0) - (r2 - 2 * r1 + r0), axis=-1).mean()
            self.counts["acc"] += 1

    def result(self) -> dict:
        mean = lambda s, c: self.sums[s] / self.counts[c] if self.counts[c] else float("nan")  # noqa: E731
        return {"mpjpe_mm": mean("mpjpe", "pos"), "mpkpe_mm": mean("mpkpe", "pos"),
                "vel_mm_per_frame": mean("vel", "vel"), "acc_mm_per_frame2": mean("acc", "acc"), "heading_deg": mean("heading", "pos")}


def default_model_path() -> Path:
    """The G1 scene shipped beside this package (an export folder carries its own copy)."""
    return Path(__file__).resolve().parents[1] / "robot" / "assets" / "scene_g1.xml"


def _actuator_order(model: mujoco.MjModel, joint_names: list[str]) -> np.ndarray:
    """Actuator index driving each metadata joint (the export's joint order, not the file's)."""
    by_joint = {}
    for a in range(model.nu):
        if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT:
            by_joint[mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, model.actuator_trnid[a, 0])] = a
    missing = [j for j in joint_names if j not in by_joint]
    if missing:
        raise ValueError(f"the MuJoCo model has no position actuator for joints {missing}")
    qadr = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in joint_names]
    if qadr != list(range(7, 7 + len(joint_names))):
        raise ValueError("the model's joint order differs from the policy's; qpos[7:] must follow the metadata's joint_names")
    return np.array([by_joint[j] for j in joint_names])


def offline_commands(reference: ReferenceClip, meta: PolicyMetadata) -> CommandSource:
    """Commands from a recorded reference, with the policy's window convention."""
    def source(k: int):
        window, mask = reference.window(k, meta.window_half_length, meta.lookahead)
        f = min(k, reference.num_frames - 1)
        return window, mask, reference.joint_pos[f], reference.root_quat[f]
    return source


def run_clip(
    tracker: OnnxTracker,
    reference: ReferenceClip,
    model: mujoco.MjModel | None = None,
    commands: CommandSource | None = None,
    steps: int | None = None,
    start_frame: int = 0,
) -> RunResult:
    """Track ``reference`` from ``start_frame`` (reset to its state) for ``steps`` control steps."""
    meta = tracker.meta
    model = mujoco.MjModel.from_xml_path(str(default_model_path())) if model is None else model
    if abs(model.opt.timestep - meta.physics_dt) > 1e-9 or abs(1.0 / reference.fps - meta.control_dt) > 1e-6:
        raise IncompatiblePolicyError(
            f"timing mismatch: model dt {model.opt.timestep}, policy physics dt {meta.physics_dt}, reference "
            f"{reference.fps:g} fps vs control dt {meta.control_dt} ({1.0 / meta.control_dt:g} Hz)", f"reference {reference.name!r}",
            f"export the reference from a library at {1.0 / meta.control_dt:g} fps (MotionLibrary.export_reference)")
    if reference.joint_pos.shape[1] != len(meta.joint_names):
        raise IncompatiblePolicyError(
            f"the policy drives {len(meta.joint_names)} joints but the reference has {reference.joint_pos.shape[1]}",
            f"reference {reference.name!r}", "export the reference from an rgmt MotionLibrary (MotionLibrary.export_reference)")
    act_ids = _actuator_order(model, meta.joint_names)
    data = mujoco.MjData(model)
    commands = commands or offline_commands(reference, meta)
    body_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in reference.body_names])
    root = reference.body_names.index(meta.root_body)
    kp = np.array([reference.body_names.index(b) for b in meta.keypoint_bodies])
    steps = reference.num_frames - 1 - start_frame if steps is None else int(steps)

    # reset to the reference state (as the env's reference state initialisation, without noise)
    f = start_frame
    data.qpos[:3], data.qpos[3:7], data.qpos[7:] = reference.root_pos[f], reference.root_quat[f], reference.joint_pos[f]
    if meta.start_joint_lower is not None:
        data.qpos[7:] = np.clip(data.qpos[7:], meta.start_joint_lower, meta.start_joint_upper)
    data.qvel[:3] = reference.root_lin_vel_w[f]
    data.qvel[3:6] = quat_apply_inverse(reference.root_quat[f], reference.root_ang_vel_w[f])
    data.qvel[6:] = reference.joint_vel[f]
    mujoco.mj_forward(model, data)
    tracker.reset()
    metrics = TrackingMetrics(root, kp)
    metrics.add(data.xpos[body_ids].copy(), reference.body_pos_w[f], data.xquat[body_ids[root]], reference.root_quat[f], count_position=False)
    fell_at = None
    for k in range(steps):
        data.ctrl[act_ids], _, _ = tracker.step(data.qpos[3:7], data.qvel[3:6], data.qpos[7:], data.qvel[6:], commands(f + k))
        for _ in range(meta.decimation):
            mujoco.mj_step(model, data)
        ref_frame = min(f + k + 1, reference.num_frames - 1)
        if not np.isfinite(data.qpos).all() or abs(data.qpos[2] - reference.root_pos[ref_frame, 2]) > meta.fall_height_threshold:
            fell_at = k
            break
        metrics.add(data.xpos[body_ids].copy(), reference.body_pos_w[ref_frame], data.xquat[body_ids[root]], reference.root_quat[ref_frame])
    return RunResult(clip=reference.name, steps=steps, success=fell_at is None, fell_at_step=fell_at, **metrics.result())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m rgmt.deploy.mujoco_runner", description=__doc__.split("\n\n")[0])
    p.add_argument("--onnx", required=True, help="exported policy (recipes/export_onnx.py)")
    p.add_argument("--reference", required=True, nargs="+", help="reference .npz files (MotionLibrary.export_reference)")
    p.add_argument("--model", default=None, help="MuJoCo scene XML (default: scene_g1.xml beside the ONNX file, else rgmt's)")
    p.add_argument("--steps", type=int, default=None, help="control steps per clip (default: the whole clip)")
    p.add_argument("--json", default=None, help="also write the results here")
    args = p.parse_args(argv)
    require_file(args.onnx, "ONNX policy")
    for r in args.reference:
        require_file(r, "reference")
    tracker = OnnxTracker(args.onnx)
    xml = Path(args.model) if args.model else Path(args.onnx).with_name(tracker.meta.model_file)
    model = mujoco.MjModel.from_xml_path(str(xml if xml.is_file() else default_model_path()))
    results = [run_clip(tracker, load_reference(r), model, steps=args.steps) for r in args.reference]
    print(f"{'clip':<32} {'steps':>6} {'success':>8} {'MPJPE':>8} {'MPKPE':>8} {'E_vel':>7} {'E_acc':>7} {'E_yaw°':>7}")
    for r in results:
        print(f"{r.clip[:32]:<32} {r.steps:>6} {str(r.success):>8} {r.mpjpe_mm:>8.1f} {r.mpkpe_mm:>8.1f} {r.vel_mm_per_frame:>7.2f} {r.acc_mm_per_frame2:>7.2f} {r.heading_deg:>7.1f}")
    if args.json:
        Path(args.json).write_text(json.dumps([asdict(r) for r in results], indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))  # a user's mistake (rgmt.errors.UserError): one line, status 2; --debug: traceback
