"""G1TrackingEnvConfig.action_delay_steps: the PD target reaches the motors late, per env, causally,
and a partial reset refills only its own rows."""

from __future__ import annotations

import pytest
import torch

from rgmt.envs import G1TrackingEnv
from rgmt.errors import FlagValueError
from rgmt.motion import MotionLibrary
from rgmt.training.environment import evaluation_env_config
from tests.test_env import quiet_config, stand_clip


@pytest.fixture(scope="module")
def library():
    return MotionLibrary.from_clips([stand_clip(2.0)])


def recording(env):
    """Wrap the simulator's step: the list of PD targets it is sent, one [N, 29] per control step."""
    sent, step = [], env.sim.step

    def spy(target, *args, **kwargs):
        sent.append(target.clone())
        return step(target, *args, **kwargs)

    env.sim.step = spy
    return sent


def run(env, actions):
    td = env.reset()
    for a in actions:
        td = env.step(td.set("action", a))["next"]


def actions(n, steps, seed=0):
    g = torch.Generator().manual_seed(seed)
    return [0.2 * torch.randn(n, 29, generator=g) for _ in range(steps)]


def test_no_delay_sends_this_steps_target(library):
    env = G1TrackingEnv(library, num_envs=2, config=quiet_config(), seed=0)
    sent = recording(env)
    acts = actions(2, 3)
    run(env, acts)
    q_ref = env.motion_library.get(env.clip, env.frame - 1, keys=("joint_pos",))["joint_pos"]
    assert torch.allclose(sent[-1], q_ref + env.action_scale * acts[-1], atol=1e-6)
    env.close()


@pytest.mark.parametrize("delay", [1, 2])
def test_a_fixed_delay_sends_the_target_of_delay_steps_before(library, delay):
    steps = 6
    plain = G1TrackingEnv(library, num_envs=2, config=quiet_config(), seed=0)
    late = G1TrackingEnv(library, num_envs=2, config=quiet_config(action_delay_steps=(delay, delay)), seed=0)
    sent_plain, sent_late = recording(plain), recording(late)
    acts = actions(2, steps)
    run(plain, acts)
    run(late, acts)
    assert (late.action_delay == delay).all()
    start_pose = late.motion_library.get(late.clip, torch.zeros_like(late.clip), keys=("joint_pos",))["joint_pos"]
    for t in range(delay):  # before the first target arrives: the start's reference pose (a = 0)
        assert torch.allclose(sent_late[t], start_pose, atol=1e-6)
    # the targets are only as late as the delay: the first `delay` steps of both runs are computed alike
    # (the states differ after that, so compare the first delayed one exactly)
    assert torch.allclose(sent_late[delay], sent_plain[0], atol=1e-6)
    # causal: step t's target never depends on actions after t - delay
    other = [a.clone() for a in acts]
    other[-1] += 1.0
    again = G1TrackingEnv(library, num_envs=2, config=quiet_config(action_delay_steps=(delay, delay)), seed=0)
    sent_again = recording(again)
    run(again, other)
    assert torch.equal(sent_again[-1], sent_late[-1])
    for env in (plain, late, again):
        env.close()


def test_delays_are_drawn_per_env_and_reset_rows_alone_refill(library):
    env = G1TrackingEnv(library, num_envs=64, config=quiet_config(action_delay_steps=(0, 2)), seed=0)
    td = env.reset()
    assert set(env.action_delay.tolist()) == {0, 1, 2}
    for a in actions(64, 3):
        td = env.step(td.set("action", a))["next"]
    history, delays = env._target_history.clone(), env.action_delay.clone()
    reset = torch.zeros(64, 1, dtype=torch.bool)
    reset[:8] = True
    env.reset(td.clone().set("_reset", reset))
    keep = ~reset.squeeze(-1)
    assert torch.equal(env._target_history[keep], history[keep]) and torch.equal(env.action_delay[keep], delays[keep])
    pose = env.motion_library.get(env.clip[:8], env.frame[:8], keys=("joint_pos",))["joint_pos"]
    assert torch.allclose(env._target_history[:8], pose[:, None].expand(-1, 3, -1))
    env.close()


def test_bad_ranges_and_the_evaluation_protocol():
    with pytest.raises(ValueError, match="action_delay_steps"):
        G1TrackingEnv(MotionLibrary.from_clips([stand_clip(0.4)]), num_envs=1, config=quiet_config(action_delay_steps=(2, 1)))
    assert evaluation_env_config(quiet_config(action_delay_steps=(0, 2))).action_delay_steps == (0, 0)
    from rgmt.training import TrainConfig
    from rgmt.training.config import parse_config

    cfg, _ = parse_config(["--env.action_delay_steps", "1", "2"], TrainConfig())
    assert tuple(cfg.env.action_delay_steps) == (1, 2)
    with pytest.raises(FlagValueError, match="action_delay_steps"):
        parse_config(["--env.action_delay_steps", "2", "1"], TrainConfig())
