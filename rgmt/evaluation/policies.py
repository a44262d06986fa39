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
    return LoadedPolicy(actor, cfg, int(ckpt.get("iteration", -1)), str(path))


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
        known = {K.PROPRIO_HISTORY, K.COMMAND_WINDOW, K.ACTOR_PROPRIO, K.COMMAND_WINDOW_MASK}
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
