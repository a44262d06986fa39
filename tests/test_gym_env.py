"""The single-env Gymnasium interface: env_checker, episodes, seeding, registration, render errors."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import rgmt.envs  # noqa: F401 - registers rgmt/G1Tracking-v0
from rgmt.envs import G1TrackingEnvConfig, G1TrackingGymEnv
from rgmt.envs.gym_env import ENV_ID
from rgmt.motion import MotionLibrary
from rgmt.robot import g1
from tests.test_env import quiet_config, stand_clip

# env_checker's advice that does not apply here: observations are unbounded physical quantities and
# the action is a residual in radians (Box(-action_clip, action_clip)), not a normalised command.
ADVISORY = ("infinity", "symmetric and normalized", "not having a spec")


@pytest.fixture(scope="module")
def library():
    return MotionLibrary.from_clips([stand_clip(2.0), stand_clip(1.0, name="short")])


def checked(env, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, **kwargs)
    unexpected = [str(w.message) for w in caught if not any(a in str(w.message) for a in ADVISORY)]
    assert not unexpected, unexpected


@pytest.mark.parametrize("hard", [False, True])
def test_check_env(library, hard):
    cfg = G1TrackingEnvConfig()
    if hard:  # every start a fall-recovery start, with domain randomisation
        cfg.fall_recovery.probability = 1.0
        cfg.domain_randomization.enabled = True
    env = G1TrackingGymEnv(library, config=cfg)
    checked(env, skip_render_check=True)
    assert set(env.observation_space.spaces) == {"proprio", "command", "privileged"}
    assert env.observation_space["proprio"].shape == (93,) and env.observation_space["command"].shape == (38,)
    assert env.action_space.shape == (29,) and env.action_space.high[0] == cfg.action_clip
    env.close()


def test_short_episode_runs_to_the_end_of_the_clip(library):
    """Zero residual on the stiff stand model holds the pose: the 1 s clip truncates after 50 steps."""
    env = G1TrackingGymEnv(library, config=quiet_config(decimation=10), model=g1.passive_stand_model())
    obs, info = env.reset(seed=0, options={"clip": "short", "frame": 0})
    assert info == {"motion_clip": 1, "motion_frame": 0, "is_recovery": False}
    assert obs in env.observation_space
    zero = np.zeros(29, dtype=np.float32)
    for t in range(1, 100):
        obs, reward, terminated, truncated, info = env.step(zero)
        assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
        assert obs in env.observation_space and info["motion_frame"] == t
        assert not terminated
        if truncated:
            break
    assert truncated and t == 50
    assert info["body_pos"] > 0.9 and isinstance(info["anchor_pos"], float) and info["fell"] is False
    assert {"action_rate", "joint_limit", "undesired_contacts", "unstable", "recovery_success"} <= set(info)
    with pytest.raises(KeyError):
        env.reset(options={"clip": "nope"})
    with pytest.raises(IndexError):
        env.reset(options={"clip": 1, "frame": 51})
    env.close()


def test_same_seed_same_episode(library):
    env = G1TrackingGymEnv(library)
    env.action_space.seed(0)
    actions = [0.3 * env.action_space.sample() / env.action_space.high for _ in range(5)]

    def episode(seed):
        obs, info = env.reset(seed=seed)
        out = [obs["privileged"], info["motion_frame"]]
        for a in actions:
            obs, reward, *_ = env.step(a)
            out += [obs["proprio"], reward]
        return out

    a, b, c = episode(11), episode(11), episode(12)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))
    env.close()


def test_gymnasium_make_passes_kwargs(library):
    cfg = quiet_config()
    cfg.action_clip = 2.0
    env = gymnasium.make(ENV_ID, motions=library, config=cfg)
    assert env.spec.id == ENV_ID
    base = env.unwrapped
    assert isinstance(base, G1TrackingGymEnv)
    assert base.motion_library.num_clips == 2 and base.tracking_env.num_envs == 1
    assert env.action_space.high.max() == 2.0
    obs, _ = env.reset(seed=1)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs["privileged"].dtype == np.float32 and np.isfinite(reward)
    env.close()
    # the module:id form imports rgmt.envs itself; registering twice is a no-op
    env = gymnasium.make(f"rgmt.envs:{ENV_ID}", motions=library)
    rgmt.envs._register_gymnasium()
    assert gymnasium.spec(ENV_ID).entry_point == "rgmt.envs.gym_env:G1TrackingGymEnv"
    env.close()


def test_render_modes_and_missing_gl(library, monkeypatch):
    with pytest.raises(ValueError, match="render_mode"):
        G1TrackingGymEnv(library, render_mode="human")
    env = G1TrackingGymEnv(library)
    env.reset(seed=0)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        assert env.render() is None  # no render_mode: gymnasium's convention
    env.close()
    # without any GL backend: construction, reset and step work, render() raises a clear error
    from rgmt.viz import render as viz

    monkeypatch.setattr(viz, "_GL", {"ok": False, "backend": None, "reason": "egl: no display (test)"})
    env = G1TrackingGymEnv(library, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(29, dtype=np.float32))
    with pytest.raises(RuntimeError, match="OpenGL backend.*no display"):
        env.render()
    env.close()
