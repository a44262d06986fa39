"""A trained policy in someone else's code: ``rgmt.load_policy(path)``.

Every checkpoint rgmt writes (a run's, an average's, a release's ``policy.pt``) carries its
actor's interface (:func:`policy_interface`): the keys and shapes the actor reads, the action it
writes, the control period and the joint order. With the checkpoint's model, architecture and
transforms config, that is all it takes to rebuild the actor, so loading one builds no motion
library and no env and imports nothing from ``rgmt.envs``::

    import rgmt
    policy = rgmt.load_policy("pretrained/g1_walk_lafan1/policy.pt")
    td = policy(policy.observation_spec.zero())          # td["action"]: 29 residual joint targets

The inputs are what rgmt's transforms make of the env's observations
(:func:`rgmt.training.environment.policy_env` builds that env from the policy's own config);
``docs/guides/own-code.md`` shows both that and building them from another simulator's state.
A checkpoint written before the interface existed still loads: its interface is worked out from
an env the old way, and a warning says so once.
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import torch
from torch import nn
from torchrl.data import Bounded, Composite, Unbounded

from rgmt import keys as K
from rgmt.checkpoint_io import load_checkpoint
from rgmt.errors import CheckpointError, brief
from rgmt.robot import g1

__all__ = ["INTERFACE_VERSION", "load_policy", "load_policy_and_checkpoint", "policy_from_checkpoint", "policy_interface",
           "interface_spec", "build_policy"]

INTERFACE_VERSION = 1
_warned_legacy = False


def policy_interface(actor: nn.Module, observation_spec: Composite, control_dt: float, action_scale=None,
                     default_joint_pos=None) -> dict:
    """What a checkpoint records of ``actor`` so that it loads without an env: the observation
    keys it reads with their shapes per env (without the batch dims of ``observation_spec``) and
    dtypes, its action's key, size and bounds, the control period (s), the joint order and what
    turns an action into joint targets (``q_target = q_ref + action_scale * action``; the
    proprioception's joint positions are relative to ``default_joint_pos``)."""
    from rgmt.modules.actor_critic import actor_backbone

    backbone = actor_backbone(actor)
    in_keys = [k if isinstance(k, str) else tuple(k) for k in backbone.in_keys]
    nb = len(observation_spec.shape)
    obs = {}
    for key in in_keys:
        leaf = observation_spec[key]
        obs[key] = {"shape": [int(d) for d in leaf.shape[nb:]], "dtype": str(leaf.dtype).removeprefix("torch.")}
    action = actor.spec[K.ACTION] if K.ACTION in actor.spec.keys() else actor.spec
    low = getattr(action.space, "low", None) if hasattr(action, "space") else None
    high = getattr(action.space, "high", None) if hasattr(action, "space") else None
    return {
        "version": INTERFACE_VERSION,
        "in_keys": in_keys,
        "observation_spec": obs,
        "action": {"key": K.ACTION, "dim": int(action.shape[-1]),
                   "low": None if low is None else float(low.min()), "high": None if high is None else float(high.max())},
        "control_dt": float(control_dt),
        "joint_names": list(g1.JOINT_NAMES),
        "action_scale": [float(v) for v in (g1.ACTION_SCALE if action_scale is None else action_scale)],
        "default_joint_pos": [float(v) for v in (g1.DEFAULT_JOINT_POS if default_joint_pos is None else default_joint_pos)],
    }


def interface_spec(interface: dict, device: str | torch.device = "cpu") -> tuple[Composite, object]:
    """``(observation_spec, action_spec)`` of one env (no batch dims) from a recorded interface."""
    leaves = {key: Unbounded(shape=tuple(v["shape"]), dtype=getattr(torch, v["dtype"]), device=device)
              for key, v in interface["observation_spec"].items()}
    act = interface["action"]
    if act.get("low") is not None and act.get("high") is not None:
        action = Bounded(act["low"], act["high"], shape=(act["dim"],), device=device)
    else:
        action = Unbounded(shape=(act["dim"],), device=device)
    return Composite(leaves, shape=(), device=device), action


def _model_config(section: dict):
    from rgmt.modules.actor_critic import ModelConfig

    known = {f.name for f in dataclasses.fields(ModelConfig)}
    unknown = sorted(set(section) - known)
    if unknown:
        raise KeyError(f"model config fields this rgmt does not have: {', '.join(unknown)}")
    return ModelConfig().replace(**section)


def build_policy(interface: dict, config: dict, device: str | torch.device = "cpu") -> nn.Module:
    """The (untrained) actor a checkpoint's interface and config describe."""
    from rgmt.modules.actor_critic import make_actor

    obs_spec, action_spec = interface_spec(interface, device)
    arch = config["arch"]
    actor = make_actor(obs_spec, action_spec, arch["history_encoder"], arch["command_encoder"], _model_config(config["model"]))
    return actor.to(device)


def _legacy_interface(path: Path, ckpt: dict, device) -> dict:
    """A checkpoint from before the interface: worked out from an env built the old way."""
    global _warned_legacy
    if not _warned_legacy:
        warnings.warn(f"{path} records no policy interface (written before rgmt recorded one): building an env to learn "
                      "its observation shapes; re-save it with recipes/release.py or a new run to load it without one",
                      UserWarning, stacklevel=3)
        _warned_legacy = True
    from rgmt.evaluation.policies import legacy_interface

    return legacy_interface(path, ckpt, device)


def weights_mismatch(module: nn.Module, state) -> str:
    """What differs between a network and the weights offered for it, in a few words."""
    if not isinstance(state, dict):
        return f"the weights are a {type(state).__name__}, not a state dict"
    mine = module.state_dict()
    missing, unexpected = sorted(set(mine) - set(state)), sorted(set(state) - set(mine))
    if missing or unexpected:
        example = (missing or unexpected)[0]
        return f"{len(missing)} weights missing, {len(unexpected)} unexpected, e.g. {example!r}"
    for k, v in mine.items():
        theirs = state[k]
        if getattr(theirs, "shape", None) != v.shape:
            return f"{k!r} is {tuple(getattr(theirs, 'shape', ()))} in the file, {tuple(v.shape)} in the network"
    return "the weights do not load"


def load_policy(path: str | Path, device: str | torch.device = "cpu") -> nn.Module:
    """The actor of a checkpoint or release (``policy.pt``) as a TensorDict module in eval mode.

    It reads ``policy.in_keys`` and writes ``policy.out_keys`` (``"action"`` among them: the
    deterministic action, the mean, outside a collector's exploration context);
    ``policy.observation_spec`` is a ``Composite`` of exactly its inputs for one env, so
    ``policy(policy.observation_spec.zero())`` runs, and a batch of envs is the same keys with
    leading dims. ``policy.interface`` holds what the checkpoint records (control period, joint
    order, action bounds) and ``policy.config`` the training config as a dict (its
    ``"transforms"`` section is what makes the inputs). A file that is not an rgmt checkpoint, or
    whose weights do not fit the network it describes, raises :class:`~rgmt.errors.CheckpointError`.
    """
    return load_policy_and_checkpoint(path, device)[0]


def load_policy_and_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> tuple[nn.Module, dict]:
    """:func:`load_policy` and the checkpoint dict it read (its iteration, provenance...)."""
    path = Path(path)
    ckpt = load_checkpoint(path, map_location=device, require=("config", "actor"))
    return policy_from_checkpoint(path, ckpt, device), ckpt


def policy_from_checkpoint(path: str | Path, ckpt: dict, device: str | torch.device = "cpu") -> nn.Module:
    """:func:`load_policy` on a checkpoint dict already read from ``path`` (named in errors)."""
    path = Path(path)
    interface = ckpt.get("interface") or _legacy_interface(path, ckpt, device)
    if int(interface.get("version", 0)) > INTERFACE_VERSION:
        raise CheckpointError(path, f"its policy interface is version {interface['version']}; this rgmt reads up to "
                              f"{INTERFACE_VERSION}", "upgrade rgmt")
    try:
        actor = build_policy(interface, ckpt["config"], device)
    except (KeyError, TypeError, ValueError) as err:  # a config of another rgmt version or program
        raise CheckpointError(path, f"its config does not describe a network this rgmt builds ({brief(err)})") from err
    try:
        actor.load_state_dict(ckpt["actor"])
    except (RuntimeError, KeyError, TypeError, AttributeError) as err:  # missing/unexpected keys, shapes
        raise CheckpointError(path, f"its actor weights do not fit the network its config describes "
                              f"({weights_mismatch(actor, ckpt['actor'])})") from err
    actor.eval()
    actor.observation_spec = interface_spec(interface, device)[0]
    actor.interface = interface
    actor.config = ckpt["config"]
    actor.source = str(path)
    return actor
