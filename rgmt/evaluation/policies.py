"""The policies an evaluation can roll out, all as TensorDict callables ``td → td["action"]``.

* :class:`ZeroResidualPolicy`: a = 0, the PD controller tracks the reference joints on its own
  (the baseline every trained tracker must beat);
* :func:`load_checkpoint_policy`: the actor of a training checkpoint, rebuilt from the config the
  checkpoint carries (architecture, model sizes, transforms);
* :class:`OnnxPolicy`: an exported ONNX actor run by onnxruntime (what deployment runs), so the
  evaluation measures the file a robot would load, not only the torch weights.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torch import nn

from rgmt import keys as K
from rgmt.errors import CheckpointError, FlagValueError, IncompatiblePolicyError, brief, require_file
from rgmt.robot import g1


class ZeroResidualPolicy:
    """a = 0: the PD controller tracks the reference joints on its own."""

    def __call__(self, td: TensorDict) -> TensorDict:
        return td.set(K.ACTION, torch.zeros(td.batch_size + (g1.NUM_JOINTS,), device=td.device))


class RowInvariantPolicy:
    """``policy`` called on batches of at least ``rows`` rows (a multiple of it; the last row
    repeated as padding), so a row's action does not depend on how many rows share its batch.

    Why: CPU matrix kernels pick another code path for a handful of rows. The walking release's
    actions for one row alone and the same row in a batch of 64 differ by up to 2e-6 with 2
    threads (batches of 1-11 rows differ, 12 and more agree); a marginal segment then falls on one
    side or the other. From 16 rows up every batch size gave the same actions (measured with 1
    and 2 threads on this CPU).
    """

    def __init__(self, policy, rows: int = 16):
        self.policy, self.rows = policy, int(rows)

    def __call__(self, td: TensorDict) -> TensorDict:
        n = td.batch_size[0]
        m = max(self.rows, -(-n // self.rows) * self.rows)
        if m == n:
            return self.policy(td)
        pad = torch.arange(m, device=td.device).clamp_(max=n - 1)
        return self.policy(td[pad])[:n]


@dataclass
class LoadedPolicy:
    """A checkpoint's actor with the configuration it was trained with."""

    actor: nn.Module
    config: "object"  # rgmt.training.TrainConfig
    iteration: int
    path: str
    averaged: tuple[int, ...] = ()  # the iterations whose weights it averages (recipes/average_checkpoints.py)

    @property
    def label(self) -> str:
        """``run@iteration``, or ``run@mean(first-last)`` for an average: the name in tables."""
        run = Path(self.config.run.run_dir).name or self.config.run.name
        if self.averaged:
            return f"{run}@mean({self.averaged[0]}-{self.averaged[-1]})"
        return f"{run}@{self.iteration}"


def build_actor(cfg, env) -> nn.Module:
    """The actor ``cfg`` (a TrainConfig) describes, for the specs of ``env``."""
    from rgmt.modules import make_actor_critic

    actor, _ = make_actor_critic(
        env.observation_spec, env.action_spec,
        history_encoder=cfg.arch.history_encoder, command_encoder=cfg.arch.command_encoder, config=cfg.model,
    )
    return actor


def check_policy_fits(policy: str | Path, library, control_dt: float, num_joints: int = g1.NUM_JOINTS) -> None:
    """Raise :class:`~rgmt.errors.IncompatiblePolicyError` unless a policy that acts every
    ``control_dt`` seconds on ``num_joints`` joints can track ``library``'s clips: one reference
    frame per control step (the library's fps is 1 / control_dt) and one reference angle per
    joint. Checked before any env is built, so the message names the policy and the motions
    rather than an env's shapes."""
    where = f"{policy} on {library.source or f'{library.num_clips} clips'}"
    rate = 1.0 / control_dt
    if abs(control_dt * library.fps - 1.0) > 1e-6:
        raise IncompatiblePolicyError(
            f"the policy acts at {rate:g} Hz but the motions are at {library.fps:g} fps", where,
            f"give the motion files, or a library built at {rate:g} fps (python -m rgmt.motion convert FILES --fps {rate:g} -o LIB.pt)")
    joints = int(library.frames["joint_pos"].shape[-1])
    if joints != num_joints:
        raise IncompatiblePolicyError(
            f"the policy drives {num_joints} joints but the motions have {joints}", where,
            f"give motions of the {g1.NUM_JOINTS}-DoF G1 (rgmt's readers pad 23-DoF files to 29 themselves)")


