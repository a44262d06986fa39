"""G1TrackingEnv: many G1s tracking reference motions, as one TorchRL ``EnvBase``.

Per step: action → PD targets around the reference joints → batched physics → observations,
reward terms and terminations from small pure functions (``observations``, ``rewards``,
``terminations``), all batched torch on the env's device. Resets are partial (``"_reset"``),
start from reference states (or, for fall-recovery envs, from a randomised fallen state), and
never loop over environments in Python; only the simulator backend touches individual worlds.

Output keys (see ``rgmt.keys``): ``proprio`` (93), ``command`` (38), ``privileged``,
``ref_root_orientation`` (6; the actor reads it only where the transforms say so),
``motion_clip``, ``motion_frame``, ``is_recovery``, and ``info/*`` with every reward term and
per-step statistics (unstable worlds, recovery outcomes, assist force).
"""

from __future__ import annotations

import contextlib
import copy
import math
from dataclasses import asdict
from pathlib import Path
from typing import Sequence

import mujoco
import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from rgmt import keys
from rgmt.envs import observations as obs_terms
from rgmt.envs import rewards as rew
from rgmt.envs import terminations as term
from rgmt.envs.config import G1TrackingEnvConfig
from rgmt.envs.get_up_reference import GetUpReference, attach_get_up_clips
from rgmt.envs.randomization import DomainRandomizer, check_latency_share, draw_latency
from rgmt.envs.streams import KeyedStreams
from rgmt.envs.sampling import make_start_sampler
from rgmt.envs.sim import SimBackend, make_sim_backend
from rgmt.errors import IncompatiblePolicyError
from rgmt.math.quaternion import quat_apply_inverse, quat_from_euler_xyz, quat_mul, quat_yaw
from rgmt.motion.get_up import GetUpSegments, root_gravity
from rgmt.motion.library import MotionLibrary
from rgmt.robot import g1

REWARD_TERMS = tuple(rew.TERM_WEIGHTS)
INFO_FLOAT_KEYS = REWARD_TERMS + ("assist_force",)
INFO_BOOL_KEYS = ("unstable", "recovery_success", "recovery_failure", "fell")


def check_device(device) -> torch.device:
    """The device, or a clear error when CUDA is asked for and torch sees none."""
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError(f"device {device} was requested but torch sees no CUDA device (torch {torch.__version__})")
    return device


def make_library(motions, device, mirror: bool = False) -> MotionLibrary:
    """``None`` → bundled clips; a MotionLibrary; a saved library (.pt); or motion files/folders.
    ``mirror`` adds each clip's left-right mirror image; it needs motion files (or the bundled clips)."""
    device = check_device(device)
    if motions is None:
        return MotionLibrary.bundled(device=device, mirror=mirror)
    if isinstance(motions, (list, tuple)) and len(motions) == 1:
        motions = motions[0]
    built = isinstance(motions, MotionLibrary) or (isinstance(motions, (str, Path)) and str(motions).endswith(".pt"))
    if built and mirror:
        raise ValueError("mirror=True needs motion files or folders: a built MotionLibrary or saved library .pt "
                         "holds finished clips; pass the files it was made from")
    if isinstance(motions, MotionLibrary):
        return motions.to(device)
    if built:
        return MotionLibrary.load(motions, device=device)
    return MotionLibrary.from_paths(motions, device=device, mirror=mirror)


