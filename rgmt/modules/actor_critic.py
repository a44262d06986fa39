"""Actor and critic builders: every encoder variant behind one ``make_actor_critic`` call.

Actor (paper Sec. "Policy Learning Framework"): h_t = HistoryEncoder(o_{t-K..t}); u_t =
CommandEncoder(g_{t-L..t+L}, h_t); the command embedding is "fused with the current observation":
here concatenated, ``[o_t, u_t]`` (plus ``h_t`` where the command encoder does not consume it, see
``ModelConfig.fuse_history_embedding``), and mapped by an MLP head to the mean of a Gaussian with a
state-independent log std (``AddStateIndependentNormalScale``). The critic is asymmetric: an MLP over
the clean s_t = [o_t, g_t, o_priv] (paper eq. for s_t), never the noisy actor inputs.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from tensordict.nn import (
    AddStateIndependentNormalScale,
    InteractionType,
    TensorDictModule,
    TensorDictSequential,
)
from torch import nn
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator

from .. import keys as K
from .command import CrossAttentionCommandEncoder, SelfAttentionCommandEncoder
from .history import CausalHistoryEncoder, CNNHistoryEncoder
from .mlp import MLP, MLPCommandEncoder, MLPEncoder
from .normalization import RunningNorm

__all__ = [
    "ModelConfig",
    "HISTORY_ENCODERS",
    "COMMAND_ENCODERS",
    "TrackingActorNet",
    "CriticNet",
    "make_history_encoder",
    "make_command_encoder",
    "make_actor_critic",
    "actor_net",
    "parameter_counts",
]

HISTORY_ENCODERS = ("causal_transformer", "cnn", "mlp")
COMMAND_ENCODERS = ("cross_attention", "self_attention", "mlp")


@dataclass
class ModelConfig:
    """Every size of the actor and critic. Override by name: ``make_actor_critic(..., n_embd=64)``
    or ``cfg.replace(actor_hidden=(256, 128))`` (lists are accepted for tuple fields)."""

    # Shared by the encoders. n_embd = 128 is the paper's; activation and widths are not given there.
    n_embd: int = 128
    encoder_activation: str = "gelu"
    # History encoder ("causal_transformer"): one block, as in the paper.
    history_heads: int = 4
    history_layers: int = 1
    history_token_hidden: int = 128  # hidden width of the 2-layer per-frame MLP
    history_mlp_hidden: int = 512  # transformer MLP width (4 x n_embd)
    # History encoder ("cnn" ablation).
    cnn_channels: tuple[int, ...] = (64, 128)
    cnn_kernel_size: int = 3
    # Command encoder ("cross_attention" / "self_attention").
    command_heads: int = 4
    command_layers: int = 1  # self-attention blocks (the cross-attention encoder has one, per the paper)
    command_token_hidden: int = 128  # hidden width of MLP_cmd
    command_dyn_hidden: int = 128  # hidden width of MLP_dyn
    command_mlp_hidden: int = 512
    self_attention_pool: str = "mean"
    # "mlp" encoders (plain-MLP baseline): which frames they flatten ("all", "last", "center" or an int).
    mlp_encoder_hidden: tuple[int, ...] = (256,)
    mlp_history_frames: str | int = "all"
    mlp_command_frames: str | int = "all"  # "center" = the current reference frame only (BeyondMimic)
    # Fusion and heads. None = auto: concatenate h_t only if the command encoder does not read it.
    fuse_history_embedding: bool | None = None
    actor_hidden: tuple[int, ...] = (512, 256, 128)  # BeyondMimic's actor/critic MLP sizes
    critic_hidden: tuple[int, ...] = (512, 256, 128)
    head_activation: str = "elu"  # BeyondMimic (rsl_rl) uses ELU
    init_log_std: float = 0.0  # std = 1, BeyondMimic's init_noise_std
    actor_output_gain: float = 0.01  # scales the last actor layer: initial residual actions ~ 0
    # Observation normalisation inside the modules (see rgmt.modules.normalization).
    normalize_obs: bool = True
    norm_eps: float = 1e-4
    norm_clip: float | None = 10.0
    # Write h_t, u_t and the attention weights into the tensordict (introspection, small).
    write_embeddings: bool = True

    def replace(self, **overrides) -> ModelConfig:
        names = {f.name for f in dataclasses.fields(self)}
        unknown = set(overrides) - names
        if unknown:
            raise TypeError(f"unknown ModelConfig fields: {sorted(unknown)}")
        fixed = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
        return dataclasses.replace(self, **fixed)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def make_history_encoder(name: str, obs_dim: int, num_frames: int, cfg: ModelConfig) -> nn.Module:
    """The history encoder named ``name`` (:data:`HISTORY_ENCODERS`), sized by ``cfg``."""
    if name == "causal_transformer":
        return CausalHistoryEncoder(
            obs_dim, num_frames, cfg.n_embd, cfg.history_heads, cfg.history_layers,
            cfg.history_token_hidden, cfg.history_mlp_hidden, cfg.encoder_activation,
        )
    if name == "cnn":
        return CNNHistoryEncoder(
            obs_dim, num_frames, cfg.n_embd, cfg.cnn_channels, cfg.cnn_kernel_size, cfg.encoder_activation
        )
    if name == "mlp":
        return MLPEncoder(
            obs_dim, num_frames, cfg.n_embd, cfg.mlp_encoder_hidden, cfg.mlp_history_frames, cfg.head_activation
        )
    raise ValueError(f"unknown history encoder {name!r}; choose from {HISTORY_ENCODERS}")


def make_command_encoder(
    name: str, cmd_dim: int, num_frames: int, history_dim: int, cfg: ModelConfig
) -> nn.Module:
    """The command encoder named ``name`` (:data:`COMMAND_ENCODERS`), sized by ``cfg``."""
    if name == "cross_attention":
        return CrossAttentionCommandEncoder(
            cmd_dim, num_frames, cfg.n_embd, cfg.command_heads, history_dim, cfg.command_token_hidden,
            cfg.command_dyn_hidden, cfg.command_mlp_hidden, cfg.encoder_activation,
        )
    if name == "self_attention":
        return SelfAttentionCommandEncoder(
            cmd_dim, num_frames, cfg.n_embd, cfg.command_heads, cfg.command_layers, cfg.command_token_hidden,
            cfg.command_mlp_hidden, cfg.self_attention_pool, cfg.encoder_activation,
        )
    if name == "mlp":
        return MLPCommandEncoder(
            cmd_dim, num_frames, cfg.n_embd, cfg.mlp_encoder_hidden, cfg.mlp_command_frames, cfg.head_activation
        )
    raise ValueError(f"unknown command encoder {name!r}; choose from {COMMAND_ENCODERS}")


def _norm(enabled: bool, dim: int, cfg: ModelConfig, update_keys, mask_key=None) -> nn.Module:
    if not enabled:
        return nn.Identity()
    return RunningNorm(dim, cfg.norm_eps, cfg.norm_clip, update_keys=update_keys, mask_key=mask_key)


class TrackingActorNet(nn.Module):
    """The actor's deterministic part: ``(history, window, obs[, mask][, orientation]) → (loc[, h, u[, weights]])``.

    One ``RunningNorm`` normalises both the proprio history and the current observation (they are
    the same quantity), another the command window. Head input: ``cat[o_t, u_t]``, or
    ``cat[o_t, u_t, h_t]`` when ``fuse_history`` (auto: when the command encoder ignores h_t, so
    every variant's head sees the history; cross-attention's u_t already carries h_t through its
    residual stream, which starts at q_t = MLP_dyn(h_t)). With ``orientation_dim`` > 0 the head also
    reads the (normalised) reference root orientation in the robot root frame, beside the current
    observation: a now-only input, outside the history.
    """

    # the tensordict key each input of ``embed``/``forward`` is read from
    INPUT_KEYS = {"history": K.PROPRIO_HISTORY, "window": K.COMMAND_WINDOW, "obs": K.ACTOR_PROPRIO,
                  "mask": K.COMMAND_WINDOW_MASK, "orientation": K.ACTOR_REF_ROOT_ORIENTATION}
    REQUIRED_INPUTS = ("history", "window", "obs")  # the others are read only when the spec / export has them

    def __init__(
        self,
        history_encoder: nn.Module,
        command_encoder: nn.Module,
        obs_dim: int,
        cmd_dim: int,
        action_dim: int,
        cfg: ModelConfig,
        orientation_dim: int = 0,
    ):
        super().__init__()
        self.history_encoder = history_encoder
        self.command_encoder = command_encoder
        fuse = cfg.fuse_history_embedding
        self.fuse_history = (not command_encoder.uses_history) if fuse is None else bool(fuse)
        self.has_attention = bool(command_encoder.has_attention)
        self.write_embeddings = cfg.write_embeddings
        self.proprio_norm = _norm(cfg.normalize_obs, obs_dim, cfg, (K.ACTOR_PROPRIO,))
        self.command_norm = _norm(cfg.normalize_obs, cmd_dim, cfg, (K.COMMAND_WINDOW,), K.COMMAND_WINDOW_MASK)
        self.orientation_dim = int(orientation_dim)
        if self.orientation_dim:
            self.orientation_norm = _norm(cfg.normalize_obs, self.orientation_dim, cfg, (K.ACTOR_REF_ROOT_ORIENTATION,))
        h_dim, u_dim = history_encoder.out_dim, command_encoder.out_dim
        in_dim = obs_dim + u_dim + (h_dim if self.fuse_history else 0) + self.orientation_dim
        self.head = MLP(in_dim, cfg.actor_hidden, action_dim, cfg.head_activation)
        with torch.no_grad():
            last = self.head[-1]
            last.weight.mul_(cfg.actor_output_gain)
            last.bias.zero_()
        self.obs_dim, self.cmd_dim, self.action_dim = obs_dim, cmd_dim, action_dim
        self.history_len = getattr(history_encoder, "num_frames", None)
        self.window_len = getattr(command_encoder, "num_frames", None)

    def out_keys(self) -> list[str]:
        extra = [K.HISTORY_EMBEDDING, K.COMMAND_EMBEDDING] if self.write_embeddings else []
        if self.write_embeddings and self.has_attention:
            extra.append(K.ATTENTION_WEIGHTS)
        return ["loc", *extra]

    def embed(self, history, window, obs, mask=None, orientation=None):
        """``(loc, h, u, weights-or-None)`` for any caller that wants everything."""
        if (orientation is not None) != bool(self.orientation_dim):
            raise ValueError(f"this actor {'reads' if self.orientation_dim else 'does not read'} the reference root "
                             f"orientation ({K.ACTOR_REF_ROOT_ORIENTATION!r}), but it was {'not ' if orientation is None else ''}given")
        history = self.proprio_norm(history)
        obs = self.proprio_norm(obs)
        window = self.command_norm(window)
        h = self.history_encoder(history)
        weights = None
        if self.has_attention:
            u, weights = self.command_encoder(window, h, mask, return_weights=True)
        else:
            u = self.command_encoder(window, h, mask)
        feats = [obs, u, h] if self.fuse_history else [obs, u]
        if orientation is not None:
            feats.append(self.orientation_norm(orientation))
        loc = self.head(torch.cat(feats, dim=-1))
        return loc, h, u, weights

    def forward(self, history, window, obs, mask=None, orientation=None):
        loc, h, u, weights = self.embed(history, window, obs, mask, orientation)
        if not self.write_embeddings:
            return loc
        if self.has_attention:
            return loc, h, u, weights
        return loc, h, u


class CriticNet(nn.Module):
    """V(s_t), s_t = [o_t, g_t, o_priv] (clean, privileged), each part with its own normaliser."""

    def __init__(self, dims: Sequence[tuple[str, int]], cfg: ModelConfig):
        super().__init__()
        self.in_keys = [k for k, _ in dims]
        self.norms = nn.ModuleList(_norm(cfg.normalize_obs, d, cfg, (k,)) for k, d in dims)
        self.mlp = MLP(sum(d for _, d in dims), cfg.critic_hidden, 1, cfg.head_activation)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.mlp(torch.cat([norm(x) for norm, x in zip(self.norms, inputs)], dim=-1))


def _trailing(spec, key, n: int) -> tuple[int, ...]:
    return tuple(spec[key].shape[-n:])


def make_actor(
    obs_spec,
    action_spec,
    history_encoder: str = "causal_transformer",
    command_encoder: str = "cross_attention",
    config: ModelConfig | None = None,
) -> ProbabilisticActor:
    """The actor for the observation keys of ``rgmt.keys`` that ``obs_spec`` holds:
    ``proprio_history [.., K+1, 93]``, ``command_window [.., 2L+1, 38]``, ``actor_proprio`` and, where
    the spec has them, ``command_window_mask`` and ``actor_ref_root_orientation`` (then it reads them).
    It writes ``loc``, ``scale``, ``action`` and ``action_log_prob``; its default interaction type is
    deterministic (the mean), and collectors switch it to random."""
    cfg = config or ModelConfig()
    history_len, obs_dim = _trailing(obs_spec, K.PROPRIO_HISTORY, 2)
    window_len, cmd_dim = _trailing(obs_spec, K.COMMAND_WINDOW, 2)
    action_dim = int(action_spec.shape[-1])
    spec_keys = set(obs_spec.keys(include_nested=True))

    hist = make_history_encoder(history_encoder, obs_dim, history_len, cfg)
    cmd = make_command_encoder(command_encoder, cmd_dim, window_len, hist.out_dim, cfg)
    orientation_dim = int(obs_spec[K.ACTOR_REF_ROOT_ORIENTATION].shape[-1]) if K.ACTOR_REF_ROOT_ORIENTATION in spec_keys else 0
    net = TrackingActorNet(hist, cmd, obs_dim, cmd_dim, action_dim, cfg, orientation_dim=orientation_dim)
    inputs = {name: key for name, key in net.INPUT_KEYS.items() if key in spec_keys or name in net.REQUIRED_INPUTS}
    backbone = TensorDictModule(net, in_keys=inputs, out_keys=net.out_keys())
    scale = TensorDictModule(
        AddStateIndependentNormalScale(action_dim, scale_mapping="exp", init_value=cfg.init_log_std),
        in_keys=["loc"],
        out_keys=["loc", "scale"],
    )
    actor = ProbabilisticActor(
        TensorDictSequential(backbone, scale),
        in_keys=["loc", "scale"],
        out_keys=[K.ACTION],
        spec=action_spec,
        distribution_class=IndependentNormal,
        distribution_kwargs={"tanh_loc": False},
        return_log_prob=True,
        default_interaction_type=InteractionType.DETERMINISTIC,
    )
    actor.rgmt_variant = (history_encoder, command_encoder)
    actor.rgmt_config = cfg
    return actor


def make_critic(obs_spec, config: ModelConfig | None = None) -> ValueOperator:
    """V(s_t) from ``proprio`` and ``command`` (clean) and, where ``obs_spec`` has it, ``privileged``;
    writes ``state_value``."""
    cfg = config or ModelConfig()
    critic_dims = [(K.PROPRIO, int(obs_spec[K.PROPRIO].shape[-1])), (K.COMMAND, int(obs_spec[K.COMMAND].shape[-1]))]
    if K.PRIVILEGED in set(obs_spec.keys(include_nested=True)):
        critic_dims.append((K.PRIVILEGED, int(obs_spec[K.PRIVILEGED].shape[-1])))
    critic_net = CriticNet(critic_dims, cfg)
    return ValueOperator(critic_net, in_keys=critic_net.in_keys, out_keys=[K.STATE_VALUE])


def make_actor_critic(
    obs_spec,
    action_spec,
    history_encoder: str = "causal_transformer",
    command_encoder: str = "cross_attention",
    config: ModelConfig | None = None,
    **sizes,
) -> tuple[ProbabilisticActor, ValueOperator]:
    """``(make_actor(...), make_critic(...))`` for one observation spec (an env's, which holds the
    inputs of both); ``sizes`` override ``config`` fields."""
    cfg = (config or ModelConfig()).replace(**sizes)
    return make_actor(obs_spec, action_spec, history_encoder, command_encoder, cfg), make_critic(obs_spec, cfg)


def actor_net(actor: nn.Module) -> TrackingActorNet:
    """The ``TrackingActorNet`` inside an actor built by ``make_actor_critic``."""
    for m in actor.modules():
        if isinstance(m, TrackingActorNet):
            return m
    raise ValueError("no TrackingActorNet found in this actor")


def actor_backbone(actor: nn.Module):
    """The ``TensorDictModule`` that feeds the actor's ``TrackingActorNet`` (its ``in_keys`` are the
    net's inputs), or ``None`` when ``actor`` is the bare net."""
    net = actor_net(actor)
    for m in actor.modules():
        if isinstance(m, TensorDictModule) and m.module is net:
            return m
    return None


def _count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def parameter_counts(actor: nn.Module, critic: nn.Module | None = None) -> dict[str, int]:
    """Trainable parameter counts per component (normaliser buffers are not parameters)."""
    net = actor_net(actor)
    counts = {
        "history_encoder": _count(net.history_encoder),
        "command_encoder": _count(net.command_encoder),
        "actor_head": _count(net.head),
        "log_std": _count(actor) - _count(net),
        "actor": _count(actor),
    }
    if critic is not None:
        counts["critic"] = _count(critic)
        counts["total"] = counts["actor"] + counts["critic"]
    return counts