def legacy_interface(path: str | Path, ckpt: dict, device="cpu") -> dict:
    """The policy interface of a checkpoint from before it was recorded: the actor its config
    describes, built for the specs of a one-env env on the bundled clips (the old way to learn
    the observation shapes)."""
    from rgmt.motion.library import MotionLibrary
    from rgmt.policy import policy_interface
    from rgmt.training.config import TrainConfig
    from rgmt.training.environment import make_env

    try:
        cfg = TrainConfig.from_dict(ckpt["config"])
    except (TypeError, KeyError, AttributeError) as err:  # a config of another rgmt version or program
        raise CheckpointError(path, f"its config is not one this rgmt reads ({brief(err)})") from err
    env = make_env(MotionLibrary.bundled(device=device), 1, cfg.env, cfg.transforms, device=str(device))
    try:
        base = env.base_env
        return policy_interface(build_actor(cfg, env), env.observation_spec, base.step_dt, base.action_scale.tolist(),
                                base.default_joint_pos.tolist())
    finally:
        env.close()


def load_checkpoint_policy(path: str | Path, device: str | torch.device = "cpu", library=None) -> LoadedPolicy:
    """The actor of a checkpoint (``runs/.../checkpoints/last.pt``, a release's ``policy.pt``) in
    eval mode, as :func:`rgmt.load_policy` loads it, with the config it was trained with.

    ``library``, where given, is checked to be tracked at the policy's control rate and joint count
    (:func:`check_policy_fits`). A file that is not an rgmt checkpoint, or whose weights do not fit
    the network its config describes, raises :class:`~rgmt.errors.CheckpointError`.
    """
    from rgmt.checkpoint_io import load_checkpoint
    from rgmt.policy import policy_from_checkpoint
    from rgmt.training.config import TrainConfig

    ckpt = load_checkpoint(path, map_location=device, require=("config", "actor"))
    try:
        cfg = TrainConfig.from_dict(ckpt["config"])
    except (TypeError, KeyError, AttributeError) as err:  # a config of another rgmt version or program
        raise CheckpointError(path, f"its config is not one this rgmt reads ({brief(err)})") from err
    if library is not None:  # before anything is built: the message names the policy and the motions
        face = ckpt.get("interface") or {}
        check_policy_fits(path, library, float(face.get("control_dt", g1.PHYSICS_DT * cfg.env.decimation)),
                          int(face.get("action", {}).get("dim", g1.NUM_JOINTS)))
    actor = policy_from_checkpoint(path, ckpt, device)
    averaged = ckpt.get("averaged") or (ckpt.get("release") or {}).get("averaged") or {}
    return LoadedPolicy(actor, cfg, int(ckpt.get("iteration", -1)), str(path), tuple(averaged.get("iterations", ())))


class OnnxPolicy:
    """Run an exported actor (``recipes/export_onnx.py``) with onnxruntime on CPU.

    The session's input names are tensordict keys (``proprio_history``, ``command_window``,
    ``actor_proprio`` and optionally ``command_window_mask``); each step they are read from the
    tensordict, converted to numpy and the action is written back on the tensordict's device.
    """

    def __init__(self, path: str | Path, num_threads: int = 1):
        try:
            import onnxruntime as ort
        except ImportError as err:  # pragma: no cover - depends on the install
            raise ImportError("OnnxPolicy needs onnxruntime: pip install 'rgmt[deploy]'") from err
        path = require_file(path, "ONNX policy")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(num_threads)
        opts.inter_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as err:  # onnxruntime's own error types: not a model, truncated, ...
            raise CheckpointError(path, f"not an ONNX model onnxruntime can load ({brief(err)})",
                                  "give a policy.onnx written by recipes/export_onnx.py") from err
        self.input_names = [i.name for i in self.session.get_inputs()]
        from rgmt.modules.actor_critic import TrackingActorNet

        known = set(TrackingActorNet.INPUT_KEYS.values())  # what an exported actor may read
        unknown = [n for n in self.input_names if n not in known]
        if unknown:
            raise CheckpointError(path, f"unexpected ONNX inputs {unknown}; expected a subset of {sorted(known)}",
                                  "give a policy.onnx written by recipes/export_onnx.py")
        self.path = str(path)

    def __call__(self, td: TensorDict) -> TensorDict:
        feeds = {}
        for name in self.input_names:
            x = td.get(name).detach().cpu().numpy()
            feeds[name] = x if x.dtype == np.bool_ else x.astype(np.float32, copy=False)
        (action,) = self.session.run([K.ACTION], feeds)
        return td.set(K.ACTION, torch.from_numpy(action).to(td.device))


