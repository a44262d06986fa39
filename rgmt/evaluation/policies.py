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
from rgmt.robot import g1


class ZeroResidualPolicy:
    """a = 0: the PD controller tracks the reference joints on its own."""

    def __call__(self, td: TensorDict) -> TensorDict:
        return td.set(K.ACTION, torch.zeros(td.batch_size + (g1.NUM_JOINTS,), device=td.device))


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


def load_checkpoint_policy(path: str | Path, device: str | torch.device = "cpu", library=None) -> LoadedPolicy:
    """Rebuild the actor of a training checkpoint (``runs/.../checkpoints/last.pt``) in eval mode.

    The actor's specs depend on the observation layout only, not on the clips, so any
    ``library`` (default: the bundled clips) serves to build it.
    """
    from rgmt.motion.library import MotionLibrary
    from rgmt.training.checkpoint import load_checkpoint
    from rgmt.training.config import TrainConfig
    from rgmt.training.environment import make_env

    ckpt = load_checkpoint(path, map_location=device)
    for key in ("config", "actor"):
        if key not in ckpt:
            raise ValueError(f"{path}: not an rgmt training checkpoint (no {key!r} entry)")
    cfg = TrainConfig.from_dict(ckpt["config"])
    library = MotionLibrary.bundled(device=device) if library is None else library
    env = make_env(library, 1, cfg.env, cfg.transforms, device=str(device))
    try:
        actor = build_actor(cfg, env).to(device)
    finally:
        env.close()
    actor.load_state_dict(ckpt["actor"])
    actor.eval()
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
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"ONNX file not found: {path}")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(num_threads)
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        self.input_names = [i.name for i in self.session.get_inputs()]
        from rgmt.modules.actor_critic import TrackingActorNet

        known = set(TrackingActorNet.INPUT_KEYS.values())  # what an exported actor may read
        unknown = [n for n in self.input_names if n not in known]
        if unknown:
            raise ValueError(f"{path}: unexpected ONNX inputs {unknown}; expected a subset of {sorted(known)}")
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


def _configs_for_onnx(path: str | Path, base):
    """Env/transforms configs matching an exported policy's metadata (the rest: ``base``'s)."""
    import copy

    from rgmt.deploy.metadata import read_metadata

    meta = read_metadata(path)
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
        raise ValueError(f"{path}: per-joint action scale that is neither BeyondMimic's nor uniform; the env cannot reproduce it")
    if abs(meta.control_dt - g1.CONTROL_DT) > 1e-9:
        raise ValueError(f"{path}: control dt {meta.control_dt} differs from the env's {g1.CONTROL_DT}")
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

    first_cfg = None
    for path in checkpoints:
        lp = load_checkpoint_policy(path, device=device, library=library)
        first_cfg = first_cfg or lp.config
        out.append(PolicyUnderTest(unique(lp.label), lp.actor, lp.config.env, lp.config.transforms))
    for path in onnx:
        cfg = _configs_for_onnx(path, TrainConfig())
        out.append(PolicyUnderTest(unique(f"onnx:{Path(path).parent.name or Path(path).stem}"), OnnxPolicy(path), cfg.env, cfg.transforms))
    if zero_policy:
        cfg = first_cfg or TrainConfig()
        out.append(PolicyUnderTest(unique("zero-residual"), ZeroResidualPolicy(), cfg.env, cfg.transforms))
    if not out:
        raise ValueError("no policy to evaluate: give --checkpoint, --onnx or --zero-policy")
    return out
