"""Tests for rgmt.modules: encoders, actor/critic builders, normalisation and export."""

from __future__ import annotations

import itertools

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.data import Bounded, Composite, Unbounded

from rgmt import keys as K
from rgmt.modules import (
    COMMAND_ENCODERS,
    HISTORY_ENCODERS,
    CausalHistoryEncoder,
    CNNHistoryEncoder,
    CrossAttentionCommandEncoder,
    DeterministicActor,
    MLPCommandEncoder,
    ModelConfig,
    RunningNorm,
    SelfAttentionCommandEncoder,
    actor_net,
    example_inputs,
    export_onnx,
    export_program,
    export_torchscript,
    make_actor_critic,
    parameter_counts,
    update_normalizers,
)

N, HIST, WIN, P = 4, 10, 21, 130
VARIANTS = list(itertools.product(HISTORY_ENCODERS, COMMAND_ENCODERS))


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


def make_spec(n: int = N, mask: bool = True, privileged: bool = True, orientation: bool = False) -> Composite:
    entries = {
        K.PROPRIO_HISTORY: Unbounded((n, HIST, K.PROPRIO_DIM)),
        K.COMMAND_WINDOW: Unbounded((n, WIN, K.COMMAND_DIM)),
        K.ACTOR_PROPRIO: Unbounded((n, K.PROPRIO_DIM)),
        K.PROPRIO: Unbounded((n, K.PROPRIO_DIM)),
        K.COMMAND: Unbounded((n, K.COMMAND_DIM)),
    }
    if mask:
        entries[K.COMMAND_WINDOW_MASK] = Unbounded((n, WIN), dtype=torch.bool)
    if privileged:
        entries[K.PRIVILEGED] = Unbounded((n, P))
    if orientation:
        entries[K.ACTOR_REF_ROOT_ORIENTATION] = Unbounded((n, K.REF_ROOT_ORIENTATION_DIM))
    return Composite(entries, shape=(n,))


def action_spec(n: int = N) -> Bounded:
    return Bounded(-1.0, 1.0, (n, K.NUM_ACTIONS))


def make_batch(batch=(N,), mask=True) -> TensorDict:
    td = TensorDict(
        {
            K.PROPRIO_HISTORY: torch.randn(*batch, HIST, K.PROPRIO_DIM),
            K.COMMAND_WINDOW: torch.randn(*batch, WIN, K.COMMAND_DIM),
            K.ACTOR_PROPRIO: torch.randn(*batch, K.PROPRIO_DIM),
            K.PROPRIO: torch.randn(*batch, K.PROPRIO_DIM),
            K.COMMAND: torch.randn(*batch, K.COMMAND_DIM),
            K.PRIVILEGED: torch.randn(*batch, P),
            K.ACTOR_REF_ROOT_ORIENTATION: torch.randn(*batch, K.REF_ROOT_ORIENTATION_DIM),
        },
        batch_size=batch,
    )
    if mask:
        m = torch.ones(*batch, WIN, dtype=torch.bool)
        m[..., -3:] = False  # the last three future frames run past the clip's end
        td[K.COMMAND_WINDOW_MASK] = m
    return td


# ---------------------------------------------------------------- shapes and gradients


@pytest.mark.parametrize("hist,cmd", VARIANTS)
def test_variant_shapes(hist, cmd):
    actor, critic = make_actor_critic(make_spec(), action_spec(), hist, cmd)
    for batch in [(N,), (3, N)]:
        td = critic(actor(make_batch(batch)))
        assert td[K.ACTION].shape == (*batch, K.NUM_ACTIONS)
        assert td["loc"].shape == td["scale"].shape == (*batch, K.NUM_ACTIONS)
        assert td["action_log_prob"].shape == batch
        assert td[K.HISTORY_EMBEDDING].shape == (*batch, 128)
        assert td[K.COMMAND_EMBEDDING].shape == (*batch, 128)
        assert td[K.STATE_VALUE].shape == (*batch, 1)
        if cmd == "mlp":
            assert K.ATTENTION_WEIGHTS not in td.keys()
        else:
            assert td[K.ATTENTION_WEIGHTS].shape == (*batch, 4, WIN)
    counts = parameter_counts(actor, critic)
    assert counts["actor"] == sum(p.numel() for p in actor.parameters())
    assert counts["actor"] == (
        counts["history_encoder"] + counts["command_encoder"] + counts["actor_head"] + counts["log_std"]
    )
    assert counts["log_std"] == K.NUM_ACTIONS
    assert counts["total"] == counts["actor"] + counts["critic"]


