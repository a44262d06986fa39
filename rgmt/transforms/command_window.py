"""Reference command window g_{t-L..t+L} gathered from the motion library.

The env writes, at every step and reset, which clip it tracks (``motion_clip``) and the frame of
that clip that is the reference *now* (``motion_frame``). This transform turns them into

* ``command_window`` [..., 2L+1, D]: frames ``t-L .. t+L`` of the library field (``"command"``,
  D = 38), index ``L`` being the current frame ``t``;
* ``command_window_mask`` [..., 2L+1] bool: ``True`` where the frame is real data.

Padding convention
------------------
Offsets that fall outside the clip are clamped to it: the clip's first frame is repeated before
its start and its last frame after its end (the library's ``window_index`` convention), and the
mask is ``False`` on those slots. The current frame (index ``L``) is always valid in the offline
mode.

Streaming (causal) mode
-----------------------
In real-time teleoperation there is no future: ``lookahead=k`` makes only the offsets ``≤ k``
available. Every slot with offset ``> k`` holds the newest available frame (offset ``k``, itself
clamped to the clip) and is masked ``False``. So

* ``lookahead=None`` (default): the paper's offline window, all 2L+1 offsets;
* ``lookahead=0``: causal, frames ``t-L .. t`` real, slots ``t+1 .. t+L`` hold frame ``t``;
* ``lookahead=k > 0``: a streaming source buffered ``k`` frames ahead of the robot;
* ``lookahead=-d < 0``: the newest reference lags ``d`` frames (transport/estimation delay), so
  even the current slot holds frame ``t-d`` and is masked.

The window's shape never changes with the mode, so one policy architecture serves all modes.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs.transforms import Transform

from rgmt import keys as K
from rgmt.motion.library import MotionLibrary
from rgmt.transforms.history import RootOnlyOutputs

__all__ = ["CommandWindow"]


class CommandWindow(RootOnlyOutputs, Transform):
    """Gather the reference window around each env's current motion frame.

    Args:
        library: the :class:`~rgmt.motion.MotionLibrary`; ``None`` takes ``motion_library`` from
            the parent env at first use. The gathered field is copied once to the data's device
            when the library lives elsewhere.
        half_length: L; the window has 2L+1 frames (the paper: L = 10, 21 frames).
        lookahead: ``None`` for the full window, or the newest available offset in streaming
            mode (see the module docstring).
        clip_key: where the env writes the clip index (int64).
        frame_key: where the env writes the frame within the clip (int64).
        out_key: the window output.
        mask_key: the mask output; ``None`` writes no mask.
        field: library frame field to gather (default ``"command"``).
        root_only: store the window only at the root of collected steps (see
            :mod:`rgmt.transforms.history`).
    """

    def __init__(
        self,
        library: MotionLibrary | None = None,
        half_length: int = 10,
        *,
        lookahead: int | None = None,
        clip_key: NestedKey = K.MOTION_CLIP,
        frame_key: NestedKey = K.MOTION_FRAME,
        out_key: NestedKey = K.COMMAND_WINDOW,
        mask_key: NestedKey | None = K.COMMAND_WINDOW_MASK,
        field: str = "command",
        root_only: bool = False,
    ):
        if int(half_length) < 0:
            raise ValueError(f"half_length must be >= 0, got {half_length}")
        half_length = int(half_length)
        if lookahead is not None and not -half_length <= int(lookahead) <= half_length:
            raise ValueError(f"lookahead must lie in [-{half_length}, {half_length}] or be None, got {lookahead}")
        out_keys = [out_key] if mask_key is None else [out_key, mask_key]
        super().__init__(in_keys=[clip_key, frame_key], out_keys=out_keys)
        self.half_length = half_length
        self.lookahead = None if lookahead is None else int(lookahead)
        self.field = field
        self.root_only = bool(root_only)
        self.__dict__["_library"] = library
        self.__dict__["_per_device"] = {}

    # ------------------------------------------------------------------ library
    @property
    def library(self) -> MotionLibrary:
        lib = self.__dict__["_library"]
        if lib is None:
            parent = self.parent
            lib = getattr(parent, "motion_library", None) if parent is not None else None
            if lib is None:
                raise RuntimeError(
                    f"{type(self).__name__} has no motion library: pass one, or use it on an env with a `motion_library` attribute"
                )
            self.__dict__["_library"] = lib
        return lib

    @library.setter
    def library(self, library: MotionLibrary) -> None:
        self.__dict__["_library"] = library
        self.__dict__["_per_device"] = {}

    def _library_on(self, device: torch.device) -> MotionLibrary:
        lib = self.library
        if lib.device == device:
            return lib
        cache = self.__dict__["_per_device"]
        if device not in cache:
            frames = lib.frames.select(self.field).to(device)
            cache[device] = MotionLibrary(frames, lib.clip_start, lib.clip_length, lib.clips, lib.fps, lib.body_names)
        return cache[device]

    @property
    def window_length(self) -> int:
        return 2 * self.half_length + 1

    def offsets(self, device=None) -> torch.Tensor:
        """Frame offsets of the window slots, ``-L .. L``."""
        return torch.arange(-self.half_length, self.half_length + 1, device=device)

    # ------------------------------------------------------------------ specs
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        field = self.library.frames.get(self.field)
        batch = observation_spec.shape
        device = observation_spec.device
        W = self.window_length
        observation_spec[self.out_keys[0]] = Unbounded(
            shape=(*batch, W, *field.shape[1:]), dtype=field.dtype, device=device
        )
        if len(self.out_keys) > 1:
            observation_spec[self.out_keys[1]] = Binary(n=W, shape=(*batch, W), dtype=torch.bool, device=device)
        return observation_spec

    # ------------------------------------------------------------------ data
    def gather(self, clip: torch.Tensor, frame: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(window [..., 2L+1, D], mask [..., 2L+1])`` for ``clip``/``frame`` of shape [...]."""
        lib = self._library_on(frame.device)
        offsets = self.offsets(frame.device)
        if self.lookahead is None:
            idx, valid = lib.window_index(clip.long(), frame.long(), offsets)
        else:
            idx, valid = lib.window_index(clip.long(), frame.long(), offsets.clamp(max=self.lookahead))
            valid = valid & (offsets <= self.lookahead)
        return lib.frames.get(self.field)[idx], valid

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        clip = next_tensordict.get(self.in_keys[0], None)
        frame = next_tensordict.get(self.in_keys[1], None)
        if clip is None or frame is None:
            if self.missing_tolerance:
                return next_tensordict
            raise KeyError(f"{type(self).__name__}: {self.in_keys} not found in {next_tensordict}")
        window, valid = self.gather(clip, frame)
        next_tensordict.set(self.out_keys[0], window)
        if len(self.out_keys) > 1:
            next_tensordict.set(self.out_keys[1], valid)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict_reset)

    forward = _call

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(half_length={self.half_length}, lookahead={self.lookahead}, "
            f"field={self.field!r}, out_keys={self.out_keys})"
        )
