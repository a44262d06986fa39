"""ObservationDelay: the actor reads its observation d steps late, per env, causally; partial resets
refill only their rows; the paper's stack is unchanged without it."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from rgmt import keys as K
from rgmt.envs import G1TrackingEnv
from rgmt.motion import MotionLibrary
from rgmt.transforms import ObservationDelay, ObservationNoise, TransformsConfig, make_paper_transforms
from tests.test_env import quiet_config, stand_clip

D = 3 + 3 + 3 * K.NUM_ACTIONS


def obs(n, t):
    return TensorDict({K.ACTOR_PROPRIO: torch.full((n, D), float(t))}, batch_size=[n])


def test_a_fixed_delay_hands_out_the_observation_of_d_steps_before():
    delay = ObservationDelay(2)
    assert delay._reset(None, obs(3, 0))[K.ACTOR_PROPRIO][0, 0] == 0  # the reset observation itself
    seen = [float(delay._call(obs(3, t))[K.ACTOR_PROPRIO][0, 0]) for t in range(1, 7)]
    assert seen == [0.0, 0.0, 1.0, 2.0, 3.0, 4.0]  # the reset value until 2 steps have passed (a sensor part)


def test_per_env_delays_and_partial_resets():
    delay = ObservationDelay((0, 2), seed=0)
    delay._reset(None, obs(64, 0))
    d = delay.delay.clone()
    assert set(d.tolist()) == {0, 1, 2}
    for t in range(1, 4):
        out = delay._call(obs(64, t))[K.ACTOR_PROPRIO][:, 0]
    assert torch.equal(out, (3 - d).clamp_min(0).float())  # each env its own lag
    mask = torch.zeros(64, 1, dtype=torch.bool)
    mask[:4] = True
    delay._reset(TensorDict({"_reset": mask}, batch_size=[64]), obs(64, 100))
    out = delay._call(obs(64, 101))[K.ACTOR_PROPRIO][:, 0]
    keep = ~mask.squeeze(-1)
    dk = delay.delay[keep]
    assert torch.equal(out[keep], torch.where(dk == 0, 101.0, (4 - dk).float()))  # the others go on as before
    assert torch.equal(delay.delay[keep], d[keep])
    assert ((out[:4] == 100) | (out[:4] == 101)).all()  # the reset rows start over from their reset


def test_the_last_action_is_not_late():
    delay = ObservationDelay(1)
    delay._reset(None, obs(2, 0))
    out = delay._call(obs(2, 1))[K.ACTOR_PROPRIO]
    sensors = 6 + 2 * K.NUM_ACTIONS
    assert (out[:, :sensors] == 0).all() and (out[:, sensors:] == 1).all()


def test_bad_range():
    with pytest.raises(ValueError, match="lo <= hi"):
        ObservationDelay((2, 1))


def test_the_stack_holds_it_only_when_asked_and_it_runs_in_an_env():
    plain = make_paper_transforms(config=TransformsConfig())
    assert not any(isinstance(t, ObservationDelay) for t in plain)
    cfg = TransformsConfig(observation_delay_steps=(1, 1))
    cfg.observation_noise.level = 0.0
    stack = make_paper_transforms(config=cfg)
    kinds = [type(t) for t in stack]
    assert kinds.index(ObservationDelay) == kinds.index(ObservationNoise) + 1  # before the history
    lib = MotionLibrary.from_clips([stand_clip(0.6)])
    env = TransformedEnv(G1TrackingEnv(lib, num_envs=2, config=quiet_config(), seed=0), stack)
    td = env.reset()
    first = td[K.PROPRIO].clone()
    td = env.step(td.set("action", torch.zeros(2, 29)))["next"]
    n = 6 + 2 * K.NUM_ACTIONS
    assert torch.equal(td[K.ACTOR_PROPRIO][:, :n], first[:, :n]) and not torch.equal(td[K.PROPRIO], first)  # the critic's is current
    second = td[K.PROPRIO].clone()
    td = env.step(td.set("action", torch.zeros(2, 29)))["next"]
    assert torch.equal(td[K.ACTOR_PROPRIO][:, :n], second[:, :n])
    env.close()


def test_playback_and_evaluation_run_a_trained_delay_without_it():
    from rgmt.training.environment import nominal_transforms_config

    trained = TransformsConfig(observation_delay_steps=(0, 2))
    trained.observation_noise.offset_level = 1.0
    nominal = nominal_transforms_config(trained)
    assert nominal.observation_delay_steps == (0, 0) and nominal.observation_noise.offset_level == 0.0
    assert trained.observation_delay_steps == (0, 2)  # the policy's own config is left alone
    assert not any(isinstance(t, ObservationDelay) for t in make_paper_transforms(config=nominal))
