"""recipes/play.py: the key handling and viewer loop with a fake viewer, and the no-display path."""

from __future__ import annotations

import contextlib

import mujoco
import pytest

from rgmt.evaluation import ZeroResidualPolicy
from rgmt.evaluation.policies import resolve_policies
from rgmt.motion import MotionLibrary
from rgmt.viz import render as viz
from tests.scripts import RECIPES, load_script
from tests.test_env import stand_clip

RECIPE = RECIPES / "play.py"
SPACE, RIGHT, ENTER, KEY_N, KEY_P, KEY_G = 32, 262, 257, 78, 80, 71


@pytest.fixture(scope="module")
def play():
    return load_script(RECIPE, "rgmt_recipe_play")


@pytest.fixture(scope="module")
def library():
    return MotionLibrary.from_clips([stand_clip(0.2, name="a"), stand_clip(0.4, name="b")])  # 11 and 21 frames


class FakeViewer:
    """What run_viewer uses of mujoco.viewer.Handle; presses scheduled keys before given ticks."""

    def __init__(self, model, controller, ticks, keys=None):
        self.user_scn = mujoco.MjvScene(model, maxgeom=2000)
        self.controller, self.ticks, self.keys = controller, ticks, dict(keys or {})
        self.calls, self.syncs, self.texts, self.seen = 0, 0, [], []

    def is_running(self):
        if self.calls:
            c = self.controller
            self.seen.append((c.clip_name, c.frame, c.paused, c.ghost, self.user_scn.ngeom))
        if self.calls >= self.ticks:
            return False
        for key in self.keys.get(self.calls, ()):
            self.controller.key_callback(key)
        self.calls += 1
        return True

    @contextlib.contextmanager
    def lock(self):
        yield

    def sync(self):
        self.syncs += 1

    def set_texts(self, texts):
        self.texts.append(texts)


def make(play, library, clip=0):
    pol = resolve_policies(zero_policy=True)[0]
    env = play.make_play_env(library, pol)
    controller = play.PlayController(env, ZeroResidualPolicy(), clip=clip)
    return controller, play.ViewerScene(controller), env


def test_keys_pause_step_restart_switch_and_ghost(play, library):
    c, scene, env = make(play, library)
    keys = {3: [SPACE], 5: [RIGHT], 6: [RIGHT, 999], 7: [KEY_G], 8: [KEY_G], 9: [KEY_N], 10: [SPACE], 12: [ENTER],
            13: [KEY_P, KEY_P]}
    viewer = FakeViewer(scene.model, c, ticks=15, keys=keys)
    assert play.run_viewer(c, viewer, scene, realtime=False) == 15
    frames = [(clip, f) for clip, f, *_ in viewer.seen]
    assert frames[:3] == [("a", 1), ("a", 2), ("a", 3)]  # running
    assert frames[3:5] == [("a", 3), ("a", 3)] and viewer.seen[3][2]  # paused
    assert frames[5:7] == [("a", 4), ("a", 5)]  # right arrow: one step each while paused (unknown key ignored)
    ghost = [(g, n) for *_, g, n in viewer.seen]
    assert ghost[6][1] > 0 and ghost[7] == (False, 0) and ghost[8][0] and ghost[8][1] > 0  # G hides and shows the ghost
    assert frames[9] == ("b", 0) and viewer.seen[9][2]  # next clip, from its first frame, still paused
    assert frames[10:12] == [("b", 1), ("b", 2)]  # space: running again
    assert frames[12] == ("b", 1)  # enter: restarted (and stepped once)
    assert frames[13] == ("b", 1) and c.restarts == 1 + 1 + 1 + 2  # P twice: b -> a -> b (two clips), restarted
    assert viewer.syncs == 14  # every tick but the idle paused one (tick 4)
    assert any(c.clip_name in t[2] for t in viewer.texts)
    g = viewer.user_scn.geoms[0]
    assert abs(g.rgba[3] - play.GHOST_RGBA[3]) < 1e-6
    env.close()


def test_clip_end_restarts_the_clip(play, library):
    c, scene, env = make(play, library)
    seen = []
    for _ in range(12):
        c.tick()
        seen.append(c.frame)
    assert seen == list(range(1, 10)) + [0, 1, 2]  # 11-frame clip: the step onto its last frame restarts it
    assert c.restarts == 2 and c.clip_name == "a"
    with pytest.raises(IndexError):
        play.PlayController(env, ZeroResidualPolicy(), clip=5)
    env.close()


def test_no_display_offers_the_offscreen_video(play, library, tmp_path, monkeypatch, capsys):
    lib_path = library.save(tmp_path / "lib.pt")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(play, "display_available", lambda: (False, "no display: test"))
    monkeypatch.chdir(tmp_path)
    # without an OpenGL backend either: a clear error, exit code 2
    monkeypatch.setattr(viz, "_GL", {"ok": False, "backend": None, "reason": "egl: none (test)"})
    assert play.main(["--zero-policy", "--motions", str(lib_path), "--clip", "b"]) == 2
    out = capsys.readouterr()
    assert "needs a display" in out.out and "--video" in out.out and "OpenGL backend" in out.err
    monkeypatch.undo()
    if not viz.gl_available():
        pytest.skip(f"no OpenGL backend for the offscreen video: {viz.gl_unavailable_reason()}")
    monkeypatch.setattr(play, "display_available", lambda: (False, "no display: test"))
    monkeypatch.chdir(tmp_path)
    small = ["--width", "32", "--height", "24", "--steps", "2"]  # software GL: ~0.4 s a frame
    assert play.main(["--zero-policy", "--motions", str(lib_path), "--clip", "b", *small]) == 0
    out = capsys.readouterr().out
    assert "needs a display" in out and "wrote" in out
    written = [p for p in tmp_path.iterdir() if p.stem == "play"]
    assert written and written[0].stat().st_size > 0
    # --video: straight to the file, no viewer
    assert play.main(["--zero-policy", "--motions", str(lib_path), "--video", str(tmp_path / "v.gif"), *small]) == 0
    assert (tmp_path / "v.gif").stat().st_size > 0
