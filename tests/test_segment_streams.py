"""Evaluation randomness per (segment, seed): keyed streams, and a segment that scores the same
alone, inside a larger motion set and at another ``max_envs`` (issue 53)."""

import pytest
import torch

from rgmt.envs.streams import KeyedStreams, combine_keys, mix32, segment_keys, text_key
from rgmt.evaluation.policies import RowInvariantPolicy
from rgmt.motion import MotionLibrary
from tests.test_env import stand_clip


@pytest.fixture(scope="module")
def stand_library_module():
    return MotionLibrary.from_clips([stand_clip(2.0)])


def test_mix32_is_a_bijection_on_a_sample_and_stays_in_32_bits():
    x = torch.arange(0, 1 << 16, dtype=torch.int64) * 65537 + 12345
    h = mix32(x & 0xFFFFFFFF)
    assert h.min() >= 0 and h.max() < 2**32
    assert h.unique().numel() == x.numel()  # no collisions among 65,536 distinct words
    assert mix32(torch.tensor([0xFFFFFFFF])).item() < 2**32  # the largest word: no int64 overflow


def test_a_rows_draws_depend_on_its_key_and_its_own_draws_only():
    keys = torch.tensor([11, 22, 33, 44])
    alone = KeyedStreams(keys[2:3])
    crowd = KeyedStreams(torch.tensor([99, 33, 7]))
    a1, c1 = alone.uniform((5,)), crowd.uniform((5,))
    assert torch.equal(a1[0], c1[1])  # the same key gives the same numbers beside other rows
    assert not torch.equal(c1[0], c1[1])
    # a partial draw advances only the rows drawn: row 1 then row 1 again matches the lone row's stream
    crowd.uniform((5,), rows=torch.tensor([0]))
    assert torch.equal(crowd.uniform((5,), rows=torch.tensor([1]))[0], alone.uniform((5,))[0])
    # another consumer on the same rows is another stream
    assert not torch.equal(KeyedStreams(keys).child("a").uniform((3,)), KeyedStreams(keys).child("b").uniform((3,)))
    # fresh streams with the same keys repeat; values are uniform in [0, 1)
    u = KeyedStreams(torch.arange(1000)).uniform((100,), dtype=torch.float64)
    assert torch.equal(u, KeyedStreams(torch.arange(1000)).uniform((100,), dtype=torch.float64))
    assert 0.0 <= u.min() and u.max() < 1.0 and abs(u.mean().item() - 0.5) < 0.005 and abs(u.var().item() - 1 / 12) < 0.002
    d = KeyedStreams(torch.arange(5000)).randint(2, 5)
    assert set(d.unique().tolist()) == {2, 3, 4} and (d == 4).float().mean().item() == pytest.approx(1 / 3, abs=0.03)


def test_segment_keys_name_the_segment_not_its_place():
    a = segment_keys(["walk1", "run2", "walk1"], [0, 0, 500], [500, 500, 500], seed=0)
    b = segment_keys(["walk1"], [500], [500], seed=0)
    assert a[2] == b[0] and len(set(a.tolist())) == 3
    assert segment_keys(["walk1"], [500], [500], seed=1)[0] != b[0]
    assert text_key("walk1") == text_key("walk1") != text_key("walk2")
    assert combine_keys(1, 2) != combine_keys(2, 1)


def test_the_env_draws_latency_pushes_and_models_per_row(stand_library_module):
    """With keyed streams, a world's latency, push timer and randomised model follow its key,
    whatever other worlds the env holds."""
    from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig

    cfg = G1TrackingEnvConfig()
    cfg.fall_recovery.enabled = False
    cfg.physics_delay_steps = (0, 4)
    dr = cfg.domain_randomization
    dr.enabled, dr.mass_scale, dr.armature_scale = True, (0.8, 1.2), (0.5, 1.5)

    def draws(keys):
        env = G1TrackingEnv(stand_library_module, num_envs=len(keys), config=cfg, seed=0)
        env.set_streams(KeyedStreams(torch.tensor(keys)))
        env.reset()
        out = (env.physics_delay.clone(), env.randomizer.push_timer.clone(), torch.as_tensor(env.randomizer.drawn["mass_scale"]))
        env.close()
        return out

    alone, crowd = draws([5]), draws([1, 2, 5])
    for a, c in zip(alone, crowd):
        assert torch.equal(a[0], c[2])
    assert len(set(crowd[0].tolist())) > 1 or len(set(crowd[1].tolist())) > 1  # the rows do differ


