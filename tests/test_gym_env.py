"""The single-env Gymnasium interface: env_checker, episodes, seeding, registration, render errors."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
import torch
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


# ---------------------------------------------------------------------------------------- vector env
from gymnasium.vector import AutoresetMode  # noqa: E402

from rgmt.envs import G1TrackingEnv, G1TrackingVectorEnv, TorchVectorEnv  # noqa: E402


def check_vector_env(envs, steps: int = 6, seed: int = 0) -> None:
    """env_checker-style checks for a VectorEnv (gymnasium's check_env is for single envs): spaces
    contain what reset/step return, info arrays are batched with their masks, seeding repeats."""
    n = envs.num_envs
    assert envs.observation_space == gymnasium.vector.utils.batch_space(envs.single_observation_space, n)
    assert envs.action_space == gymnasium.vector.utils.batch_space(envs.single_action_space, n)
    assert "autoreset_mode" in envs.metadata
    envs.action_space.seed(seed)
    actions = [0.2 * envs.action_space.sample() for _ in range(steps)]

    def run():
        obs, info = envs.reset(seed=seed)
        out = [obs]
        assert obs in envs.observation_space, {k: v.dtype for k, v in obs.items()}
        for a in actions:
            obs, reward, terminated, truncated, info = envs.step(a)
            assert obs in envs.observation_space
            assert reward.shape == (n,) and np.isfinite(reward).all()
            assert terminated.shape == truncated.shape == (n,) and terminated.dtype == truncated.dtype == np.bool_
            for k, v in info.items():
                if not k.startswith("_") and k not in ("final_obs", "final_info"):
                    assert v.shape[0] == n and info["_" + k].shape == (n,), k
            out += [obs, reward]
        return out

    a, b = run(), run()
    for x, y in zip(a, b):
        if isinstance(x, dict):
            assert all(np.array_equal(x[k], y[k]) for k in x)
        else:
            assert np.array_equal(x, y)


@pytest.fixture(scope="module")
def short_library():
    return MotionLibrary.from_clips([stand_clip(2.0), stand_clip(1.0, name="short")])


def quiet_vector(library, n, **kw):
    return G1TrackingVectorEnv(n, motions=library, config=quiet_config(decimation=10), model=g1.passive_stand_model(), **kw)


def test_make_vec_returns_the_batched_vector_env(library):
    envs = gymnasium.make_vec(ENV_ID, num_envs=3, motions=library)
    assert isinstance(envs, G1TrackingVectorEnv) and envs.tracking_env.num_envs == 3
    assert envs.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert envs.spec.id == ENV_ID
    assert gymnasium.spec(ENV_ID).vector_entry_point == "rgmt.envs.gym_vector_env:G1TrackingVectorEnv"
    check_vector_env(envs)
    o0, _ = envs.reset(seed=0)
    o1, _ = envs.reset(seed=1)
    assert not np.array_equal(o0["proprio"], o1["proprio"])  # the seed sets the start-state noise
    envs.close()
    sync = gymnasium.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", motions=library)
    assert isinstance(sync, gymnasium.vector.SyncVectorEnv)  # gymnasium's generic path stays available
    sync.close()


def test_vector_env_paper_observations_and_errors(library):
    envs = G1TrackingVectorEnv(2, motions=library, observations="paper", seed=3)
    check_vector_env(envs, steps=4)
    space = envs.single_observation_space
    assert space["proprio_history"].shape == (10, 93) and space["command_window"].shape == (21, 38)
    assert space["command_window_mask"].dtype == np.bool_
    obs, _ = envs.reset(seed=0)
    assert np.array_equal(obs["proprio_history"][:, -1], obs["actor_proprio"])
    with pytest.raises(ValueError, match="shape"):
        envs.step(np.zeros((3, 29), dtype=np.float32))
    with pytest.raises(TypeError, match="one int"):
        envs.reset(seed=[0, 1])
    with pytest.raises(KeyError, match="no clip named"):
        envs.reset(options={"clip": "nope"})
    envs.close()
    with pytest.raises(ValueError, match="observations"):
        G1TrackingVectorEnv(2, motions=library, observations="pixels")
    with pytest.raises(ValueError, match="NEXT_STEP"):
        G1TrackingVectorEnv(2, motions=library, autoreset_mode=AutoresetMode.NEXT_STEP)


def test_vector_env_paper_observations_carry_the_heading_input_when_asked(library):
    from rgmt.transforms import TransformsConfig

    envs = G1TrackingVectorEnv(2, motions=library, observations="paper", seed=3,
                               transforms_config=TransformsConfig(ref_root_orientation=True))
    assert envs.single_observation_space["actor_ref_root_orientation"].shape == (6,)
    obs, _ = envs.reset(seed=0)
    assert obs["actor_ref_root_orientation"].shape == (2, 6) and np.isfinite(obs["actor_ref_root_orientation"]).all()
    envs.close()


def test_vector_env_matches_the_torchrl_env_through_autoresets(short_library):
    """Step for step the same numbers as the TorchRL env's step_and_maybe_reset, with partial
    dones: rows started at frames 40, 45, 30 of the 51-frame clip truncate at steps 10, 5, 20."""
    n = 3
    envs = quiet_vector(short_library, n)
    ref = G1TrackingEnv(short_library, num_envs=n, config=quiet_config(decimation=10), model=g1.passive_stand_model())
    frames = [40, 45, 30]
    obs, info = envs.reset(seed=5, options={"clip": "short", "frame": frames})
    ref.set_seed(5, static_seed=True)
    td = ref.reset(reset_clip=1, reset_frame=torch.tensor(frames))
    assert info["motion_frame"].tolist() == frames and info["_motion_frame"].all()
    rng = np.random.default_rng(0)
    ends = {}
    for t in range(1, 23):
        a = (0.05 * rng.standard_normal((n, 29))).astype(np.float32)
        obs, reward, terminated, truncated, info = envs.step(a)
        stored, td = ref.step_and_maybe_reset(td.set("action", torch.as_tensor(a)))
        done = terminated | truncated
        for k in ("proprio", "command", "privileged"):
            assert np.array_equal(obs[k], td[k].numpy()), (t, k)
        np.testing.assert_array_equal(reward, stored["next", "reward"].reshape(-1).numpy())
        assert not terminated.any()
        if done.any():
            assert 0 < done.sum() < n or t == 0  # partial done: the other rows keep running
            for i in np.flatnonzero(done):
                ends.setdefault(int(i), t)  # the first end of each row
            assert info["_final_obs"].tolist() == done.tolist()
            for i in range(n):
                if done[i]:
                    assert np.array_equal(info["final_obs"][i]["proprio"], stored["next", "proprio"][i].numpy())
                    assert info["final_info"]["motion_frame"][i] == 50 and info["final_info"]["_body_pos"][i]
                    assert info["motion_frame"][i] != 50  # the new episode's start
                    assert not info["_body_pos"][i]  # this step's terms belong to the finished episode
                else:
                    assert info["final_obs"][i] is None and info["_body_pos"][i]
        else:
            assert "final_obs" not in info
    assert ends == {1: 5, 0: 10, 2: 20}
    envs.close()


def test_gymnasium_episode_statistics_count_same_step_autoresets(short_library):
    """gymnasium's vector RecordEpisodeStatistics reads the env's SAME_STEP autoreset mode: the rows
    started at frames 40, 45, 30 of the 51-frame clip end after 10, 5, 20 steps, and the episodes
    that follow start counting at once (no reset step in between)."""
    from gymnasium.wrappers.vector import RecordEpisodeStatistics

    envs = RecordEpisodeStatistics(quiet_vector(short_library, 3))
    envs.reset(seed=5, options={"clip": "short", "frame": [40, 45, 30]})
    lengths, steps, returns, ended = {}, np.zeros(3, dtype=int), np.zeros(3), 0
    for _ in range(40):
        _, reward, terminated, truncated, info = envs.step(np.zeros((3, 29), dtype=np.float32))
        steps += 1
        returns += reward
        for i in np.flatnonzero(terminated | truncated):
            lengths.setdefault(int(i), int(steps[i]))
            assert info["episode"]["l"][i] == steps[i]  # every episode, the first and those after autoresets
            assert info["episode"]["r"][i] == pytest.approx(returns[i], rel=1e-5)
            steps[i], returns[i], ended = 0, 0.0, ended + 1
    assert ended > 3  # some rows finished a second episode
    assert lengths == {1: 5, 0: 10, 2: 20}
    envs.close()


def test_vector_env_disabled_autoreset_and_torch_wrapper(short_library):
    envs = quiet_vector(short_library, 2, autoreset_mode="Disabled")
    assert envs.metadata["autoreset_mode"] == AutoresetMode.DISABLED
    obs, _ = envs.reset(seed=0, options={"clip": 1, "frame": [48, 10]})
    zero = np.zeros((2, 29), dtype=np.float32)
    for _ in range(2):
        obs, reward, terminated, truncated, info = envs.step(zero)
    assert truncated.tolist() == [True, False] and info["motion_frame"].tolist() == [50, 12]
    with pytest.raises(RuntimeError, match=r"envs \[0\] finished.*reset_mask"):
        envs.step(zero)
    obs, info = envs.reset(options={"reset_mask": np.array([True, False]), "clip": 0, "frame": 0})
    assert info["motion_clip"].tolist() == [0, 1] and info["motion_frame"].tolist() == [0, 12]
    envs.step(zero)
    # torch in, torch out, same numbers as the numpy interface
    a, b = TorchVectorEnv(quiet_vector(short_library, 2)), quiet_vector(short_library, 2)
    ot, _ = a.reset(seed=1)
    on, _ = b.reset(seed=1)
    act = torch.full((2, 29), 0.05)
    ot, rt, tt, trt, it = a.step(act)
    on, rn, *_ = b.step(act.numpy())
    assert isinstance(ot["proprio"], torch.Tensor) and ot["proprio"].device == a.device
    assert np.array_equal(ot["proprio"].numpy(), on["proprio"]) and np.array_equal(rt.numpy(), rn)
    assert it["final_obs"]["proprio"].shape == (2, 93) and it["_final_obs"].dtype == torch.bool
    with pytest.raises(TypeError, match="G1TrackingVectorEnv"):
        TorchVectorEnv(gymnasium.make_vec(ENV_ID, num_envs=1, vectorization_mode="sync", motions=short_library))
    for e in (envs, a, b):
        e.close()