@pytest.mark.parametrize("hist,cmd", VARIANTS)
def test_gradients_reach_every_parameter(hist, cmd):
    actor, critic = make_actor_critic(make_spec(), action_spec(), hist, cmd)
    td = critic(actor(make_batch()))
    loss = (td["loc"] * torch.randn_like(td["loc"])).sum() + td["scale"].sum() + td[K.STATE_VALUE].sum()
    loss.backward()
    for module in (actor, critic):
        for name, p in module.named_parameters():
            assert p.grad is not None and p.grad.abs().sum() > 0, name


def test_encoders_accept_extra_batch_dims():
    x = torch.randn(2, 3, HIST, K.PROPRIO_DIM)
    w = torch.randn(2, 3, WIN, K.COMMAND_DIM)
    for enc in (CausalHistoryEncoder(), CNNHistoryEncoder()):
        h = enc(x)
        assert h.shape == (2, 3, 128)
        assert torch.allclose(h[1, 2], enc(x[1, 2]), atol=1e-5)
    for enc in (CrossAttentionCommandEncoder(), SelfAttentionCommandEncoder()):
        u, weights = enc(w, h, return_weights=True)
        assert u.shape == (2, 3, 128) and weights.shape == (2, 3, 4, WIN)


# ---------------------------------------------------------------- history encoder


def test_history_is_causal():
    enc = CausalHistoryEncoder().eval()
    x = torch.randn(3, HIST, K.PROPRIO_DIM)
    base = enc.tokens(x)
    j = 6
    y = x.clone()
    y[:, j] += torch.randn(3, K.PROPRIO_DIM)
    changed = enc.tokens(y)
    # Later frames never reach earlier tokens...
    assert torch.allclose(changed[:, :j], base[:, :j], atol=1e-6)
    # ...and every token from j on sees frame j.
    assert ((changed[:, j:] - base[:, j:]).abs().amax(-1) > 1e-4).all()
    # Changing the oldest frame changes the newest token.
    z = x.clone()
    z[:, 0] += 1.0
    assert not torch.allclose(enc.tokens(z)[:, -1], base[:, -1], atol=1e-4)


@pytest.mark.parametrize("cls", [CausalHistoryEncoder, CNNHistoryEncoder])
def test_history_max_pool(cls):
    enc = cls()
    x = torch.randn(5, HIST, K.PROPRIO_DIM)
    tokens, h = enc.tokens(x), enc(x)
    assert tokens.shape == (5, HIST, 128)
    torch.testing.assert_close(h, tokens.max(dim=-2).values)
    # Element-wise: each feature comes from some time step, and no time step exceeds it.
    assert (tokens <= h.unsqueeze(-2)).all()
    assert (tokens == h.unsqueeze(-2)).any(dim=-2).all()


def test_history_order_matters():
    enc = CausalHistoryEncoder()
    x = torch.randn(3, HIST, K.PROPRIO_DIM)
    assert not torch.allclose(enc(x), enc(x.flip(-2)), atol=1e-4)


# ---------------------------------------------------------------- command encoders


def test_cross_attention_depends_on_history_self_attention_does_not():
    window = torch.randn(3, WIN, K.COMMAND_DIM)
    h1, h2 = torch.randn(3, 128), torch.randn(3, 128)
    cross = CrossAttentionCommandEncoder()
    u1, w1 = cross(window, h1, return_weights=True)
    u2, w2 = cross(window, h2, return_weights=True)
    assert not torch.allclose(u1, u2, atol=1e-4)
    assert not torch.allclose(w1, w2, atol=1e-6)  # the query moves the attention, not just the residual
    selfattn = SelfAttentionCommandEncoder()
    assert torch.equal(selfattn(window, h1), selfattn(window, h2))
    assert torch.equal(selfattn(window, None), selfattn(window, h1))
    mlp = MLPCommandEncoder(K.COMMAND_DIM, WIN, 128)
    assert torch.equal(mlp(window, h1), mlp(window, h2))


