"""rgmt.viz.attention: attention weights recorded during a rollout, and the heatmap PNG."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rgmt.modules import ModelConfig, make_actor_critic
from rgmt.motion.library import MotionLibrary
from rgmt.training.config import TrainConfig
from rgmt.transforms import CommandNoise, find_transform
from rgmt.viz.attention import (
    attention_noise_comparison,
    make_attention_env,
    plot_attention,
    record_attention,
    save_records,
)

SMALL = ModelConfig(
    n_embd=16, history_heads=2, command_heads=2, history_token_hidden=16, history_mlp_hidden=32,
    command_token_hidden=16, command_dyn_hidden=16, command_mlp_hidden=32, cnn_channels=(8, 8),
    mlp_encoder_hidden=(16,), actor_hidden=(16,), critic_hidden=(16,),
)
STEPS = 6


@pytest.fixture(scope="module")
def env():
    cfg = TrainConfig()
    e = make_attention_env(MotionLibrary.bundled(), cfg.env, cfg.transforms, seed=0)
    yield e
    e.close()


def _actor(env, command_encoder="cross_attention", history_encoder="causal_transformer", **sizes):
    torch.manual_seed(0)
    actor, _ = make_actor_critic(env.observation_spec, env.action_spec, history_encoder, command_encoder, SMALL, **sizes)
    return actor.eval()


def _check_distribution(rec, heads, window):
    assert rec.weights.shape == (STEPS, heads, window)
    assert rec.mask.shape == (STEPS, window)
    assert np.all(rec.weights >= 0)
    np.testing.assert_allclose(rec.weights.sum(-1), 1.0, atol=1e-5)
    assert np.all(rec.weights[~np.broadcast_to(rec.mask[:, None], rec.weights.shape)] < 1e-6)  # padding gets nothing
    np.testing.assert_allclose(rec.mean_weights.sum(-1), 1.0, atol=1e-5)
    assert rec.offsets.tolist() == list(range(-(window // 2), window // 2 + 1))


def test_record_and_plot(env, tmp_path):
    actor = _actor(env)
    level = find_transform(env, CommandNoise).level
    clean, noisy = attention_noise_comparison(actor, env, clip="squat", steps=STEPS, noise_level=5.0)
    assert find_transform(env, CommandNoise).level == level  # restored
    window = env.observation_spec["command_window"].shape[-2]
    for rec in (clean, noisy):
        _check_distribution(rec, heads=2, window=window)
        assert rec.clip == "squat"
        assert rec.frames.tolist() == list(range(STEPS))  # from frame 0 of the chosen clip
        # at frame 0 the L past frames are padding
        assert not rec.mask[0, : window // 2].any() and rec.mask[0, window // 2 :].all()
    assert noisy.noise_level == 5.0 and clean.noise_level == 0.0
    assert not np.allclose(clean.weights, noisy.weights)  # the noise reaches the encoder
    png = plot_attention([clean, noisy], tmp_path / "out" / "attention.png", per_head=True, title="t")
    assert png.is_file() and png.stat().st_size > 1000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    npz = save_records([clean, noisy], tmp_path / "out" / "attention.npz", names=["clean", "noisy"])
    data = np.load(npz)
    np.testing.assert_array_equal(data["noisy_weights"], noisy.weights)
    assert str(data["clip"]) == "squat"


def test_same_start_is_reproducible(env):
    actor = _actor(env)
    a = record_attention(actor, env, clip=1, steps=3, noise_level=0.0, seed=3)
    b = record_attention(actor, env, clip=1, steps=3, noise_level=0.0, seed=3)
    np.testing.assert_allclose(a.weights, b.weights)


def test_self_attention_and_no_written_embeddings(env):
    window = env.observation_spec["command_window"].shape[-2]
    rec = record_attention(_actor(env, "self_attention"), env, clip=0, steps=STEPS)
    _check_distribution(rec, heads=2, window=window)
    rec = record_attention(_actor(env, write_embeddings=False), env, clip=0, steps=STEPS)  # recomputed
    _check_distribution(rec, heads=2, window=window)


def test_no_attention_raises(env):
    with pytest.raises(ValueError, match="no attention"):
        record_attention(_actor(env, "mlp", "mlp"), env, steps=2)


def test_bad_clip_raises(env):
    with pytest.raises(ValueError, match="unknown clip"):
        record_attention(_actor(env), env, clip="no_such_clip", steps=2)
