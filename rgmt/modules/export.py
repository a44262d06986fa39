"""Export of the deterministic actor (the Gaussian mean) to TorchScript, ``torch.export`` and ONNX.

Deployment runs the policy's mean action from plain tensors, with no tensordict or distribution in
the loop. ``DeterministicActor`` wraps the actor's ``TrackingActorNet`` (encoders, head and the
observation normalisers, whose running statistics become constants of the exported graph):

    (proprio_history [B, K+1, 93], command_window [B, 2L+1, 38], actor_proprio [B, 93]
     [, command_window_mask [B, 2L+1] bool][, actor_ref_root_orientation [B, 6]]) → action [B, 29]

The mask input is present iff the actor was built with ``command_window_mask`` in its spec, the
reference root orientation iff with ``actor_ref_root_orientation`` (``TransformsConfig.ref_root_orientation``).
ONNX export defaults to the TorchScript-based exporter (``dynamo=False``): for this graph it is
fast (~1 s) and exact, with a dynamic batch axis through ``dynamic_axes``. torch 2.13 marks it (and
``torch.jit.trace``) deprecated, so ``dynamo=True`` (the ``torch.export``-based exporter, ~6 s,
which builds at opset 18 and converts down to the requested opset) is supported and tested too.
"""

from __future__ import annotations

import contextlib
import os

import torch
from torch import nn

from .. import keys as K
from .actor_critic import TrackingActorNet, actor_backbone, actor_net

__all__ = ["DeterministicActor", "example_inputs", "export_torchscript", "export_program", "export_onnx",
           "policy_metadata", "attach_metadata", "onnx_parity", "export_policy_bundle"]


