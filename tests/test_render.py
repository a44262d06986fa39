"""Offscreen rendering (skipped without an OpenGL backend) and video writing (no GL needed)."""

from __future__ import annotations

import importlib.util

import gymnasium
import numpy as np
import pytest

import rgmt.envs  # noqa: F401 - registers rgmt/G1Tracking-v0
from rgmt.envs import G1TrackingEnv
from rgmt.motion import MotionLibrary
from rgmt.viz import render as viz
from rgmt.viz import RolloutRenderer, gl_available, gl_unavailable_reason, record_rollout, write_video
from tests.test_env import stand_clip

W, H = 96, 72


@pytest.fixture(scope="module")
def gl():
    if not gl_available():
        pytest.skip(f"no OpenGL backend for mujoco.Renderer (MUJOCO_GL=egl/osmesa): {gl_unavailable_reason()}")
    return viz.gl_backend()


@pytest.fixture(scope="module")
def library():
    return MotionLibrary.from_clips([stand_clip(2.0)])


def synthetic_frames(n=4, h=H, w=W):
    frames = np.zeros((n, h, w, 3), dtype=np.uint8)
    for i in range(n):
        frames[i, :, : (i + 1) * w // n] = (40 * i, 200, 255 - 40 * i)
    return frames


def test_gl_available_never_raises(monkeypatch):
    saved = dict(viz._GL)
    try:
        for value, expect in (("off", "disabled"), ("bogus", "bogus")):
            viz._GL.clear()
            monkeypatch.setenv("MUJOCO_GL", value)
            assert gl_available() is False
            assert expect in gl_unavailable_reason()
            with pytest.raises(RuntimeError, match="OpenGL backend"):
                RolloutRenderer(object())
    finally:
        viz._GL.clear()
        viz._GL.update(saved)


def test_rollout_frames_show_the_ghost(gl, library, tmp_path):
    env = G1TrackingEnv(library, num_envs=2, seed=0)
    with RolloutRenderer(env, width=W, height=H, markers=True) as r:
        frames = record_rollout(env, steps=2, renderer=r, path=tmp_path / "rollout.gif")
        assert len(frames) == 3
        for f in frames:
            assert f.shape == (H, W, 3) and f.dtype == np.uint8 and f.std() > 5
        # the ghost and the markers change pixels; rendering is repeatable
        plain = r.render(ghost=False, markers=False)
        ghost = r.render(markers=False)
        both = r.render()
        assert (ghost != plain).any(-1).mean() > 0.005
        assert (both != ghost).any()
        assert np.array_equal(r.render(ghost=False, markers=False), plain)
    assert (tmp_path / "rollout.gif").stat().st_size > 0
    # world 1 and the free follow camera
    with RolloutRenderer(env, width=W, height=H, camera="follow", env_index=1) as r1:
        assert r1.render().shape == (H, W, 3)
    with pytest.raises(IndexError):
        RolloutRenderer(env, env_index=2)
    env.close()


def test_gym_env_renders(gl, library):
    env = gymnasium.make("rgmt/G1Tracking-v0", motions=library, render_mode="rgb_array", width=W, height=H)
    env.reset(seed=0)
    env.step(np.zeros(29, dtype=np.float32))
    frame = env.render()
    assert frame.shape == (H, W, 3) and frame.dtype == np.uint8
    env.close()


def test_cli_writes_a_video(gl, library, tmp_path, capsys):
    lib_path = library.save(tmp_path / "stand.pt")
    out = tmp_path / "cli.gif"
    assert viz.main(["--motions", str(lib_path), "--steps", "2", "--out", str(out), "--zero-policy",
                     "--width", str(W), "--height", str(H), "--quiet-start", "--markers"]) == 0
    assert out.stat().st_size > 0 and "wrote 3 frames" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        viz.main(["--help"])
    text = capsys.readouterr().out
    assert "--zero-policy" in text and "--motions" in text and "MUJOCO_GL" in text


@pytest.mark.parametrize("writer", ["ffmpeg", "pillow"])
def test_write_gif(tmp_path, monkeypatch, writer):
    from PIL import Image

    if writer == "ffmpeg" and not importlib.util.find_spec("imageio_ffmpeg"):
        pytest.skip("imageio-ffmpeg is not installed")
    if writer == "pillow":
        real_have = viz._have
        monkeypatch.setattr(viz, "_have", lambda m: False if m == "imageio_ffmpeg" else real_have(m))
    frames = synthetic_frames()
    path = write_video(frames, tmp_path / "sub" / "clip.gif", fps=25)
    with Image.open(path) as im:
        assert im.n_frames == 4 and im.size == (W, H) and im.info["duration"] == 40
        im.seek(3)
        assert np.abs(np.asarray(im.convert("RGB")).astype(int) - frames[3]).max() <= 8
    with pytest.raises(ValueError, match="suffix"):
        write_video(frames, tmp_path / "clip.png")
    with pytest.raises(ValueError, match="no frames"):
        write_video([], tmp_path / "clip.gif")


def test_write_mp4_or_fall_back_to_gif(tmp_path, monkeypatch):
    frames = synthetic_frames(h=H + 1, w=W + 1)  # odd sizes are padded, not rejected
    if importlib.util.find_spec("imageio") and importlib.util.find_spec("imageio_ffmpeg"):
        path = write_video(frames, tmp_path / "clip.mp4", fps=50)
        assert path.suffix == ".mp4" and path.read_bytes()[4:8] == b"ftyp"
    real_have = viz._have
    monkeypatch.setattr(viz, "_have", lambda m: False if m.startswith("imageio") else real_have(m))
    with pytest.warns(UserWarning, match="instead of"):
        path = write_video(frames, tmp_path / "fallback.mp4")
    assert path == tmp_path / "fallback.gif" and path.stat().st_size > 0
    monkeypatch.setattr(viz, "_have", lambda m: False)
    with pytest.raises(RuntimeError, match="pip install"):
        write_video(frames, tmp_path / "none.mp4")
