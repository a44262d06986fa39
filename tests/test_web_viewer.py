"""rgmt.viz.web: the browser viewer, served headless; what it serves follows the rollout."""

from __future__ import annotations

import socket
import urllib.request

import mujoco
import numpy as np
import pytest

pytest.importorskip("viser")

from rgmt.envs.tracking_env import make_library  # noqa: E402
from rgmt.evaluation.policies import resolve_policies  # noqa: E402
from rgmt.training.environment import evaluation_env_config, make_env  # noqa: E402
from rgmt.viz.playback import PlayController  # noqa: E402
from rgmt.viz.web import WebViewer  # noqa: E402
from tests.scripts import RECIPES, load_script  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def served():
    library = make_library(None, "cpu")  # the bundled clips: squat moves the whole body
    pol = resolve_policies(checkpoints=[], onnx=[], zero_policy=True, library=library)[0]
    env = make_env(library, 1, evaluation_env_config(pol.env_config), pol.transforms_config, device="cpu", seed=0)
    controller = PlayController(env, pol.policy, clip=library.clip_names.index("squat"))
    viewer = WebViewer(controller, port=free_port())
    yield viewer
    viewer.close()
    env.close()


def poses(handles):
    return np.array([np.concatenate([h.position, h.wxyz]) for h in handles.values()])


def test_page_is_served_on_localhost_only(served):
    assert served.host == "127.0.0.1"
    with urllib.request.urlopen(served.url, timeout=10) as r:
        assert r.status == 200 and b"<html" in r.read().lower()


def test_scene_holds_the_robot_and_its_ghost(served):
    model = served.model
    drawn = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[g])) for g in served.geoms}
    assert {"pelvis", "torso_link", "left_ankle_roll_link", "right_wrist_yaw_link"} <= drawn
    assert len(served.robot) == len(served.ghost) == len(served.geoms) == model.nmesh
    names = {h.name for h in served.robot.values()} | {h.name for h in served.ghost.values()}
    assert all(n.startswith(("/robot/", "/ghost/")) for n in names) and len(names) == 2 * len(served.geoms)


def test_poses_follow_the_rollout_and_the_controls(served):
    c = served.controller
    robot0, ghost0 = poses(served.robot), poses(served.ghost)
    for _ in range(60):  # the squat holds still for its first second
        served.tick()
    assert c.steps >= 60 and np.isfinite(c.error_mm) and served.error_number.value == pytest.approx(c.error_mm, abs=0.1)
    assert np.abs(poses(served.robot) - robot0).max() > 1e-3
    assert np.abs(poses(served.ghost) - ghost0).max() > 1e-3  # the squat's reference moves
    # pause (what the page's button queues): nothing moves
    c.request("pause")
    served.tick()
    paused = poses(served.robot)
    steps = c.steps
    for _ in range(3):
        served.tick()
    assert c.paused and c.steps == steps and np.array_equal(poses(served.robot), paused)
    assert served.play_button.label == "Play"
    c.request("step")  # one step while paused
    served.tick()
    assert c.steps == steps + 1
    # the ghost switch hides the ghost
    c.request("ghost")
    served.tick()
    assert not any(h.visible for h in served.ghost.values())
    c.request("ghost")
    c.request("pause")
    served.tick()


def test_segment_menu_seeks(served):
    c = served.controller
    walk = c.library.clip_names.index("squat")
    starts = c.segment_starts(walk)
    assert starts[0] == 0 and all(b - a == int(round(10 * c.library.fps)) for a, b in zip(starts, starts[1:]))
    other = next(i for i, n in enumerate(c.library.clip_names) if n != "squat")
    served.clip_menu.value = c.library.clip_names[other]  # as the page sets it
    served.tick()
    assert c.clip == other and c.start_frame == 0


def test_play_recipe_serves_then_stops(tmp_path, capsys):
    play = load_script(RECIPES / "play.py", "rgmt_recipe_play_web")
    port = free_port()
    assert play.main(["--zero-policy", "--web", "--port", str(port), "--max-ticks", "3"]) == 0
    out = capsys.readouterr().out
    assert f"http://127.0.0.1:{port}" in out