class G1TrackingEnv(EnvBase):
    """Batched whole-body motion tracking for the 29-DoF G1 (see module docstring)."""

    def __init__(
        self,
        motions: MotionLibrary | str | Path | Sequence[str | Path] | None = None,
        num_envs: int = 1,
        device: torch.device | str = "cpu",
        config: G1TrackingEnvConfig | None = None,
        model_path: str | Path | None = None,
        seed: int | None = None,
        model: mujoco.MjModel | None = None,
    ):
        super().__init__(device=check_device(device), batch_size=torch.Size([num_envs]))
        self.config = cfg = copy.deepcopy(config) if config is not None else G1TrackingEnvConfig()
        self.num_envs = n = int(num_envs)
        self.motion_library = lib = make_library(motions, self.device)
        if model is not None:
            g1.validate_model(model)
        self.model = model if model is not None else g1.load_model(model_path)
        self.decimation = int(cfg.decimation)
        self.step_dt = self.model.opt.timestep * self.decimation
        if abs(self.step_dt * lib.fps - 1.0) > 1e-6:
            raise IncompatiblePolicyError(
                f"control step {self.step_dt:g} s (physics {self.model.opt.timestep:g} s x decimation {self.decimation}) "
                f"does not match the motion library's {lib.fps:g} fps", lib.source or "the motion library",
                f"build the library at {1 / self.step_dt:g} fps")
        dev = self.device
        self._rng = torch.Generator(device=dev)
        self._rng.manual_seed(0 if seed is None else int(seed))
        self._streams: KeyedStreams | None = None  # set_streams: per-row keyed draws instead (evaluation)

        dr = cfg.domain_randomization
        self.sim: SimBackend = make_sim_backend(
            cfg.sim, self.model, n, decimation=self.decimation, device=dev,
            num_threads=cfg.num_threads or None, max_joint_velocity=cfg.max_joint_velocity,
            per_env_models=dr.enabled, options=asdict(cfg.warp) if cfg.sim == "warp" else None,
        )
        self.randomizer = DomainRandomizer(dr, self.sim, self.step_dt, dev) if dr.enabled else None
        if self.randomizer is not None:
            self.randomizer.randomize_models(torch.Generator(device=dev).manual_seed(0 if seed is None else int(seed)))

        # --- indices and constants
        self._kp_model = torch.as_tensor([g1.BODY_NAMES.index(b) for b in g1.KEYPOINT_BODIES], device=dev)
        self._kp_lib = lib.body_index(g1.KEYPOINT_BODIES)
        self._anchor_kp = g1.KEYPOINT_BODIES.index(g1.ANCHOR_BODY)
        self._ee_kp = torch.as_tensor([g1.KEYPOINT_BODIES.index(b) for b in g1.END_EFFECTOR_BODIES], device=dev)
        self._root_lib = int(lib.body_index([g1.ROOT_BODY])[0])
        self._assist_body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, cfg.fall_recovery.assist_body)
        self._penalised = torch.tensor([b not in g1.CONTACT_ALLOWED_BODIES for b in g1.BODY_NAMES], device=dev)
        f32 = dict(device=dev, dtype=torch.float32)
        self.default_joint_pos = torch.as_tensor(g1.DEFAULT_JOINT_POS, **f32)
        jr = torch.as_tensor(self.model.jnt_range[1:], **f32)
        self.joint_lower, self.joint_upper = jr[:, 0], jr[:, 1]
        self.soft_lower, self.soft_upper = rew.soft_joint_limits(jr[:, 0], jr[:, 1], cfg.reward.soft_joint_limit_factor)
        scale = cfg.action_scale
        self.action_scale = (torch.as_tensor(g1.ACTION_SCALE, **f32) if scale == "beyondmimic"
                             else torch.full((g1.NUM_JOINTS,), float(scale), **f32))
        self.max_episode_steps = max(1, int(round(cfg.termination.episode_length_s / self.step_dt)))
        self.recovery_window_steps = max(1, int(round(cfg.fall_recovery.window_s / self.step_dt)))

        # --- per-env state (all tensors, no per-env Python objects)
        z = lambda *s, dtype=torch.float32: torch.zeros(*s, device=dev, dtype=dtype)  # noqa: E731
        self.clip = z(n, dtype=torch.long)
        self.frame = z(n, dtype=torch.long)
        self.start_clip = z(n, dtype=torch.long)
        self.start_frame = z(n, dtype=torch.long)
        self.episode_step = z(n, dtype=torch.long)
        self.last_action = z(n, g1.NUM_JOINTS)
        lo, hi = (int(v) for v in cfg.action_delay_steps)
        if not 0 <= lo <= hi:
            raise ValueError(f"action_delay_steps must be (lo, hi) with 0 <= lo <= hi control steps, got {cfg.action_delay_steps}")
        self.action_delay = z(n, dtype=torch.long)  # per env, drawn at reset
        # the last hi + 1 PD targets, newest first: what reaches the motors is action_delay steps old
        self._target_history = z(n, hi + 1, g1.NUM_JOINTS) if hi > 0 else None
        self._env_index = torch.arange(n, device=dev)
        plo, phi = (int(v) for v in cfg.physics_delay_steps)
        if not 0 <= plo <= phi <= self.decimation:
            raise ValueError(f"physics_delay_steps must be (lo, hi) with 0 <= lo <= hi <= decimation ({self.decimation}) "
                             f"physics steps, got {cfg.physics_delay_steps} (longer delays: action_delay_steps)")
        self.physics_delay = z(n, dtype=torch.long)  # per env, drawn at reset
        # the target the motors were last sent: it drives the first physics_delay steps of the next control step
        self._sent_target = z(n, g1.NUM_JOINTS) if phi > 0 else None
        self.recovering = z(n, dtype=torch.bool)
        self.reference_held = z(n, dtype=torch.bool)  # hold_reference: the frame stays while set
        self.recovery_env = z(n, dtype=torch.bool)
        self.recovery_steps = z(n, dtype=torch.long)
        self.assist_magnitude = z(n)
        self.assist_scale = 1.0  # set by the curriculum (trainer) from training progress
        self.recovery_scale = 1.0  # factor on the fall-recovery probability (curriculum)
        self.latency_scale = 1.0  # share of resets that draw an action delay (latency curriculum)
        self.sampler = make_start_sampler(lib, cfg.reset)  # the user's clips only
        self.get_up: GetUpReference | None = None
        fr = cfg.fall_recovery
        if fr.enabled and fr.get_up_reference:
            self.motion_library, get_up_clips = attach_get_up_clips(lib, fr.get_up_motions, fr.get_up_clip_pattern, dev)
            segments = GetUpSegments.find(self.motion_library, get_up_clips, pattern=fr.get_up_clip_pattern)
            self.get_up = GetUpReference(self.motion_library, segments, n, dev, fr.get_up_nearest)
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        n, dev = self.batch_size, self.device
        priv = obs_terms.privileged_dim(len(g1.KEYPOINT_BODIES))
        info = Composite(
            {k: Unbounded(shape=n, device=dev) for k in INFO_FLOAT_KEYS}
            | {k: Binary(n=1, shape=(*n, 1), device=dev, dtype=torch.bool) for k in INFO_BOOL_KEYS},
            shape=n, device=dev,
        )
        self.observation_spec = Composite(
            {
                keys.PROPRIO: Unbounded(shape=(*n, keys.PROPRIO_DIM), device=dev),
                keys.COMMAND: Unbounded(shape=(*n, keys.COMMAND_DIM), device=dev),
                keys.PRIVILEGED: Unbounded(shape=(*n, priv), device=dev),
                keys.REF_ROOT_ORIENTATION: Unbounded(shape=(*n, keys.REF_ROOT_ORIENTATION_DIM), device=dev),
                keys.MOTION_CLIP: Bounded(0, self.motion_library.num_clips - 1, shape=n, dtype=torch.int64, device=dev),
                keys.MOTION_FRAME: Bounded(0, int(self.motion_library.clip_length.max()) - 1, shape=n, dtype=torch.int64, device=dev),
                keys.RECOVERY: Binary(n=1, shape=(*n, 1), device=dev, dtype=torch.bool),
                "info": info,
            },
            shape=n, device=dev,
        )
        clip = self.config.action_clip
        self.action_spec = Bounded(-clip, clip, shape=(*n, g1.NUM_JOINTS), device=dev)
        self.reward_spec = Unbounded(shape=(*n, 1), device=dev)
        flag = lambda: Categorical(2, shape=(*n, 1), dtype=torch.bool, device=dev)  # noqa: E731
        self.done_spec = Composite(done=flag(), terminated=flag(), truncated=flag(), shape=n, device=dev)

    def _set_seed(self, seed: int | None) -> None:
        self._rng.manual_seed(0 if seed is None else int(seed))

    # ------------------------------------------------------------------ reference helpers
    def _reference(self, clip: Tensor, frame: Tensor) -> TensorDict:
        return self.motion_library.get(clip, frame)

    def _reference_joints(self) -> Tensor:
        """The joints the PD targets are residuals around: the tracked reference's (a get-up
        segment's where one plays), at the frame the policy was shown."""
        clip, frame = (self.clip, self.frame) if self.get_up is None else self.get_up.index(self.clip, self.frame)
        return self.motion_library.get(clip, frame, keys=("joint_pos",))["joint_pos"]

    def _tracked(self) -> tuple[TensorDict, Tensor, Tensor]:
        """What every env tracks now: the reference frames, clip and frame (a get-up segment's
        where one plays, else the user's motion)."""
        if self.get_up is None:
            return self._reference(self.clip, self.frame), self.clip, self.frame
        clip, frame = self.get_up.index(self.clip, self.frame)
        return self.get_up.reference(self.clip, self.frame), clip, frame

    def _robot_keypoints(self, state) -> dict[str, Tensor]:
        i = self._kp_model
        return {k: getattr(state, k)[:, i] for k in ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")}

    def _ref_keypoints(self, ref: TensorDict) -> dict[str, Tensor]:
        i = self._kp_lib
        return {k: ref[k][:, i] for k in ("body_pos_w", "body_quat_w", "body_lin_vel_w", "body_ang_vel_w")}

    def set_streams(self, streams: KeyedStreams | None) -> None:
        """Draw from per-row keyed streams (:mod:`rgmt.envs.streams`) instead of the env's
        generator, from the next reset on: an evaluation keys them by segment, so what a
        segment draws (latency, pushes, model randomisation, start noise) is its own whatever
        shares its batch. The model randomisation is drawn again from them. ``None``: the generator."""
        if streams is not None and streams.num_rows != self.num_envs:
            raise ValueError(f"streams for {streams.num_rows} rows on an env of {self.num_envs}")
        self._streams = None if streams is None else streams.to(self.device)
        if self.randomizer is not None and streams is not None:
            self.randomizer.randomize_models(streams=self._streams.child("model"))

    def _stream(self, name: str) -> KeyedStreams | None:
        return None if self._streams is None else self._streams.child(name)

    def _rand(self, ids: Tensor, shape: tuple[int, ...] = (), dtype=torch.float32) -> Tensor:
        """U[0, 1) [len(ids), *shape]: the rows' keyed streams, else one draw of the generator."""
        if self._streams is not None:
            return self._streams.uniform(shape, ids, dtype=dtype)
        return torch.rand((ids.numel(), *shape), device=self.device, generator=self._rng, dtype=dtype)

    def _uniform(self, ids: Tensor, shape: tuple[int, ...], bound) -> Tensor:
        """U(-bound, bound) [len(ids), *shape]."""
        bound = torch.as_tensor(bound, device=self.device, dtype=torch.float32)
        return (self._rand(ids, shape) * 2 - 1) * bound

    @contextlib.contextmanager
    def _torch_threads(self):
        n = self.config.torch_threads
        if n <= 0 or self.device.type != "cpu" or torch.get_num_threads() == n:
            yield
            return
        before = torch.get_num_threads()
        torch.set_num_threads(n)
        try:
            yield
        finally:
            torch.set_num_threads(before)

    # ------------------------------------------------------------------ reset
    def _reset(self, tensordict: TensorDictBase | None = None, reset_clip=None, reset_frame=None, **kwargs) -> TensorDictBase:
        """Explicit starts (evaluation) are keyword arguments, ``env.reset(reset_clip=c, reset_frame=f)``
        with ints or [N] int tensors, so they pass through ``TransformedEnv`` (which forwards reset
        kwargs but only the reset and state keys of the input tensordict)."""
        with self._torch_threads():
            return self._reset_impl(tensordict, reset_clip, reset_frame)

    def _reset_proc_data(self, tensordict, tensordict_reset):
        # TorchRL merges the reset rows into the running tensordict here (one torch.where per
        # key); those small ops are several times slower on torch's multi-threaded path.
        with self._torch_threads():
            return super()._reset_proc_data(tensordict, tensordict_reset)

    def _start_tensor(self, value, name: str) -> Tensor:
        t = torch.as_tensor(0 if value is None else value, device=self.device).long().reshape(-1)
        if t.numel() == 1:
            t = t.expand(self.num_envs)
        if t.numel() != self.num_envs:
            raise ValueError(f"{name} needs one value or {self.num_envs} (one per env), got {t.numel()}")
        return t

    def _reset_impl(self, tensordict: TensorDictBase | None, reset_clip=None, reset_frame=None) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        ids = torch.arange(self.num_envs, device=self.device) if mask is None else mask.reshape(-1).nonzero().squeeze(-1)
        start = None
        if reset_clip is not None:
            clip, frame = self._start_tensor(reset_clip, "reset_clip"), self._start_tensor(reset_frame, "reset_frame")
            lib = self.motion_library
            bad = (clip < 0) | (clip >= lib.num_clips)
            if bool(bad.any()):
                raise IndexError(f"reset_clip {int(clip[bad][0])} out of range [0, {lib.num_clips})")
            length = lib.clip_length[clip]
            bad = (frame < 0) | (frame >= length)
            if bool(bad.any()):
                i = int(bad.nonzero()[0, 0])
                raise IndexError(f"reset_frame {int(frame[i])} out of range [0, {int(length[i])}) for clip {int(clip[i])}")
            start = (clip[ids], frame[ids])
        if ids.numel():
            self._reset_rows(ids, start)
        if ids.numel() == self.num_envs:
            ref, clip, frame = self._tracked()
            return self._observe(self.sim.state, ref, info=None, index=(clip, frame))
        return self._observe_reset(ids)

    def _reset_rows(self, ids: Tensor, start: tuple[Tensor, Tensor] | None = None) -> None:
        cfg, r = self.config, self.config.reset
        k = ids.numel()
        clip, frame = self.sampler.sample(k, generator=self._rng) if start is None else start
        self.clip[ids], self.frame[ids] = clip, frame
        self.start_clip[ids], self.start_frame[ids] = clip, frame
        self.episode_step[ids] = 0
        self.reference_held[ids] = False
        self.last_action[ids] = 0.0
        ref = self._reference(clip, frame)
        if self._target_history is not None:
            lo, hi = (int(v) for v in cfg.action_delay_steps)
            self.action_delay[ids] = draw_latency(k, lo, hi, self.latency_scale, device=self.device, generator=self._rng,
                                                  streams=self._stream("action_delay"), rows=ids)
            # until the first targets arrive the motors hold the start's reference pose (a = 0)
            self._target_history[ids] = ref["joint_pos"][:, None, :]
        if self._sent_target is not None:
            lo, hi = (int(v) for v in cfg.physics_delay_steps)
            self.physics_delay[ids] = draw_latency(k, lo, hi, self.latency_scale, device=self.device, generator=self._rng,
                                                   streams=self._stream("physics_delay"), rows=ids)
            self._sent_target[ids] = ref["joint_pos"]
        root_ref_pos, root_ref_quat = ref["root_pos"], ref["root_quat"]
        # --- reference state initialisation with BeyondMimic's noise ranges
        pos = root_ref_pos + self._uniform(ids, (3,), [r.pos_xy, r.pos_xy, r.pos_z])
        rpy = self._uniform(ids, (3,), [r.rot_roll_pitch, r.rot_roll_pitch, r.rot_yaw])
        quat = quat_mul(quat_from_euler_xyz(rpy[:, 0], rpy[:, 1], rpy[:, 2]), root_ref_quat)
        lin_vel = ref["body_lin_vel_w"][:, self._root_lib] + self._uniform(ids, (3,), [r.lin_vel_xy, r.lin_vel_xy, r.lin_vel_z])
        ang_vel_w = ref["body_ang_vel_w"][:, self._root_lib] + self._uniform(ids, (3,), [r.ang_vel_roll_pitch, r.ang_vel_roll_pitch, r.ang_vel_yaw])
        joints = (ref["joint_pos"] + self._uniform(ids, (g1.NUM_JOINTS,), r.joint_pos)).clamp(self.soft_lower, self.soft_upper)
        joint_vel = ref["joint_vel"].clone()
        # --- fall recovery: some envs start from a randomised unstable state instead
        fr = cfg.fall_recovery
        rec = torch.zeros(k, dtype=torch.bool, device=self.device)
        p_rec = fr.probability * self.recovery_scale
        if fr.enabled and p_rec > 0:
            rec = self._rand(ids) < p_rec
        m = int(rec.sum()) if fr.enabled and p_rec > 0 else 0  # the reset's one host read
        if m:
            down = ids[rec]
            tilt = self._uniform(down, (2,), fr.max_tilt)
            yaw = quat_yaw(root_ref_quat[rec]) + self._uniform(down, (), math.pi)
            quat[rec] = quat_from_euler_xyz(tilt[:, 0], tilt[:, 1], yaw)
            joints[rec] = (ref["joint_pos"][rec] + self._uniform(down, (g1.NUM_JOINTS,), fr.joint_noise)).clamp(self.joint_lower, self.joint_upper)
            clearance = fr.drop_clearance_min + self._rand(down) * (fr.drop_clearance_max - fr.drop_clearance_min)
            lin_vel[rec] = 0.0
            ang_vel_w[rec] = 0.0
            joint_vel[rec] = 0.0
        qpos = torch.cat([pos, quat, joints], dim=-1)
        qvel = torch.cat([lin_vel, quat_apply_inverse(quat, ang_vel_w), joint_vel], dim=-1)
        self.sim.set_state(ids, qpos, qvel, reset=True)
        if m:
            # lift each random pose so that its lowest body is `clearance` above the floor (no
            # start inside it), then drop it and let it settle, all in one simulator pass
            self.sim.settle(ids[rec], joints[rec], fr.settle_steps, clearance=clearance)
        self.recovery_env[ids] = rec
        self.recovering[ids] = rec
        self.recovery_steps[ids] = 0
        if self.get_up is not None:
            self.get_up.stop(self._row_mask(ids))
            if m:
                self._begin_get_up(ids[rec], ref["root_pos"][rec], ref["root_quat"][rec])
        self.assist_magnitude[ids] = self._rand(ids) * fr.assist_force_max * rec
        if self.randomizer is not None:
            self.randomizer.on_reset(ids, self._rand)

    def _row_mask(self, ids: Tensor) -> Tensor:
        return torch.zeros(self.num_envs, dtype=torch.bool, device=self.device).index_fill_(0, ids, True)

    def _begin_get_up(self, ids: Tensor, user_root_pos: Tensor, user_root_quat: Tensor) -> None:
        """Rows ``ids``, down now, play a get-up segment, unless the user's frame is itself not up
        (a crouch, a lying frame of a get-up clip): that one they hold, as without the reference."""
        seg = self.get_up.segments
        up = (user_root_pos[:, 2] >= seg.up_height) & (-root_gravity(user_root_quat)[:, 2] >= seg.up_cos_tilt)
        ids = ids[up]
        if ids.numel():
            state = self.sim.state_rows(ids)
            s = self._stream("get_up")
            u = s.uniform((), ids) if s is not None else torch.rand(ids.numel(), device=self.device, generator=self._rng)
            self.get_up.begin(ids, state.qpos[:, :3], state.qpos[:, 3:7], u)

    def begin_recovery(self, mask: Tensor) -> None:
        """The envs in ``mask`` [N] are down now: from the next step on they are in their recovery
        window (no instability terminations; up again when the termination criteria hold against
        the user's frame, which holds meanwhile) and, with ``get_up_reference``, play a get-up
        segment. What the deployment controller and the topple test do when they detect a fall."""
        mask = mask.to(device=self.device, dtype=torch.bool).reshape(self.num_envs) & ~self.recovering
        ids = mask.nonzero().squeeze(-1)
        if not ids.numel():
            return
        self.recovering[ids] = True
        self.recovery_steps[ids] = 0
        if self.get_up is not None:
            ref = self._reference(self.clip[ids], self.frame[ids])
            self._begin_get_up(ids, ref["root_pos"], ref["root_quat"])

    # ------------------------------------------------------------------ step
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        with self._torch_threads():
            return self._step_impl(tensordict)

    def _step_impl(self, tensordict: TensorDictBase) -> TensorDictBase:
        cfg = self.config
        # detached: physics is not differentiable, and a policy called outside no_grad must not make it seem so
        action = tensordict.get("action").detach().to(self.device).clamp(-cfg.action_clip, cfg.action_clip)
        if cfg.pd_anchor_key is None:
            q_ref = self._reference_joints()
        else:
            anchor = tensordict.get(cfg.pd_anchor_key, None)
            if anchor is None:
                raise KeyError(f"config.pd_anchor_key={cfg.pd_anchor_key!r} but the step input has no such key "
                               "(add CommandNoise(current_key=...) / TransformsConfig.noisy_command_key)")
            q_ref = anchor[..., 9 : 9 + g1.NUM_JOINTS].to(self.device)
        target = q_ref + self.action_scale * action
        if self._target_history is not None:
            self._target_history = torch.cat([target[:, None], self._target_history[:, :-1]], dim=1)
            target = self._target_history[self._env_index, self.action_delay]
        xfrc = self._external_forces()
        if self._sent_target is None:
            unstable = self.sim.step(target, xfrc)
        else:  # the new target lands physics_delay physics steps into the control step
            unstable = self.sim.step(target, xfrc, ctrl_prev=self._sent_target, delay=self.physics_delay)
            self._sent_target = target
        state = self.sim.state
        # advance the reference; recovery envs hold their frame until they have stood up
        self.episode_step += 1
        self.frame = torch.where(self.recovering | self.reference_held, self.frame, self.frame + 1)
        if self.get_up is not None:
            self.get_up.advance()
        ref, ref_clip, ref_frame = self._tracked()
        robot_kp, ref_kp = self._robot_keypoints(state), self._ref_keypoints(ref)
        # up or not is judged against the user's motion, also while a get-up segment plays
        user_ref = ref if self.get_up is None else self._reference(self.clip, self.frame)
        user_kp = ref_kp if self.get_up is None else self._ref_keypoints(user_ref)

        # --- reward
        terms = rew.tracking_terms(robot_kp, ref_kp, self._anchor_kp, cfg.reward)
        terms["action_rate"] = rew.action_rate(action, self.last_action)
        terms["joint_limit"] = rew.joint_limit_violation(state.qpos[:, 7:], self.soft_lower, self.soft_upper)
        terms["undesired_contacts"] = rew.undesired_contacts(state.contact_force, self._penalised, cfg.reward.undesired_contact_threshold)
        anchor_pos, anchor_quat = robot_kp["body_pos_w"][:, self._anchor_kp], robot_kp["body_quat_w"][:, self._anchor_kp]
        in_window = self.recovering.to(anchor_pos.dtype)  # the envs that entered this step still down
        terms["recovery_height"] = rew.recovery_height(anchor_pos[:, 2], user_kp["body_pos_w"][:, self._anchor_kp, 2], in_window)
        terms["recovery_upright"] = rew.recovery_upright(anchor_quat, in_window)
        reward = rew.combine(terms, cfg.reward, self.step_dt)

        # --- terminations
        t = cfg.termination
        a, ra = robot_kp["body_pos_w"][:, self._anchor_kp], user_kp["body_pos_w"][:, self._anchor_kp]
        instability = (
            term.anchor_height_error(a, ra, t.anchor_height_threshold)
            | term.anchor_orientation_error(robot_kp["body_quat_w"][:, self._anchor_kp], user_kp["body_quat_w"][:, self._anchor_kp], t.orientation_threshold)
            | term.end_effector_height_error(robot_kp["body_pos_w"][:, self._ee_kp], user_kp["body_pos_w"][:, self._ee_kp], t.end_effector_height_threshold)
        )
        # fall recovery: instability is suppressed in the window; standing up ends recovery mode
        self.recovery_steps += self.recovering.long()
        recovered = self.recovering & ~instability
        recovery_failure = self.recovering & ~recovered & (self.recovery_steps >= self.recovery_window_steps)
        self.recovering = self.recovering & ~recovered
        if self.get_up is not None:
            self.get_up.stop(recovered)
        unstable = unstable | ~torch.isfinite(reward)
        terminated = (instability & ~self.recovering & ~recovered) | recovery_failure | unstable
        clip_end = self.frame >= self.motion_library.clip_length[self.clip] - 1
        truncated = ((self.episode_step >= self.max_episode_steps) | clip_end) & ~terminated
        reward = torch.where(unstable, torch.zeros_like(reward), reward)

        done = terminated | truncated
        self.sampler.observe_step(self.start_clip, self.start_frame, self.clip, self.frame, done, terminated)
        self.last_action = action
        info = {k: v for k, v in terms.items()}
        info["assist_force"] = self.assist_magnitude * self.assist_scale * self.recovering
        info["unstable"] = unstable
        info["recovery_success"] = recovered
        info["recovery_failure"] = recovery_failure
        info["fell"] = term.fell(state.qpos[:, :3], user_ref["root_pos"], t.fall_height_threshold)
        out = self._observe(state, ref, info, keypoints=(robot_kp, ref_kp), index=(ref_clip, ref_frame))
        out.set("reward", reward.unsqueeze(-1))
        out.set("terminated", terminated.unsqueeze(-1))
        out.set("truncated", truncated.unsqueeze(-1))
        out.set("done", done.unsqueeze(-1))
        if self.randomizer is not None:
            self.randomizer.after_step(self._rand)
        return out

    def _external_forces(self) -> Tensor | None:
        """Upward assist force on the torso of recovering envs (scaled by the curriculum)."""
        fr = self.config.fall_recovery
        if not fr.enabled or fr.probability <= 0 or fr.assist_force_max <= 0 or self.assist_scale <= 0:
            return None
        force = self.assist_magnitude * self.assist_scale * self.recovering
        # on CPU, skipping an all-zero wrench is cheaper than passing it; on a GPU the check would be
        # a host read every step, and a zero wrench costs nothing there
        if self.device.type == "cpu" and not bool((force > 0).any()):
            return None
        xfrc = torch.zeros(self.num_envs, self.model.nbody, 6, device=self.device)
        xfrc[:, self._assist_body, 2] = force
        return xfrc

    # ------------------------------------------------------------------ observations
    def _observe(self, state, ref: TensorDict, info: dict | None, keypoints=None, index=None) -> TensorDict:
        proprio, priv, ref_ori = self._obs_terms(state, ref, self.last_action, keypoints)
        clip, frame = index if index is not None else (self.clip, self.frame)
        n, dev = self.batch_size, self.device
        if info is None:
            info = {k: torch.zeros(n, device=dev) for k in INFO_FLOAT_KEYS} | {k: torch.zeros(n, dtype=torch.bool, device=dev) for k in INFO_BOOL_KEYS}
        info_td = TensorDict(
            {k: (v.unsqueeze(-1) if k in INFO_BOOL_KEYS else v.float()) for k, v in info.items()}, batch_size=n, device=dev
        )
        return TensorDict(
            {
                keys.PROPRIO: proprio,
                keys.COMMAND: ref["command"],
                keys.PRIVILEGED: priv,
                keys.REF_ROOT_ORIENTATION: ref_ori,
                keys.MOTION_CLIP: clip.clone(),
                keys.MOTION_FRAME: frame.clone(),
                keys.RECOVERY: self.recovering.unsqueeze(-1).clone(),
                "info": info_td,
            },
            batch_size=n, device=dev,
        )

    def _obs_terms(self, state, ref: TensorDict, last_action: Tensor, keypoints=None) -> tuple[Tensor, Tensor, Tensor]:
        """Clean proprioception, privileged observation and reference root orientation (NaN-safe)
        for the rows in ``state``."""
        robot_kp, ref_kp = keypoints if keypoints is not None else (self._robot_keypoints(state), self._ref_keypoints(ref))
        root_quat = state.qpos[:, 3:7]
        proprio = obs_terms.proprioception(root_quat, state.qvel[:, 3:6], state.qpos[:, 7:], state.qvel[:, 6:],
                                           self.default_joint_pos, last_action)
        priv = obs_terms.privileged(
            ref["root_pos"][:, 2], state.qpos[:, :3], root_quat, state.qvel[:, :3],
            robot_kp["body_pos_w"], robot_kp["body_quat_w"], self._anchor_kp,
            ref_kp["body_pos_w"][:, self._anchor_kp], ref_kp["body_quat_w"][:, self._anchor_kp],
        )
        ref_ori = obs_terms.ref_root_orientation(root_quat, ref["root_quat"])
        clean = lambda x: torch.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)  # noqa: E731
        return clean(proprio), clean(priv), clean(ref_ori)

    def _observe_reset(self, ids: Tensor) -> TensorDict:
        """Reset output: observations computed for the reset rows only. TorchRL keeps the other
        rows from the caller's tensordict, so they are left at zero here."""
        state = self.sim.state_rows(ids)
        if self.get_up is None:
            ref, clip, frame = self._reference(self.clip[ids], self.frame[ids]), self.clip, self.frame
        else:
            ref, clip, frame = self._tracked()
            ref = ref[ids]
        proprio, priv, ref_ori = self._obs_terms(state, ref, self.last_action[ids])
        n, dev = self.num_envs, self.device
        full = lambda x: torch.zeros((n,) + x.shape[1:], dtype=x.dtype, device=dev).index_copy_(0, ids, x)  # noqa: E731
        info = {k: torch.zeros(n, device=dev) for k in INFO_FLOAT_KEYS} | {k: torch.zeros(n, 1, dtype=torch.bool, device=dev) for k in INFO_BOOL_KEYS}
        return TensorDict(
            {
                keys.PROPRIO: full(proprio),
                keys.COMMAND: full(ref["command"]),
                keys.PRIVILEGED: full(priv),
                keys.REF_ROOT_ORIENTATION: full(ref_ori),
                keys.MOTION_CLIP: clip.clone(),
                keys.MOTION_FRAME: frame.clone(),
                keys.RECOVERY: self.recovering.unsqueeze(-1).clone(),
                "info": TensorDict(info, batch_size=[n], device=dev),
            },
            batch_size=[n], device=dev,
        )

    # ------------------------------------------------------------------ curriculum and utilities
    def set_assist_scale(self, scale: float) -> None:
        """Anneal factor of the fall-recovery assist force (1 at the start of training → ~0)."""
        self.assist_scale = float(scale)

    def hold_reference(self, mask: Tensor) -> None:
        """From the next step on, the reference of the envs in ``mask`` [N] stays at its frame, and
        the others' moves on (until the next call or reset): what a motion source gives that pauses
        while the robot is down (the topple test's ``hold_reference``)."""
        self.reference_held = mask.to(device=self.device, dtype=torch.bool).reshape(self.num_envs).clone()

    def set_recovery_scale(self, scale: float) -> None:
        """Factor on ``FallRecoveryConfig.probability`` for the coming resets (curriculum; 1 = the paper's)."""
        if not 0.0 <= scale <= 1.0:
            raise ValueError(f"recovery scale must be in [0, 1], got {scale}")
        self.recovery_scale = float(scale)

    def set_latency_scale(self, share: float) -> None:
        """Share of the coming resets whose action and physics-step delays are drawn from
        ``action_delay_steps`` and ``physics_delay_steps``; the rest get their lower ends (latency
        curriculum; 1 = all)."""
        self.latency_scale = check_latency_share(share)

    def config_dict(self) -> dict:
        return asdict(self.config)

    def close(self, *, raise_if_closed: bool = True) -> None:
        if hasattr(self, "sim"):
            self.sim.close()
        try:
            super().close(raise_if_closed=raise_if_closed)
        except TypeError:  # older torchrl signature
            super().close()