def test_row_invariant_policy_pads_small_batches():
    seen = []

    def policy(td):
        seen.append(td.batch_size[0])
        return td.set("action", td["x"] * 2)

    from tensordict import TensorDict

    td = TensorDict({"x": torch.arange(3.0)[:, None]}, batch_size=[3])
    out = RowInvariantPolicy(policy, rows=16)(td)
    assert seen == [16] and out.batch_size == torch.Size([3]) and torch.equal(out["action"], torch.tensor([[0.0], [2.0], [4.0]]))
    RowInvariantPolicy(policy, rows=16)(TensorDict({"x": torch.zeros(17, 1)}, batch_size=[17]))
    assert seen[-1] == 32


def test_a_segment_scores_the_same_alone_in_a_larger_set_and_at_another_max_envs():
    """The walking release under every deploy perturbation at once (pushes, randomised payload
    and motors, latency, sensor offsets, command noise): each segment's metrics are identical
    when it is evaluated alone, beside two other bundled clips, and five envs at a time."""
    from rgmt.envs.tracking_env import make_library
    from rgmt.evaluation.perturbations import COMBINED, perturbation
    from rgmt.evaluation.policies import load_checkpoint_policy
    from rgmt.evaluation.rollout import EvaluationConfig, evaluate
    from tests.scripts import REPO

    lp = load_checkpoint_policy(REPO / "pretrained" / "g1_walk_lafan1" / "policy.pt")
    lib = make_library(None, "cpu")

    def episodes(clips, max_envs):
        cfg = EvaluationConfig(seeds=(0, 1), max_envs=max_envs, clips=tuple(clips), segment_s=1.0, max_segments_per_clip=2,
                               perturbation=perturbation(COMBINED))
        r = evaluate(lp.actor, lib, lp.config.env, lp.config.transforms, cfg)
        return {(e["clip"], e["start"], e["seed"]): e for e in r.episodes}

    alone = episodes(lib.clip_names[-1:], 512)
    crowd = episodes(lib.clip_names[4:], 512)
    fives = episodes(lib.clip_names[4:], 5)
    assert set(alone) < set(crowd) and set(crowd) == set(fives)
    for key, row in alone.items():
        assert row == crowd[key], key
    for key, row in crowd.items():
        assert row == fives[key], key


def test_a_peer_segment_meets_the_same_perturbations_alone_and_in_a_set():
    """A peer in its own simulation under every deploy perturbation at once: pushes, randomised
    models, latency, sensor offsets and command noise follow each segment's key too."""
    from rgmt.evaluation import EvaluationConfig
    from rgmt.evaluation.peers import evaluate_peer
    from rgmt.evaluation.perturbations import COMBINED, perturbation
    from tests.test_env import stand_clip
    from tests.test_peer_perturbations import _Held

    lib = MotionLibrary.from_clips([stand_clip(2.0, name=n) for n in ("a", "b", "c")])

    def episodes(clips, max_envs):
        cfg = EvaluationConfig(seeds=(0, 1), max_envs=max_envs, clips=tuple(clips), segment_s=0.6, perturbation=perturbation(COMBINED))
        return {(e["clip"], e["start"], e["seed"]): e for e in evaluate_peer(_Held(), lib, cfg).episodes}

    alone, crowd, pairs = episodes(["c"], 64), episodes(["a", "b", "c"], 64), episodes(["a", "b", "c"], 2)
    assert set(alone) < set(crowd) and set(crowd) == set(pairs)
    for key, row in alone.items():
        assert row == crowd[key], key
    for key, row in crowd.items():
        assert row == pairs[key], key
    assert len({round(r["mpjpe_mm_sum"], 9) for r in crowd.values()}) > 1  # the segments did meet different draws