@dataclass
class PolicyUnderTest:
    """A named policy with the env and transforms configuration it must be evaluated with."""

    name: str
    policy: object  # TensorDict callable
    env_config: object  # G1TrackingEnvConfig
    transforms_config: object  # TransformsConfig


def _configs_for_onnx(path: str | Path, base, library=None):
    """Env/transforms configs matching an exported policy's metadata (the rest: ``base``'s);
    with ``library``, first checks that the policy fits its motions (:func:`check_policy_fits`)."""
    import copy

    from rgmt.deploy.metadata import read_metadata

    meta = read_metadata(path)
    if library is not None:
        check_policy_fits(path, library, meta.control_dt, len(meta.joint_names))
    cfg = copy.deepcopy(base)
    cfg.transforms.history_length = meta.history_length
    cfg.transforms.history_padding = meta.history_padding
    cfg.transforms.window_half_length = meta.window_half_length
    cfg.transforms.lookahead = meta.lookahead
    cfg.transforms.ref_root_orientation = meta.uses_ref_root_orientation
    cfg.env.action_clip = meta.action_clip
    scale = np.asarray(meta.action_scale)
    if np.allclose(scale, g1.ACTION_SCALE, rtol=1e-5):
        cfg.env.action_scale = "beyondmimic"
    elif np.allclose(scale, scale[0]):
        cfg.env.action_scale = float(scale[0])
    else:
        raise IncompatiblePolicyError("per-joint action scale that is neither BeyondMimic's nor uniform", path,
                                      "the env cannot reproduce it; run the policy with rgmt.deploy.mujoco_runner")
    if abs(meta.control_dt - g1.CONTROL_DT) > 1e-9:
        raise IncompatiblePolicyError(f"the policy acts every {meta.control_dt:g} s, the env every {g1.CONTROL_DT:g} s", path,
                                      "run the policy with rgmt.deploy.mujoco_runner, which takes its timing from the metadata")
    return cfg


def resolve_policies(checkpoints=(), onnx=(), zero_policy: bool = False, device="cpu", library=None) -> list[PolicyUnderTest]:
    """The policies named on an evaluation command line, each with its own configuration.

    A checkpoint brings its training config; an ONNX file its metadata (over rgmt's defaults);
    the zero-residual policy uses the first checkpoint's config if there is one, else defaults.
    """
    from rgmt.training.config import TrainConfig

    out, names = [], set()

    def unique(name: str) -> str:
        base, k = name, 2
        while name in names:
            name, k = f"{base}#{k}", k + 1
        names.add(name)
        return name

    for path in checkpoints:  # every typo before the first (slow) load
        require_file(path, "checkpoint")
    for path in onnx:
        require_file(path, "ONNX policy")
    first_cfg = None
    for path in checkpoints:
        lp = load_checkpoint_policy(path, device=device, library=library)
        first_cfg = first_cfg or lp.config
        out.append(PolicyUnderTest(unique(lp.label), lp.actor, lp.config.env, lp.config.transforms))
    for path in onnx:
        cfg = _configs_for_onnx(path, TrainConfig(), library)
        out.append(PolicyUnderTest(unique(f"onnx:{Path(path).parent.name or Path(path).stem}"), OnnxPolicy(path), cfg.env, cfg.transforms))
    if zero_policy:
        cfg = first_cfg or TrainConfig()
        out.append(PolicyUnderTest(unique("zero-residual"), ZeroResidualPolicy(), cfg.env, cfg.transforms))
    if not out:
        raise FlagValueError("no policy to evaluate", "on the command line", "give --checkpoint, --onnx or --zero-policy")
    return out
