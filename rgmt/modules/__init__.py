"""Policy modules: encoders, the TorchRL actor/critic builders, observation normalisation, export.

Variants (by name, in ``make_actor_critic``):

- history encoder: ``"causal_transformer"`` (paper) | ``"cnn"`` (ablation) | ``"mlp"`` (baseline)
- command encoder: ``"cross_attention"`` (paper) | ``"self_attention"`` (ablation) | ``"mlp"`` (baseline)
"""

from .actor_critic import (
    COMMAND_ENCODERS,
    HISTORY_ENCODERS,
    CriticNet,
    ModelConfig,
    TrackingActorNet,
    actor_net,
    make_actor,
    make_actor_critic,
    make_critic,
    make_command_encoder,
    make_history_encoder,
    parameter_counts,
)
from .attention import FeedForward, MultiHeadAttention, TransformerBlock, causal_mask
from .command import CrossAttentionCommandEncoder, SelfAttentionCommandEncoder
from .export import DeterministicActor, example_inputs, export_onnx, export_program, export_torchscript
from .history import CausalHistoryEncoder, CNNHistoryEncoder
from .mlp import MLP, MLPCommandEncoder, MLPEncoder
from .normalization import RunningNorm, update_normalizers
from .positional import SinusoidalPositionalEncoding, sinusoidal_table

__all__ = [
    "COMMAND_ENCODERS",
    "HISTORY_ENCODERS",
    "CNNHistoryEncoder",
    "CausalHistoryEncoder",
    "CriticNet",
    "CrossAttentionCommandEncoder",
    "DeterministicActor",
    "FeedForward",
    "MLP",
    "MLPCommandEncoder",
    "MLPEncoder",
    "ModelConfig",
    "MultiHeadAttention",
    "RunningNorm",
    "SelfAttentionCommandEncoder",
    "SinusoidalPositionalEncoding",
    "TrackingActorNet",
    "TransformerBlock",
    "actor_net",
    "causal_mask",
    "example_inputs",
    "export_onnx",
    "export_program",
    "export_torchscript",
    "make_actor",
    "make_actor_critic",
    "make_critic",
    "make_command_encoder",
    "make_history_encoder",
    "parameter_counts",
    "sinusoidal_table",
    "update_normalizers",
]
