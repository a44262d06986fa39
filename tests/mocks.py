"""A tiny motion library and a deterministic stand-in for G1TrackingEnv, for transform tests.

``MockTrackingEnv`` writes the env's observation contract (:mod:`rgmt.keys`) with values that are
a known function of (env index, episode number, step within the episode), so tests can tell
clean from noisy data and check histories exactly. Env ``i`` runs episodes of
``episode_length[i]`` steps (also ended at the clip's last frame), so rollouts exercise partial
resets through ``"_reset"``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from rgmt import keys as K
from rgmt.motion import MotionLibrary, RawMotion, build_clip
from rgmt.robot import g1

CLIP_LENGTHS = (12, 25, 8)


def make_clips(lengths=CLIP_LENGTHS, fps: float = 50.0):
    """Synthetic clips whose reference joints drift with time (distinct command per frame)."""
    clips = []
    dt = torch.float64
    q0 = torch.as_tensor(g1.DEFAULT_JOINT_POS, dtype=dt)
    for c, T in enumerate(lengths):
        t = torch.arange(T, dtype=dt)[:, None]
        j = torch.arange(q0.numel(), dtype=dt)
        joint_pos = q0 + 0.01 * (c + 1) * t * torch.cos(0.3 * j) + 0.05 * c
        root_pos = torch.tensor([0.0, 0.0, 0.76], dtype=dt) + torch.tensor([0.3, 0.1 * c, 0.0], dtype=dt) * t / fps
        root_quat = torch.tensor([1.0, 0.0, 0.0, 0.0], dtype=dt).repeat(T, 1)
        raw = RawMotion(f"clip{c}", "synthetic", f"<clip{c}>", fps, root_pos, root_quat, joint_pos)
        clips.append(build_clip(raw, fps=fps))
    return clips


def make_library(lengths=CLIP_LENGTHS, device="cpu") -> MotionLibrary:
    return MotionLibrary.from_clips(make_clips(lengths), device=device)


class MockTrackingEnv(EnvBase):
    """Batched stand-in for ``G1TrackingEnv`` with deterministic observations.

    Attributes a test may set before a reset: ``reset_clip`` and ``reset_frame`` (int or [N]
    tensors; default: clip ``(env + episode) % num_clips`` from frame 0).
    """

    def __init__(
        self,
        library: MotionLibrary,
        num_envs: int = 4,
        episode_length: torch.Tensor | None = None,
        privileged_dim: int = 6,
        device: str | torch.device = "cpu",
    ):
        super().__init__(batch_size=torch.Size([num_envs]), device=device)
        N = num_envs
        self.motion_library = library.to(self.device)
        self.privileged_dim = privileged_dim
        if episode_length is None:
            episode_length = 3 + torch.arange(N) % 4
        self.episode_length = torch.as_tensor(episode_length, dtype=torch.int64).expand(N).clone()
        self.reset_clip: int | torch.Tensor | None = None
        self.reset_frame: int | torch.Tensor = 0
        self.observation_spec = Composite(
            {
                K.PROPRIO: Unbounded((N, K.PROPRIO_DIM)),
                K.COMMAND: Unbounded((N, K.COMMAND_DIM)),
                K.PRIVILEGED: Unbounded((N, privileged_dim)),
                K.MOTION_CLIP: Unbounded((N,), dtype=torch.int64),
                K.MOTION_FRAME: Unbounded((N,), dtype=torch.int64),
                K.RECOVERY: Categorical(2, (N,), dtype=torch.bool),
            },
            shape=(N,),
        )
        self.action_spec = Bounded(-1.0, 1.0, (N, K.NUM_ACTIONS))
        self.reward_spec = Unbounded((N, 1))
        self.done_spec = Composite(
            done=Categorical(2, (N, 1), dtype=torch.bool),
            terminated=Categorical(2, (N, 1), dtype=torch.bool),
            truncated=Categorical(2, (N, 1), dtype=torch.bool),
            shape=(N,),
        )
        zeros = torch.zeros(N, dtype=torch.int64)
        self._episode = zeros - 1  # the first reset starts episode 0
        self._t = zeros.clone()
        self._clip = zeros.clone()
        self._frame0 = zeros.clone()
        self.steps_taken = 0

    # ------------------------------------------------------------------ expected values
    @staticmethod
    def expected_proprio(env_idx, episode, t) -> torch.Tensor:
        """The clean ``proprio`` of env ``env_idx`` at step ``t`` of episode ``episode``."""
        env_idx, episode, t = (torch.as_tensor(x, dtype=torch.float32) for x in (env_idx, episode, t))
        j = torch.arange(K.PROPRIO_DIM, dtype=torch.float32)
        return env_idx[..., None] + 100.0 * episode[..., None] + 0.25 * t[..., None] + 1e-3 * j

    def expected_privileged(self, t) -> torch.Tensor:
        t = torch.as_tensor(t, dtype=torch.float32)
        return 0.5 * t[..., None] + torch.arange(self.privileged_dim, dtype=torch.float32)

    # ------------------------------------------------------------------ env
    def _sync_device(self):
        for name in ("_episode", "_t", "_clip", "_frame0", "episode_length"):
            setattr(self, name, getattr(self, name).to(self.device))
        if self.motion_library.device != self.device:
            self.motion_library = self.motion_library.to(self.device)

    def _obs(self) -> TensorDict:
        lib = self.motion_library
        frame = torch.minimum(self._frame0 + self._t, lib.clip_length[self._clip] - 1)
        N = self.batch_size[0]
        env_idx = torch.arange(N, device=self.device)
        return TensorDict(
            {
                K.PROPRIO: self.expected_proprio(env_idx.cpu(), self._episode.cpu(), self._t.cpu()).to(self.device),
                K.COMMAND: lib.get(self._clip, frame, keys=["command"])["command"],
                K.PRIVILEGED: self.expected_privileged(self._t.cpu()).to(self.device),
                K.MOTION_CLIP: self._clip.clone(),
                K.MOTION_FRAME: frame,
                K.RECOVERY: torch.zeros(N, dtype=torch.bool, device=self.device),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _done(self) -> torch.Tensor:
        lib = self.motion_library
        at_end = self._frame0 + self._t >= lib.clip_length[self._clip] - 1
        return ((self._t >= self.episode_length) | at_end).unsqueeze(-1)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        self._sync_device()
        N = self.batch_size[0]
        rows = torch.ones(N, dtype=torch.bool, device=self.device)
        if tensordict is not None and "_reset" in tensordict.keys():
            rows = tensordict.get("_reset").reshape(N).to(self.device)
        lib = self.motion_library
        self._episode = torch.where(rows, self._episode + 1, self._episode)
        env_idx = torch.arange(N, device=self.device)
        if self.reset_clip is None:
            clip = (env_idx + self._episode) % lib.num_clips
        else:
            clip = torch.as_tensor(self.reset_clip, device=self.device).expand(N)
        frame0 = torch.as_tensor(self.reset_frame, device=self.device).expand(N)
        self._clip = torch.where(rows, clip, self._clip)
        self._frame0 = torch.where(rows, frame0, self._frame0)
        self._t = torch.where(rows, torch.zeros_like(self._t), self._t)
        out = self._obs()
        false = torch.zeros(N, 1, dtype=torch.bool, device=self.device)
        out.update({"done": false, "terminated": false.clone(), "truncated": false.clone()})
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._sync_device()
        self.steps_taken += 1
        self._t = self._t + 1
        out = self._obs()
        done = self._done()
        out.update(
            {
                "reward": torch.zeros(self.batch_size[0], 1, device=self.device),
                "done": done,
                "terminated": done.clone(),
                "truncated": torch.zeros_like(done),
            }
        )
        return out

    def _set_seed(self, seed: int | None) -> None:
        self.seed = seed
