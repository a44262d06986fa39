"""Export of the deterministic actor (the Gaussian mean) to TorchScript, ``torch.export`` and ONNX.

Deployment runs the policy's mean action from plain tensors, with no tensordict or distribution in
the loop. ``DeterministicActor`` wraps the actor's ``TrackingActorNet`` (encoders, head and the
observation normalisers, whose running statistics become constants of the exported graph):

    (proprio_history [B, K+1, 93], command_window [B, 2L+1, 38], actor_proprio [B, 93]
     [, command_window_mask [B, 2L+1] bool]) → action [B, 29]

The mask input is present iff the actor was built with ``command_window_mask`` in its spec.
ONNX export defaults to the TorchScript-based exporter (``dynamo=False``): for this graph it is
fast (~1 s) and exact, with a dynamic batch axis through ``dynamic_axes``. torch 2.13 marks it (and
``torch.jit.trace``) deprecated, so ``dynamo=True`` (the ``torch.export``-based exporter, ~6 s,
which builds at opset 18 and converts down to the requested opset) is supported and tested too.
"""

from __future__ import annotations

import contextlib
import os

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from .. import keys as K
from .actor_critic import TrackingActorNet, actor_net

__all__ = ["DeterministicActor", "example_inputs", "export_torchscript", "export_program", "export_onnx"]


class DeterministicActor(nn.Module):
    """Plain-tensor, mean-action view of an actor built by ``make_actor_critic`` (shares its weights)."""

    def __init__(self, actor: nn.Module):
        super().__init__()
        self.net: TrackingActorNet = actor if isinstance(actor, TrackingActorNet) else actor_net(actor)
        self.uses_mask = False
        for m in actor.modules():
            if isinstance(m, TensorDictModule) and m.module is self.net:
                self.uses_mask = K.COMMAND_WINDOW_MASK in m.in_keys

    @property
    def input_names(self) -> list[str]:
        names = [K.PROPRIO_HISTORY, K.COMMAND_WINDOW, K.ACTOR_PROPRIO]
        return names + [K.COMMAND_WINDOW_MASK] if self.uses_mask else names

    def forward(
        self,
        proprio_history: torch.Tensor,
        command_window: torch.Tensor,
        actor_proprio: torch.Tensor,
        command_window_mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        loc, _, _, _ = self.net.embed(proprio_history, command_window, actor_proprio, command_window_mask)
        return loc


def example_inputs(model: DeterministicActor, batch_size: int = 1, seed: int = 0) -> tuple[torch.Tensor, ...]:
    """Random inputs of the right shapes (mask all True), for tracing and checks."""
    net = model.net
    g = torch.Generator().manual_seed(seed)
    device = next(net.parameters()).device
    inputs = [
        torch.randn(batch_size, net.history_len, net.obs_dim, generator=g),
        torch.randn(batch_size, net.window_len, net.cmd_dim, generator=g),
        torch.randn(batch_size, net.obs_dim, generator=g),
    ]
    if model.uses_mask:
        inputs.append(torch.ones(batch_size, net.window_len, dtype=torch.bool))
    return tuple(x.to(device) for x in inputs)


@contextlib.contextmanager
def _eval_mode(actor: nn.Module):
    """The deterministic actor in eval mode; the caller's train/eval flags are restored afterwards
    (the wrapper shares its modules with the training actor)."""
    model = actor if isinstance(actor, DeterministicActor) else DeterministicActor(actor)
    flags = [(m, m.training) for m in model.modules()]
    model.eval()
    try:
        yield model
    finally:
        for m, flag in flags:
            m.training = flag


def export_torchscript(actor: nn.Module, path: str | os.PathLike | None = None, example=None):
    """``torch.jit.trace`` of the deterministic actor (saved to ``path`` if given)."""
    with _eval_mode(actor) as model, torch.no_grad():
        example = example_inputs(model) if example is None else tuple(example)
        traced = torch.jit.trace(model, example)
    if path is not None:
        traced.save(str(path))
    return traced


def export_program(actor: nn.Module, example=None, dynamic_batch: bool = True):
    """``torch.export.export`` of the deterministic actor, batch axis dynamic if asked."""
    with _eval_mode(actor) as model:
        example = example_inputs(model, batch_size=2) if example is None else tuple(example)
        shapes = None
        if dynamic_batch:
            batch = torch.export.Dim("batch", min=1, max=1 << 20)
            shapes = tuple({0: batch} for _ in example)
        return torch.export.export(model, example, dynamic_shapes=shapes)


def export_onnx(
    actor: nn.Module,
    path: str | os.PathLike,
    example=None,
    opset: int = 17,
    dynamic_batch: bool = True,
    dynamo: bool = False,
) -> str:
    """Write the deterministic actor to ``path`` as ONNX (opset ≥ 17); returns the path.

    Inputs are named as the tensordict keys (``proprio_history``, ...), the output ``action``.
    """
    if opset < 17:
        raise ValueError("opset must be >= 17 (LayerNormalization is an opset-17 op)")
    with _eval_mode(actor) as model, torch.no_grad():
        _onnx_export(model, path, example, opset, dynamic_batch, dynamo)
    return str(path)


def _onnx_export(model: DeterministicActor, path, example, opset: int, dynamic_batch: bool, dynamo: bool) -> None:
    example = example_inputs(model, batch_size=2) if example is None else tuple(example)
    names = model.input_names[: len(example)]
    kwargs = dict(input_names=names, output_names=[K.ACTION], opset_version=opset, dynamo=dynamo)
    if dynamic_batch:
        if dynamo:
            batch = torch.export.Dim("batch", min=1, max=1 << 20)
            kwargs["dynamic_shapes"] = tuple({0: batch} for _ in example)
        else:
            kwargs["dynamic_axes"] = {n: {0: "batch"} for n in [*names, K.ACTION]}
    if dynamo:
        kwargs["verbose"] = False
    torch.onnx.export(model, example, str(path), **kwargs)
