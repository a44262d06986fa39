"""Named motion sets (``split.json:train``): expansion, subsets named after the set, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rgmt.evaluation.subsets import assign_subsets
from rgmt.motion.library import MotionLibrary
from rgmt.motion.motion_sets import MotionSetError, expand_motion_set, expand_motion_specs, read_motion_sets
from tests.test_motion_selection import _csv


@pytest.fixture
def split(tmp_path) -> Path:
    data = tmp_path / "data"
    data.mkdir()
    for name in ("a", "b", "c"):
        _csv(data / f"{name}.csv", T=30)
    path = tmp_path / "splits" / "s.json"
    path.parent.mkdir()
    path.write_text(json.dumps({"root": "../data", "sets": {"train": ["a.csv", "b.csv[0:15]"], "validation": ["c.csv"]}}))
    return path


def test_set_expands_relative_to_the_file(split):
    root, sets = read_motion_sets(split)
    assert root == split.parent.parent / "data" and set(sets) == {"train", "validation"}
    assert [Path(p).name for p in expand_motion_set(f"{split}:train")] == ["a.csv", "b.csv[0:15]"]
    # plain paths pass through untouched, sets are replaced in place
    assert [Path(p).name for p in expand_motion_specs(["x.npz", f"{split}:validation"])] == ["x.npz", "c.csv"]


def test_library_from_a_set_holds_its_clips_and_ranges(split):
    lib = MotionLibrary.from_paths([f"{split}:train"])
    assert lib.num_clips == 2
    # b.csv[0:15]: 15 source frames at 30 fps -> 0.5 s -> about 25 frames at 50 Hz, shorter than a.csv
    assert int(lib.clip_length[1]) < int(lib.clip_length[0])


def test_subsets_are_named_after_the_sets(split):
    specs = [f"{split}:train", f"{split}:validation"]
    lib = MotionLibrary.from_paths(specs)
    subsets, warnings = assign_subsets(lib.clips, None, specs)
    assert subsets == ["train", "train", "validation"] and warnings == []


def test_errors_name_the_file_and_the_problem(split, tmp_path):
    with pytest.raises(MotionSetError, match=r"no set named 'test', .*s\.json, .*train, validation"):
        expand_motion_set(f"{split}:test")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(MotionSetError, match=r"not valid JSON.*, .*bad\.json"):
        expand_motion_set(f"{bad}:train")
    bad.write_text(json.dumps({"sets": {"train": []}}))
    with pytest.raises(MotionSetError, match=r"set 'train' must be a non-empty list.*, .*bad\.json"):
        expand_motion_set(f"{bad}:train")
    bad.write_text(json.dumps({"root": ".", "sets": {"train": ["missing.csv"]}}))
    with pytest.raises(FileNotFoundError, match=r"set 'train' entry 'missing.csv' does not exist.*, .*bad\.json"):
        expand_motion_set(f"{bad}:train")
    with pytest.raises(FileNotFoundError, match="motion-set file does not exist"):
        expand_motion_set(f"{tmp_path / 'nope.json'}:train")


@pytest.mark.parametrize("split", ["lafan1_walk", "lafan1_corpus"])
def test_the_shipped_lafan1_splits_keep_subjects_apart(split):
    """Each split holds out a whole subject: no validation subject appears in training."""
    root, sets = read_motion_sets(Path(__file__).resolve().parents[1] / "recipes" / "splits" / f"{split}.json")
    subject = lambda entry: entry.split("_subject")[1].split(".")[0]  # noqa: E731
    train = {subject(e) for e in sets["train"]}
    val = {subject(e) for name, entries in sets.items() if name.startswith("validation") for e in entries}
    assert val and not (train & val)
    assert all(e.startswith("walk") for e in sets["validation"])  # both are validated on the same walks
    if split == "lafan1_walk":
        assert all(e.startswith("walk") for e in sets["train"])
    else:  # the corpus trains on every motion type of the training subjects
        assert {e.split("_subject")[0].rstrip("0123456789") for e in sets["train"]} >= {"walk", "run", "dance", "fallAndGetUp", "jumps"}
    # no clip is listed twice across the sets, but for the corpus' get_up (the get-up reference's
    # clips), which draws from training only
    every = [e for name, entries in sets.items() if name != "get_up" for e in entries]
    assert len(every) == len(set(every))
    assert set(sets.get("get_up", [])) <= set(sets["train"])
    if split == "lafan1_corpus":
        assert sets["get_up"] and all(e.startswith("fallAndGetUp") for e in sets["get_up"])