class DeterministicActor(nn.Module):
    """Plain-tensor, mean-action view of an actor built by ``make_actor_critic`` (shares its weights)."""

    def __init__(self, actor: nn.Module):
        super().__init__()
        self.net: TrackingActorNet = actor if isinstance(actor, TrackingActorNet) else actor_net(actor)
        backbone = None if isinstance(actor, TrackingActorNet) else actor_backbone(actor)
        self.uses_mask = backbone is not None and K.COMMAND_WINDOW_MASK in backbone.in_keys
        self.uses_ref_root_orientation = bool(self.net.orientation_dim)

    @property
    def input_names(self) -> list[str]:
        used = {"mask": self.uses_mask, "orientation": self.uses_ref_root_orientation}
        return [key for name, key in self.net.INPUT_KEYS.items() if name in self.net.REQUIRED_INPUTS or used[name]]

    def forward(
        self,
        proprio_history: torch.Tensor,
        command_window: torch.Tensor,
        actor_proprio: torch.Tensor,
        optional_1: torch.Tensor | None = None,
        optional_2: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """``optional_*``: the mask and/or the reference root orientation, in ``input_names`` order
        (positional, so that every exporter sees plain tensor inputs)."""
        given = [x for x in (optional_1, optional_2) if x is not None]
        extra = dict(zip(self.input_names[3:], given, strict=True))
        loc, _, _, _ = self.net.embed(proprio_history, command_window, actor_proprio,
                                      extra.get(K.COMMAND_WINDOW_MASK), extra.get(K.ACTOR_REF_ROOT_ORIENTATION))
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
    if model.uses_ref_root_orientation:
        inputs.append(torch.randn(batch_size, net.orientation_dim, generator=g))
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


# ---------------------------------------------------------------------------------- deployment
def policy_metadata(actor: nn.Module, env, training: dict | None = None):
    """The :class:`rgmt.deploy.metadata.PolicyMetadata` of ``actor`` trained on ``env`` (a
    ``TransformedEnv`` around a ``G1TrackingEnv`` with the paper's transforms): every number is
    read from the env and transform objects themselves, so the file describes what ran."""
    from rgmt.deploy.metadata import PolicyMetadata
    from rgmt.robot import g1
    from rgmt.transforms import CommandWindow, ProprioHistory, find_transform

    base = env.base_env
    hist = find_transform(env, ProprioHistory)
    window = find_transform(env, CommandWindow)
    model = DeterministicActor(actor)
    net = model.net
    inputs = {K.PROPRIO_HISTORY: ["batch", net.history_len, net.obs_dim], K.COMMAND_WINDOW: ["batch", net.window_len, net.cmd_dim],
              K.ACTOR_PROPRIO: ["batch", net.obs_dim]}
    if model.uses_mask:
        inputs[K.COMMAND_WINDOW_MASK] = ["batch", net.window_len]
    if model.uses_ref_root_orientation:
        inputs[K.ACTOR_REF_ROOT_ORIENTATION] = ["batch", net.orientation_dim]
    floats = lambda x: [float(v) for v in (x.tolist() if hasattr(x, "tolist") else x)]  # noqa: E731
    return PolicyMetadata(
        joint_names=list(g1.JOINT_NAMES),
        kp=floats(base.model.actuator_gainprm[:, 0]),
        kd=floats(-base.model.actuator_biasprm[:, 2]),
        effort_limit=floats(base.model.actuator_forcerange[:, 1]),
        default_joint_pos=floats(base.default_joint_pos.cpu()),
        action_scale=floats(base.action_scale.cpu()),
        action_clip=float(base.config.action_clip),
        history_length=int(hist.length),
        history_padding=hist.padding,
        window_half_length=int(window.half_length),
        lookahead=window.lookahead,
        control_dt=float(base.step_dt),
        physics_dt=float(base.model.opt.timestep),
        decimation=int(base.decimation),
        inputs=inputs,
        uses_mask=model.uses_mask,
        uses_ref_root_orientation=model.uses_ref_root_orientation,
        root_body=g1.ROOT_BODY,
        keypoint_bodies=list(g1.KEYPOINT_BODIES),
        fall_height_threshold=float(base.config.termination.fall_height_threshold),
        start_joint_lower=floats(base.soft_lower.cpu()),
        start_joint_upper=floats(base.soft_upper.cpu()),
        training=dict(training or {}),
    )


def attach_metadata(onnx_path: str | os.PathLike, metadata) -> None:
    """Store the metadata JSON in the ONNX file (``metadata_props["rgmt"]``)."""
    import onnx

    from rgmt.deploy.metadata import METADATA_KEY

    proto = onnx.load(str(onnx_path))
    del proto.metadata_props[:]
    entry = proto.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, metadata.to_json()
    onnx.save(proto, str(onnx_path))


@torch.no_grad()
def onnx_parity(actor: nn.Module, onnx_path: str | os.PathLike, inputs: tuple[torch.Tensor, ...] | None = None) -> float:
    """Largest |torch − onnxruntime| action difference on ``inputs`` (default: random ones)."""
    import onnxruntime as ort

    with _eval_mode(actor) as model:
        inputs = example_inputs(model, batch_size=8) if inputs is None else tuple(inputs)
        expected = model(*inputs).cpu().numpy()
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    feeds = {n: x.cpu().numpy() for n, x in zip(model.input_names, inputs)}
    (got,) = session.run([K.ACTION], feeds)
    return float(abs(got - expected).max())


def export_policy_bundle(actor: nn.Module, env, out_dir: str | os.PathLike, training: dict | None = None,
                         opset: int = 17, dynamo: bool = False, torchscript: bool = True,
                         real_inputs: tuple[torch.Tensor, ...] | None = None, tolerance: float = 1e-4) -> dict:
    """Everything a deployment needs in one folder: ``policy.onnx`` (metadata inside),
    ``policy.json`` (the same metadata), ``policy.ts`` (TorchScript, optional) and the MuJoCo
    model files. Checks ONNX against torch on random and, if given, real observations and raises
    if they differ by more than ``tolerance``. Returns the paths and the parity figures."""
    import shutil

    from rgmt.robot import g1

    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError as err:
        raise ImportError(f"exporting a policy bundle needs onnx and onnxruntime ({err}): pip install 'rgmt[deploy]'") from err
    out = os.fspath(out_dir)
    os.makedirs(out, exist_ok=True)
    onnx_path = os.path.join(out, "policy.onnx")
    export_onnx(actor, onnx_path, opset=opset, dynamo=dynamo)
    meta = policy_metadata(actor, env, training)
    attach_metadata(onnx_path, meta)
    with open(os.path.join(out, "policy.json"), "w") as f:
        f.write(meta.to_json())
    assets = g1.default_model_path().parent
    for name in ("scene_g1.xml", "g1.xml"):
        shutil.copy(assets / name, os.path.join(out, name))
    report = {"onnx": onnx_path, "metadata": os.path.join(out, "policy.json"), "parity_random": onnx_parity(actor, onnx_path)}
    if real_inputs is not None:
        report["parity_real"] = onnx_parity(actor, onnx_path, real_inputs)
    if torchscript:
        ts_path = os.path.join(out, "policy.ts")
        export_torchscript(actor, ts_path)
        report["torchscript"] = ts_path
    worst = max(v for k, v in report.items() if k.startswith("parity"))
    if not worst <= tolerance:
        raise RuntimeError(f"ONNX export differs from torch by {worst:.3g} (> {tolerance:g}); see {onnx_path}")
    return report
