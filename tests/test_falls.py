"""Fall rates against the reference's features: exposure and falls land in the right bins."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rgmt.evaluation.falls import FEATURES, fall_rates, plot_fall_rates, reference_feature
from rgmt.motion.library import MotionLibrary
from tests.scripts import REPO, load_script


@pytest.fixture(scope="module")
def library() -> MotionLibrary:
    return MotionLibrary.bundled()


def _clip(library, name):
    c = [x.name for x in library.clips].index(name)
    return c, int(library.clip_start[c]), int(library.clip_length[c])


def test_features_are_net_changes_over_a_trailing_window_inside_each_clip(library):
    from rgmt.evaluation.falls import _heading

    yaw = _heading(library)
    w = 25
    feat = reference_feature(library, "turn_rate", window_s=w / library.fps)
    for c in range(library.num_clips):
        s, n = int(library.clip_start[c]), int(library.clip_length[c])
        assert feat[s] == 0.0  # the first frame sees nothing of the previous clip
        assert feat[s + 10] == pytest.approx(abs(yaw[s + 10] - yaw[s]) * library.fps / 10)  # the window so far
        for k in (w, n // 2, n - 1):
            assert feat[s + k] == pytest.approx(abs(yaw[s + k] - yaw[s + k - w]) * library.fps / w)
    _, s, n = _clip(library, "turn_in_place")
    _, s0, n0 = _clip(library, "stand")
    # 90 degrees in six steps over ~7 s: a net turn of ~0.2-0.5 rad/s at its fastest; standing does not turn
    assert 0.15 < reference_feature(library, "turn_rate")[s:s + n].max() < 1.0
    assert reference_feature(library, "turn_rate")[s0:s0 + n0].max() < 0.02
    with pytest.raises(KeyError, match="unknown feature"):
        reference_feature(library, "spin")


def test_levels_are_the_lowest_value_of_a_trailing_window_inside_each_clip(library):
    from rgmt.evaluation.falls import _height

    z = _height(library)
    w = 25
    feat = reference_feature(library, "pelvis_height", window_s=w / library.fps)
    for c in range(library.num_clips):
        s, n = int(library.clip_start[c]), int(library.clip_length[c])
        assert feat[s] == z[s]  # nothing of the previous clip
        for k in (3, w, n // 2, n - 1):
            assert feat[s + k] == pytest.approx(z[s + max(0, k - w): s + k + 1].min())


def test_floor_clearance_sees_a_floating_reference(library):
    import copy

    _, s, n = _clip(library, "stand")
    grounded = reference_feature(library, "floor_clearance")[s:s + n]
    assert np.abs(grounded).max() < 0.03  # standing: the soles are on the floor
    lifted = copy.deepcopy(library)
    lifted.frames["body_pos_w"][s:s + n, :, 2] += 0.15
    floating = reference_feature(lifted, "floor_clearance")[s:s + n]
    np.testing.assert_allclose(floating, grounded + 0.15, atol=1e-5)
    some = copy.copy(library)
    some.body_names = library.body_names[:5]
    with pytest.raises(ValueError, match="every G1 body"):
        reference_feature(some, "floor_clearance")


def test_segments_are_told_apart_by_what_their_reference_asks_for(library):
    import copy

    from rgmt.evaluation.falls import segment_kinds, success_by_kind

    c, s, n = _clip(library, "stand")
    moved = copy.deepcopy(library)
    episodes = [{"clip_index": c, "start": 0, "steps": 100, "success": True},
                {"clip_index": c, "start": 100, "steps": 100, "success": False},
                {"clip_index": c, "start": 100, "steps": 100, "success": True}]  # a second seed
    assert segment_kinds(episodes, library) == ["upright"] * 3
    moved.frames["body_pos_w"][s + 101:s + 200, :, 2] -= 0.25  # the pelvis at ~0.5 m: crouching (frame 100 ends the first)
    assert segment_kinds(episodes, moved) == ["upright", "crouching", "crouching"]
    moved.frames["body_pos_w"][s + 100:s + 115, :, 2] += 0.45  # above the floor for its first 0.3 s
    assert segment_kinds(episodes, moved) == ["upright", "floating start", "floating start"]
    assert success_by_kind(episodes, segment_kinds(episodes, moved)) == {"upright": (1, 1.0), "floating start": (1, 0.5)}


def test_fall_rates_count_exposure_and_falls_in_their_bins(library):
    feat = reference_feature(library, "turn_rate")
    stand, s0, _ = _clip(library, "stand")
    turn, s1, _ = _clip(library, "turn_in_place")
    fast = int(np.argmax(feat[s1:s1 + 400]))  # the frame of the turn where the reference turned fastest
    episodes = [
        {"clip_index": stand, "start": 0, "frames": 250, "success": True},  # 250 quiet frames, no fall
        {"clip_index": turn, "start": 0, "frames": fast - 1, "success": False},  # falls at `fast`
    ]
    bins = fall_rates(episodes, library, feat, (0.0, 0.1, 10.0))
    assert feat[s1 + fast] >= 0.1
    assert [b.falls for b in bins] == [0, 1]
    exposed = np.concatenate([s0 + np.arange(1, 251), s1 + np.arange(1, fast + 1)])
    quiet = int((feat[exposed] < 0.1).sum())
    assert bins[0].minutes == pytest.approx(quiet / library.fps / 60)
    assert bins[1].minutes == pytest.approx((len(exposed) - quiet) / library.fps / 60)
    assert bins[1].falls_per_minute == pytest.approx(1 / bins[1].minutes)
    with pytest.raises(ValueError, match="increasing"):
        fall_rates(episodes, library, feat, (1.0, 0.5))


def test_fall_context_script_reads_an_evaluation(library, tmp_path, capsys):
    turn, _, n = _clip(library, "turn_in_place")
    per_clip = [{"clip": c.name} for c in library.clips]
    episodes = [{"clip_index": turn, "start": 0, "steps": 300, "frames": 200, "success": False},
                {"clip_index": 0, "start": 0, "steps": 300, "frames": 300, "success": True}]
    metrics = tmp_path / "metrics.json"
    metrics.write_text(json.dumps({"info": {"motions": ["bundled"]}, "policies": {"p": {"per_clip": per_clip, "episodes": episodes}}}))
    mod = load_script(REPO / "benchmarks" / "fall_context.py", "bench_fall_context")
    assert mod.main(["--metrics", str(metrics), "--plot", str(tmp_path / "falls.png")]) == 0
    assert (tmp_path / "falls.png").stat().st_size > 0
    assert "upright 2 segments  50.0 %" in capsys.readouterr().out
    # evaluated on other clips: refused, not silently mismatched
    metrics.write_text(json.dumps({"info": {"motions": ["bundled"]}, "policies": {"p": {"per_clip": [{"clip": "walk"}], "episodes": episodes}}}))
    with pytest.raises(SystemExit, match="not on these motions"):
        mod.main(["--metrics", str(metrics)])


def test_plot_puts_policies_side_by_side(library, tmp_path):
    feat = reference_feature(library, "speed")
    bins = fall_rates([{"clip_index": 0, "start": 0, "frames": 100, "success": True}], library, feat, FEATURES["speed"].edges)
    plot_fall_rates({"a": {"speed": bins}, "b": {"speed": bins}}, tmp_path / "p.png")
    assert (tmp_path / "p.png").is_file() and sum(b.minutes for b in bins) == pytest.approx(100 / library.fps / 60)
    other = fall_rates([{"clip_index": 0, "start": 0, "frames": 100, "success": True}], library, feat, (0.0, 1.0))
    with pytest.raises(ValueError, match="other bin edges"):
        plot_fall_rates({"a": {"speed": bins}, "b": {"speed": other}}, tmp_path / "q.png")
