"""Frame ranges of motion files (``walk.csv[START:END]``): parsing, slicing, clear errors."""

from pathlib import Path

import numpy as np
import pytest

from rgmt.motion.clip import MotionFormatError
from rgmt.motion.preprocess import read_raw_motions
from rgmt.motion.selection import MotionSpec, parse_motion_spec


def _csv(path: Path, T: int = 40) -> Path:
    rows = np.zeros((T, 36))
    rows[:, 0] = np.arange(T) * 0.01  # x increases by 1 cm per source frame: identifies frames
    rows[:, 2] = 0.79
    rows[:, 6] = 1.0
    path.write_text("\n".join(",".join(f"{v:.6f}" for v in r) for r in rows) + "\n")
    return path


def test_parse_spec():
    assert parse_motion_spec("a/b.csv[10:200]") == MotionSpec(Path("a/b.csv"), slice(10, 200))
    assert parse_motion_spec("b.csv[:-5]") == MotionSpec(Path("b.csv"), slice(None, -5))
    assert parse_motion_spec("b.csv").frames is None
    assert str(parse_motion_spec("b.csv[3:]")) == "b.csv[3:]"


def test_slice_takes_source_frames_and_names_the_clip(tmp_path):
    f = _csv(tmp_path / "walk.csv")
    full, = read_raw_motions([f])
    part, = read_raw_motions([f"{f}[10:30]"])
    assert part.num_frames == 20 and full.num_frames == 40
    np.testing.assert_allclose(part.root_pos[:, 0].numpy(), np.arange(10, 30) * 0.01, atol=1e-9)
    assert part.name == f"{full.name}[10:30]"
    assert part.meta["source_frames"] == (10, 30)
    tail, = read_raw_motions([f"{f}[-5:]"])
    np.testing.assert_allclose(tail.root_pos[:, 0].numpy(), np.arange(35, 40) * 0.01, atol=1e-9)


def test_a_file_named_with_brackets_is_read_as_it_is(tmp_path):
    f = _csv(tmp_path / "odd[1:2].csv", T=7)
    raw, = read_raw_motions([str(f)])
    assert raw.num_frames == 7


@pytest.mark.parametrize("rng", ["[39:]", "[50:60]", "[5:5]"])
def test_empty_or_tiny_ranges_name_the_file(tmp_path, rng):
    f = _csv(tmp_path / "walk.csv")
    with pytest.raises(MotionFormatError, match="frame range.*walk.csv"):
        read_raw_motions([f"{f}{rng}"])


def test_a_range_on_a_folder_is_an_error(tmp_path):
    _csv(tmp_path / "walk.csv")
    with pytest.raises(ValueError, match="needs one motion file"):
        read_raw_motions([f"{tmp_path}[0:10]"])