@pytest.mark.parametrize("cls", [CrossAttentionCommandEncoder, SelfAttentionCommandEncoder])
def test_positional_encoding_makes_window_order_matter(cls):
    enc = cls()
    window, h = torch.randn(3, WIN, K.COMMAND_DIM), torch.randn(3, 128)
    perm = torch.randperm(WIN)
    assert not torch.allclose(enc(window, h), enc(window[:, perm], h), atol=1e-4)
    # Without the positional encoding, attention (and its pooling) cannot see order.
    enc.pos.table.zero_()
    torch.testing.assert_close(enc(window, h), enc(window[:, perm], h), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("cls", [CrossAttentionCommandEncoder, SelfAttentionCommandEncoder])
def test_attention_weights_sum_to_one_and_skip_padding(cls):
    enc = cls()
    window, h = torch.randn(2, 3, WIN, K.COMMAND_DIM), torch.randn(2, 3, 128)
    mask = torch.rand(2, 3, WIN) > 0.4
    mask[..., WIN // 2] = True  # the current frame is always valid
    u, weights = enc(window, h, mask, return_weights=True)
    assert weights.shape == (2, 3, 4, WIN)
    torch.testing.assert_close(weights.sum(-1), torch.ones(2, 3, 4))
    assert (weights.masked_select(~mask.unsqueeze(-2).expand_as(weights)) == 0).all()
    assert (weights.masked_select(mask.unsqueeze(-2).expand_as(weights)) > 0).all()
    # What a padding frame holds has no effect on u.
    garbage = window.clone()
    garbage[~mask] = 1e3 * torch.randn_like(garbage[~mask])
    torch.testing.assert_close(enc(garbage, h, mask), u)
    # No mask: every frame gets weight.
    _, w_all = enc(window, h, return_weights=True)
    assert (w_all > 0).all()


def test_actor_mask_is_used():
    actor, _ = make_actor_critic(make_spec(), action_spec())
    td = make_batch()
    a = actor(td.clone())
    mask = td[K.COMMAND_WINDOW_MASK]
    td[K.COMMAND_WINDOW][~mask] = 100.0
    b = actor(td)
    torch.testing.assert_close(a[K.ACTION], b[K.ACTION])
    assert (b[K.ATTENTION_WEIGHTS][..., -3:] == 0).all()


# ---------------------------------------------------------------- actor modes


def test_deterministic_and_stochastic_modes():
    actor, _ = make_actor_critic(make_spec(), action_spec(), init_log_std=-1.0)
    td = make_batch()
    with set_interaction_type(InteractionType.DETERMINISTIC):
        a1, a2 = actor(td.clone()), actor(td.clone())
    torch.testing.assert_close(a1[K.ACTION], a1["loc"])
    torch.testing.assert_close(a1[K.ACTION], a2[K.ACTION])
    torch.testing.assert_close(a1["scale"], torch.full_like(a1["scale"], torch.exp(torch.tensor(-1.0)).item()))
    default = actor(td.clone())  # default interaction type: deterministic (evaluation, export)
    torch.testing.assert_close(default[K.ACTION], a1["loc"])
    with set_interaction_type(InteractionType.RANDOM):
        s1, s2 = actor(td.clone()), actor(td.clone())
    assert not torch.allclose(s1[K.ACTION], s1["loc"])
    assert not torch.allclose(s1[K.ACTION], s2[K.ACTION])
    ref = torch.distributions.Normal(s1["loc"], s1["scale"]).log_prob(s1[K.ACTION]).sum(-1)
    torch.testing.assert_close(s1["action_log_prob"], ref)


def test_actor_initial_actions_are_small():
    actor, _ = make_actor_critic(make_spec(), action_spec())
    assert actor(make_batch())["loc"].abs().max() < 0.5  # actor_output_gain = 0.01: near-zero residual


def test_fusion_auto_rule():
    spec = make_spec()
    assert not actor_net(make_actor_critic(spec, action_spec(), "cnn", "cross_attention")[0]).fuse_history
    assert actor_net(make_actor_critic(spec, action_spec(), "cnn", "self_attention")[0]).fuse_history
    assert actor_net(make_actor_critic(spec, action_spec(), "mlp", "mlp")[0]).fuse_history
    forced = make_actor_critic(spec, action_spec(), fuse_history_embedding=True)[0]
    assert actor_net(forced).fuse_history


# ---------------------------------------------------------------- builder


def test_make_actor_critic_from_spec_and_config():
    spec = make_spec(mask=False, privileged=False)
    actor, critic = make_actor_critic(
        spec, Unbounded((N, K.NUM_ACTIONS)), n_embd=64, actor_hidden=[64, 32], critic_hidden=[32],
        history_heads=2, command_heads=2,
    )
    td = make_batch(mask=False)
    del td[K.PRIVILEGED]
    td = critic(actor(td))
    assert td[K.ACTION].shape == (N, K.NUM_ACTIONS) and td[K.HISTORY_EMBEDDING].shape == (N, 64)
    assert td[K.ATTENTION_WEIGHTS].shape == (N, 2, WIN)
    assert critic.in_keys == [K.PROPRIO, K.COMMAND]
    assert actor.rgmt_config.actor_hidden == (64, 32)
    full, full_critic = make_actor_critic(make_spec(), action_spec())
    assert K.COMMAND_WINDOW_MASK in full.in_keys and K.PRIVILEGED in full_critic.in_keys
    assert K.PROPRIO not in full.in_keys  # the actor never reads the clean observation
    with pytest.raises(TypeError):
        make_actor_critic(spec, action_spec(), n_embed=64)
    with pytest.raises(ValueError):
        make_actor_critic(spec, action_spec(), history_encoder="lstm")
    quiet, _ = make_actor_critic(make_spec(), action_spec(), write_embeddings=False)
    out = quiet(make_batch())
    assert K.HISTORY_EMBEDDING not in out.keys() and K.ATTENTION_WEIGHTS not in out.keys()
    cfg = ModelConfig().replace(cnn_channels=[32])
    assert cfg.cnn_channels == (32,) and cfg.to_dict()["n_embd"] == 128


def test_clip_ppo_loss_runs():
    from torchrl.objectives import ClipPPOLoss

    actor, critic = make_actor_critic(make_spec(), action_spec())
    with set_interaction_type(InteractionType.RANDOM), torch.no_grad():  # as a collector does
        td = actor(make_batch())
    td["advantage"] = torch.randn(N, 1)
    td["value_target"] = torch.randn(N, 1)
    loss = ClipPPOLoss(actor, critic)
    out = loss(td)
    (out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]).backward()
    assert actor_net(actor).head[0].weight.grad is not None


# ---------------------------------------------------------------- normalisation


def test_running_norm_update_semantics():
    norm = RunningNorm(3, eps=0.0, clip=None)
    a, b = torch.randn(50, 3) * 2 + 1, torch.randn(7, 5, 3) - 3
    norm.train()
    norm(a)
    assert norm.count == 0 and torch.equal(norm.mean, torch.zeros(3))  # forward never updates
    norm.update(a)
    norm.update(b)
    data = torch.cat([a, b.reshape(-1, 3)]).double()
    assert norm.count == 85
    torch.testing.assert_close(norm.mean, data.mean(0).float())
    torch.testing.assert_close(norm.var, data.var(0, unbiased=False).float())
    y = norm(data.float())
    torch.testing.assert_close(y.mean(0), torch.zeros(3), atol=1e-5, rtol=0)
    torch.testing.assert_close(y.std(0, unbiased=False), torch.ones(3), atol=1e-5, rtol=0)
    # state_dict round trip
    other = RunningNorm(3, eps=0.0, clip=None)
    other.load_state_dict(norm.state_dict())
    assert set(norm.state_dict()) == {"mean", "var", "count"}
    torch.testing.assert_close(other(a), norm(a))


def test_running_norm_mask_clip_and_until():
    norm = RunningNorm(2, clip=1.0, until=10)
    x = torch.randn(4, 3, 2)
    mask = torch.tensor([True, False, True]).expand(4, 3)
    norm.update(x, mask)
    torch.testing.assert_close(norm.mean, x[:, [0, 2]].reshape(-1, 2).mean(0))
    assert norm(100 * torch.ones(2)).max() == 1.0
    norm.update(torch.randn(5, 2))  # 13 samples now >= until
    before = norm.mean.clone()
    norm.update(torch.randn(5, 2))
    assert torch.equal(norm.mean, before) and norm.count == 13


def test_update_normalizers_from_batch():
    actor, critic = make_actor_critic(make_spec(), action_spec())
    td = make_batch(batch=(6, N))
    td[K.PROPRIO] = td[K.PROPRIO] * 3 + 2
    assert update_normalizers(actor, critic, actor, tensordict=td) == 5  # 2 actor + 3 critic, once each
    net = actor_net(actor)
    torch.testing.assert_close(net.proprio_norm.mean, td[K.ACTOR_PROPRIO].reshape(-1, 93).mean(0))
    valid = td[K.COMMAND_WINDOW][td[K.COMMAND_WINDOW_MASK]]
    torch.testing.assert_close(net.command_norm.mean, valid.mean(0))
    assert net.command_norm.count == valid.shape[0]
    critic_norms = [m for m in critic.modules() if isinstance(m, RunningNorm)]
    torch.testing.assert_close(critic_norms[0].mean, td[K.PROPRIO].reshape(-1, 93).mean(0))
    assert {k for k in actor.state_dict() if k.endswith(("mean", "var", "count"))}
    no_norm, _ = make_actor_critic(make_spec(), action_spec(), normalize_obs=False)
    assert update_normalizers(no_norm, tensordict=td) == 0


# ---------------------------------------------------------------- export


def _trained_stats_actor(*variant, spec=None):
    actor, critic = make_actor_critic(spec or make_spec(), action_spec(), *variant)
    update_normalizers(actor, tensordict=make_batch(batch=(8, N)))
    for p in actor.parameters():  # move off the near-zero output init so the check is meaningful
        p.data.add_(0.05 * torch.randn_like(p))
    return actor


@pytest.mark.parametrize("variant,mask", [(("causal_transformer", "cross_attention"), True), (("mlp", "mlp"), False)])
def test_onnx_export_matches_torch(tmp_path, variant, mask):
    ort = pytest.importorskip("onnxruntime")
    actor = _trained_stats_actor(*variant, spec=make_spec(mask=mask))
    model = DeterministicActor(actor).eval()
    assert model.uses_mask == mask
    actor.train()
    path = export_onnx(actor, tmp_path / "actor.onnx", opset=17)
    assert all(m.training for m in actor.modules())  # export leaves the training actor as it was
    onnx = pytest.importorskip("onnx")
    assert {o.domain: o.version for o in onnx.load(path).opset_import}[""] >= 17
    session = ort.InferenceSession(path)
    assert [i.name for i in session.get_inputs()] == model.input_names
    for batch in (1, 7):
        inputs = list(example_inputs(model, batch_size=batch, seed=batch))
        if mask:
            inputs[3][:, -4:] = False
        with torch.no_grad():
            expected = model(*inputs).numpy()
        got = session.run(None, {n: x.numpy() for n, x in zip(model.input_names, inputs)})[0]
        assert got.shape == (batch, K.NUM_ACTIONS)
        assert abs(got - expected).max() < 1e-5
    # and it is the actor's deterministic action
    td = make_batch(mask=mask)
    ref = actor(td.clone())[K.ACTION]
    args = [td[n] for n in model.input_names]
    got = session.run(None, {n: x.numpy() for n, x in zip(model.input_names, args)})[0]
    assert abs(got - ref.detach().numpy()).max() < 1e-5


def test_onnx_dynamo_export_matches_torch(tmp_path):
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    actor = _trained_stats_actor()
    model = DeterministicActor(actor).eval()
    session = ort.InferenceSession(export_onnx(actor, tmp_path / "actor.onnx", dynamo=True))
    for batch in (1, 5):
        inputs = list(example_inputs(model, batch_size=batch, seed=batch))
        inputs[3][:, :2] = False
        with torch.no_grad():
            expected = model(*inputs).numpy()
        got = session.run(None, {n: x.numpy() for n, x in zip(model.input_names, inputs)})[0]
        assert abs(got - expected).max() < 1e-5


def test_torchscript_and_torch_export_match(tmp_path):
    actor = _trained_stats_actor()
    model = DeterministicActor(actor).eval()
    inputs = example_inputs(model, batch_size=3)
    with torch.no_grad():
        expected = model(*inputs)
    traced = export_torchscript(actor, tmp_path / "actor.pt")
    loaded = torch.jit.load(str(tmp_path / "actor.pt"))
    torch.testing.assert_close(traced(*inputs), expected, atol=1e-5, rtol=0)
    torch.testing.assert_close(loaded(*inputs), expected, atol=1e-5, rtol=0)
    program = export_program(actor)
    torch.testing.assert_close(program.module()(*inputs), expected, atol=1e-5, rtol=0)


def test_ref_root_orientation_input_is_read_only_when_in_the_spec():
    plain, _ = make_actor_critic(make_spec(mask=False), action_spec(), "mlp", "mlp", actor_output_gain=1.0)
    actor, _ = make_actor_critic(make_spec(mask=False, orientation=True), action_spec(), "mlp", "mlp", actor_output_gain=1.0)
    assert K.ACTOR_REF_ROOT_ORIENTATION not in plain.in_keys and K.ACTOR_REF_ROOT_ORIENTATION in actor.in_keys
    assert parameter_counts(actor)["actor_head"] == parameter_counts(plain)["actor_head"] + 6 * ModelConfig().actor_hidden[0]
    td = make_batch(mask=False)
    turned = td.clone().set(K.ACTOR_REF_ROOT_ORIENTATION, torch.randn(N, K.REF_ROOT_ORIENTATION_DIM))
    assert not torch.allclose(actor(td.clone())["loc"], actor(turned)["loc"])
    torch.testing.assert_close(plain(td.clone())["loc"], plain(turned)["loc"], rtol=0, atol=0)  # not read
    update_normalizers(actor, tensordict=td)
    norm = actor_net(actor).orientation_norm
    torch.testing.assert_close(norm.mean, td[K.ACTOR_REF_ROOT_ORIENTATION].mean(0))
    with pytest.raises(ValueError, match="reads the reference root orientation"):
        actor_net(actor).embed(td[K.PROPRIO_HISTORY], td[K.COMMAND_WINDOW], td[K.ACTOR_PROPRIO])


@pytest.mark.parametrize("mask", [False, True])
def test_export_with_ref_root_orientation_matches_torch(tmp_path, mask):
    ort = pytest.importorskip("onnxruntime")
    actor = _trained_stats_actor("mlp", "mlp", spec=make_spec(mask=mask, orientation=True))
    model = DeterministicActor(actor).eval()
    assert model.input_names[-1] == K.ACTOR_REF_ROOT_ORIENTATION and model.uses_mask == mask
    td = make_batch(mask=mask)
    inputs = [td[n] for n in model.input_names]
    with torch.no_grad():
        expected = actor(td.clone())["loc"]
        torch.testing.assert_close(model(*inputs), expected, rtol=0, atol=0)
    session = ort.InferenceSession(export_onnx(actor, tmp_path / "actor.onnx"))
    assert [i.name for i in session.get_inputs()] == model.input_names
    got = session.run(None, {n: x.numpy() for n, x in zip(model.input_names, inputs)})[0]
    assert abs(got - expected.numpy()).max() < 1e-5
    torch.testing.assert_close(export_torchscript(actor)(*inputs), expected, atol=1e-5, rtol=0)
    torch.testing.assert_close(export_program(actor).module()(*inputs), expected, atol=1e-5, rtol=0)
