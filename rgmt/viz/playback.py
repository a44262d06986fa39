"""Interactive playback of a policy on one robot, apart from any viewer.

Both viewers of ``recipes/play.py`` (MuJoCo's window and the browser, :mod:`rgmt.viz.web`) drive
the same :class:`PlayController`: what pause, single steps, restart, clip and segment choice do,
and the per-step tracking error the viewers show. Inputs arrive on the viewers' threads and only
queue an action; :meth:`PlayController.tick` applies them on the thread that owns the env.
"""

from __future__ import annotations

import queue
from collections import deque

import numpy as np
import torch
from tensordict.nn import InteractionType, set_interaction_type

from rgmt.robot import g1

__all__ = ["PlayController", "KEY_ACTIONS", "KEY_HELP", "SEGMENT_S"]

# GLFW key codes, as MuJoCo's viewer key_callback receives them
KEY_ACTIONS = {32: "pause", 262: "step", 257: "restart", 78: "next_clip", 80: "prev_clip", 71: "ghost"}
KEY_HELP = "space pause/resume | right arrow one step (paused) | enter restart | N / P next / previous clip | G ghost"
SEGMENT_S = 10.0  # the evaluator's segment length (recipes/evaluate.py): the segment selector's step


class PlayController:
    """Pause, single steps, restart, clip and segment choice, ghost, and the tracking error.

    Args:
        env: a one-world evaluation env (a ``TransformedEnv`` around a G1TrackingEnv, or the env).
        policy: maps a tensordict to one with ``"action"`` (run in deterministic mode).
        clip: the clip to start with.
        ghost: whether the reference ghost starts visible (viewers read :attr:`ghost`).
        history: how many per-step errors :attr:`errors` keeps (for the viewers' plots).
    """

    def __init__(self, env, policy, clip: int = 0, ghost: bool = True, history: int = 500):
        self.env, self.policy = env, policy
        self.base = getattr(env, "base_env", env)
        if self.base.num_envs != 1:
            raise ValueError(f"play runs one robot; the env has {self.base.num_envs}")
        self.library = self.base.motion_library
        if not 0 <= clip < self.library.num_clips:
            raise IndexError(f"clip {clip} out of range [0, {self.library.num_clips})")
        self.clip, self.ghost, self.paused = int(clip), bool(ghost), False
        self.start_frame = 0
        self.steps = self.restarts = 0
        self.error_mm = float("nan")  # root-relative body-position error of the last step (E_MPJPE's, one frame)
        self.errors: deque[float] = deque(maxlen=int(history))
        self._keys: queue.SimpleQueue = queue.SimpleQueue()
        lib_bodies = list(self.library.body_names)
        self._model_bodies = torch.tensor([g1.BODY_NAMES.index(b) for b in lib_bodies])
        self._kp = self.library.body_index(g1.KEYPOINT_BODIES).cpu()
        self._root = lib_bodies.index(g1.ROOT_BODY)
        self.td = None
        self.restart()

    # ------------------------------------------------------------------ input
    def key_callback(self, keycode: int) -> None:
        action = KEY_ACTIONS.get(int(keycode))
        if action is not None:
            self._keys.put(action)

    def request(self, action: str, *args) -> None:
        """Queue an action from any thread: the names of :data:`KEY_ACTIONS`, or ``("seek", clip, frame)``."""
        self._keys.put((action, *args) if args else action)

    def restart(self) -> None:
        """Back to the start of the current segment (frame 0 unless a segment was chosen)."""
        self.td = self.env.reset(reset_clip=self.clip, reset_frame=self.start_frame)
        self.restarts += 1
        self.errors.clear()
        self.error_mm = self._tracking_error()

    def seek(self, clip: int, frame: int = 0) -> None:
        """Start ``clip`` at ``frame`` (clamped into the clip)."""
        if not 0 <= clip < self.library.num_clips:
            raise IndexError(f"clip {clip} out of range [0, {self.library.num_clips})")
        self.clip = int(clip)
        self.start_frame = max(0, min(int(frame), int(self.library.clip_length[self.clip]) - 2))
        self.restart()

    def segment_starts(self, clip: int | None = None) -> list[int]:
        """First frames of the clip's 10-s segments, as the evaluator cuts them."""
        clip = self.clip if clip is None else clip
        n, per = int(self.library.clip_length[clip]), max(1, int(round(SEGMENT_S * float(self.library.fps))))
        return list(range(0, max(1, n - 1), per))

    def _apply(self, action) -> None:
        if isinstance(action, tuple):
            if action[0] == "seek":
                self.seek(*action[1:])
            return
        if action == "pause":
            self.paused = not self.paused
        elif action == "restart":
            self.restart()
        elif action in ("next_clip", "prev_clip"):
            self.clip = (self.clip + (1 if action == "next_clip" else -1)) % self.library.num_clips
            self.start_frame = 0
            self.restart()
        elif action == "ghost":
            self.ghost = not self.ghost

    # ------------------------------------------------------------------ stepping
    def reference_qpos(self) -> np.ndarray:
        """The reference state at the current frame as a MuJoCo ``qpos`` (root pose, joints): the ghost."""
        ref = self.library.get(self.base.clip[:1], self.base.frame[:1], keys=("root_pos", "root_quat", "joint_pos")).to("cpu")
        return np.concatenate([ref[k][0].double().numpy() for k in ("root_pos", "root_quat", "joint_pos")])

    def _tracking_error(self) -> float:
        pos = self.base.sim.state.body_pos_w[:1, self._model_bodies.to(self.base.sim.state.body_pos_w.device)].cpu()
        ref = self.library.get(self.base.clip[:1], self.base.frame[:1], keys=("body_pos_w",))["body_pos_w"].cpu()
        rel, ref_rel = pos - pos[:, self._root : self._root + 1], ref - ref[:, self._root : self._root + 1]
        return float(1000.0 * (rel - ref_rel)[:, self._kp].norm(dim=-1).mean())

    def step(self) -> None:
        """One control step of the policy; at the end of the clip (done) the segment restarts."""
        from torchrl.envs.utils import step_mdp

        with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
            out = self.env.step(self.policy(self.td))
        self.steps += 1
        self.error_mm = self._tracking_error()
        self.errors.append(self.error_mm)
        if bool(out.get(("next", "done")).any()):
            self.restart()
        else:
            self.td = step_mdp(out)

    def tick(self) -> bool:
        """Apply the queued inputs, then step unless paused (a queued single step steps anyway).
        Returns whether anything changed (then the viewer needs a sync)."""
        changed, step_once = False, False
        while True:
            try:
                action = self._keys.get_nowait()
            except queue.Empty:
                break
            if action == "step":
                step_once = step_once or self.paused
            else:
                self._apply(action)
                changed = True
        if self.paused and not step_once:
            return changed
        self.step()
        return True

    # ------------------------------------------------------------------ state
    @property
    def clip_name(self) -> str:
        return self.library.clip_names[self.clip]

    @property
    def frame(self) -> int:
        return int(self.base.frame[0])

    def status(self) -> str:
        n = int(self.library.clip_length[self.clip])
        err = "" if self.error_mm != self.error_mm else f"  error {self.error_mm:.0f} mm"
        return f"{self.clip_name}  frame {self.frame}/{n - 1}{err}" + ("  [paused]" if self.paused else "")
