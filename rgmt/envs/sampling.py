"""Where episodes start in the motion library: uniform over time, or adaptive to failures.

The adaptive samplers follow BeyondMimic's idea: cut every clip into bins of ``bin_s`` seconds,
keep exponential moving averages of failures per bin, spread each failure back over a few
preceding bins (starting a little earlier gives the policy a run-up to the hard part) and draw
start bins in proportion, mixed with a uniform share so nothing is forgotten. They differ in
where a failure is counted:

* ``AdaptiveStartSampler`` (``env.reset.adaptive_attribution start``, rgmt's default, the one the
  ``cpu`` preset was measured with): in the bin the failed episode *started* in, as a rate per
  episode. While nearly every episode fails somewhere within its 10 s, every bin's rate is
  near 1 and the starts stay uniform (the ``start/*`` training logs show it).
* ``FailureTimeSampler`` (``failure``): in the bin where the episode *failed*, as BeyondMimic
  does (mjlab ``tasks/tracking/mdp/commands.py``, ``_adaptive_sampling``: the bin of the
  current time step at termination; an EMA of the counts with ``adaptive_alpha`` per control
  step). The parts of clips where the policy falls draw the starts, whatever the overall
  failure rate.
* ``FailureHazardSampler`` (``hazard``, rgmt's variant): failures where they happen, divided by
  the time envs spent in the bin, so that drawing a bin more often does not by itself make it
  count more failures.

Everything is batched tensor code on the library's device.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from rgmt.motion.library import MotionLibrary


class UniformStartSampler:
    """(clip, frame) uniform over all frames of all clips."""

    def __init__(self, library: MotionLibrary):
        self.library = library

    def sample(self, n: int, generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
        return self.library.sample(n, generator=generator)

    def update(self, clip: Tensor, frame: Tensor, failed: Tensor) -> None:
        """Uniform sampling keeps no statistics."""

    def observe_step(self, start_clip: Tensor, start_frame: Tensor, clip: Tensor, frame: Tensor,
                     done: Tensor, terminated: Tensor) -> None:
        """Uniform sampling keeps no statistics (and reads nothing back from the device)."""

    def stats(self) -> dict[str, float]:
        return {}

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


class AdaptiveStartSampler:
    """Start bins drawn by smoothed per-bin failure rates (see module docstring)."""

    def __init__(
        self,
        library: MotionLibrary,
        bin_s: float = 1.0,
        uniform_ratio: float = 0.1,
        alpha: float = 0.001,
        kernel_size: int = 3,
        kernel_decay: float = 0.8,
    ):
        self.library = library
        self.uniform_ratio = float(uniform_ratio)
        self.alpha = float(alpha)
        dev = library.device
        self.bin_frames = max(1, int(round(bin_s * library.fps)))
        bins_per_clip = torch.div(library.clip_length + self.bin_frames - 1, self.bin_frames, rounding_mode="floor")
        self.bin_offset = torch.cumsum(bins_per_clip, 0) - bins_per_clip
        self.num_bins = int(bins_per_clip.sum())
        self.bin_clip = torch.repeat_interleave(torch.arange(library.num_clips, device=dev), bins_per_clip)
        self.bin_first = (torch.arange(self.num_bins, device=dev) - self.bin_offset[self.bin_clip]) * self.bin_frames
        self.bin_len = torch.minimum(library.clip_length[self.bin_clip] - self.bin_first, torch.tensor(self.bin_frames, device=dev))
        self.time_share = self.bin_len.float() / self.bin_len.sum()  # each bin's share of the library's frames
        self.failure_rate = torch.zeros(self.num_bins, device=dev)
        # episodes seen per bin: the EMA starts at 0, so a bin seen n times holds only
        # 1 - (1 - alpha)^n of its rate. Without dividing that out, a corpus of ~1,900 one-second
        # bins (each seen ~75 times in 1,200 iterations at alpha 0.001) weighs starts by how often
        # a bin was drawn before, not by how often it fails (mean rate 0.07 where ~0.9 failed).
        self.observations = torch.zeros(self.num_bins, device=dev)
        self.debiased = True  # False only for samplers restored from states saved before the correction
        # the kernel weights a failure in bin b onto bin b - k by kernel_decay^k (same clip only), as
        # (source bin, destination bin, weight) triples built once: one index_add per draw
        src, dst, weight = [], [], []
        for k in range(max(1, kernel_size)):
            w = kernel_decay**k
            s = torch.arange(k, self.num_bins, device=dev)
            same_clip = self.bin_clip[s] == self.bin_clip[s - k]
            src.append(s[same_clip])
            dst.append(s[same_clip] - k)
            weight.append(torch.full_like(s[same_clip], w, dtype=torch.float32))
        self._smooth_src, self._smooth_dst, self._smooth_w = torch.cat(src), torch.cat(dst), torch.cat(weight)

    def bin_of(self, clip: Tensor, frame: Tensor) -> Tensor:
        return self.bin_offset[clip] + torch.div(frame, self.bin_frames, rounding_mode="floor")

    def rates(self) -> Tensor:
        """Estimated failure rate of episodes starting in each bin; bins never seen get the mean."""
        if not self.debiased:
            return self.failure_rate
        seen = self.observations > 0
        weight = 1.0 - (1.0 - self.alpha) ** self.observations
        est = torch.where(seen, self.failure_rate / weight.clamp_min(1e-12), torch.zeros_like(self.failure_rate))
        fill = est.sum() / seen.sum().clamp_min(1)
        return torch.where(seen, est, fill)

    def probabilities(self) -> Tensor:
        """Probability of each bin as a start bin."""
        rate = self.rates()
        smoothed = torch.zeros_like(rate).index_add_(0, self._smooth_dst, self._smooth_w * rate[self._smooth_src])
        total = smoothed.sum()
        # no failures yet: the time shares (a where, not an if: no read-back from a GPU at each reset)
        fail_share = torch.where(total > 0, smoothed / total.clamp_min(1e-30), self.time_share)
        return self.uniform_ratio * self.time_share + (1.0 - self.uniform_ratio) * fail_share

    def sample(self, n: int, generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
        b = torch.multinomial(self.probabilities(), n, replacement=True, generator=generator)
        u = torch.rand(n, device=b.device, generator=generator)
        frame = self.bin_first[b] + (u * self.bin_len[b]).long().clamp_max(self.bin_len[b] - 1)
        return self.bin_clip[b], frame

    def observe_step(self, start_clip: Tensor, start_frame: Tensor, clip: Tensor, frame: Tensor,
                     done: Tensor, terminated: Tensor) -> None:
        """The env's call after every step (all envs): the episodes that ended, by their starts.
        Weighted by ``done`` rather than indexed with it, so a GPU step reads nothing back."""
        self.update(start_clip, start_frame, terminated, ended=done)

    def update(self, clip: Tensor, frame: Tensor, failed: Tensor, ended: Tensor | None = None) -> None:
        """Record finished episodes: their start (clip, frame) and whether they failed. With
        ``ended``, only the entries where it is true count (the others may hold anything)."""
        if clip.numel() == 0:
            return
        b = self.bin_of(clip, frame)
        counted = torch.ones_like(b, dtype=torch.bool) if ended is None else ended.reshape(b.shape)
        count = torch.zeros_like(self.failure_rate).index_add_(0, b, counted.float())
        fails = torch.zeros_like(self.failure_rate).index_add_(0, b, (failed.reshape(b.shape) & counted).float())
        seen = count > 0
        rate = torch.where(seen, fails / count.clamp_min(1), self.failure_rate)
        # EMA per observed bin; a bin seen k times in one batch moves k steps.
        step = 1.0 - (1.0 - self.alpha) ** count
        self.failure_rate = torch.where(seen, self.failure_rate + step * (rate - self.failure_rate), self.failure_rate)
        self.observations = self.observations + count

    def stats(self) -> dict[str, float]:
        """For the training logs, whether the sampler adapts at all: the normalised entropy of the
        start distribution relative to uniform over time (1), the estimated failure rate (time-weighted), the
        share of starts drawn from the tenth of the bins that fail most, and the episodes recorded
        per bin. With ``alpha`` the rates remember about 1/alpha episodes per bin, so on a large
        corpus a small alpha keeps the rates of the early, always-failing policy for the whole run."""
        return {**self._concentration(),
                "start/failure_rate": float((self.rates() * self.time_share).sum()),
                "start/episodes_per_bin": float(self.observations.mean())}

    def _concentration(self) -> dict[str, float]:
        """How far the start distribution is from uniform over time (every adaptive sampler logs these)."""
        rate, p = self.rates(), self.probabilities()
        hardest = torch.argsort(rate, descending=True)[: max(1, self.num_bins // 10)]
        return {"start/entropy": entropy_of(p) / entropy_of(self.time_share), "start/hardest_tenth_share": float(p[hardest].sum())}

    def state_dict(self) -> dict:
        return {"failure_rate": self.failure_rate.clone(), "observations": self.observations.clone()}

    def load_state_dict(self, state: dict) -> None:
        self.failure_rate = state["failure_rate"].to(self.failure_rate.device)
        # a state saved before the start-up correction resumes as it was trained (exact resume)
        self.debiased = "observations" in state
        if self.debiased:
            self.observations = state["observations"].to(self.failure_rate.device)


class FailureTimeSampler(AdaptiveStartSampler):
    """Start bins drawn by where episodes fail (BeyondMimic's attribution; see module docstring).

    ``failure_rate`` holds, per bin, an EMA over control steps of the failures counted there (the
    expected failures per step, up to the EMA's start-up factor, which is the same for every bin
    and cancels in the probabilities). ``alpha`` is per step of the whole batch, so the counts
    remember about ``1/alpha`` steps of ``num_envs`` episodes each: BeyondMimic's 0.001 with 4,096
    envs remembers about 16 times the failures it does with 256.
    """

    def rates(self) -> Tensor:
        return self.failure_rate

    def observe_step(self, start_clip: Tensor, start_frame: Tensor, clip: Tensor, frame: Tensor,
                     done: Tensor, terminated: Tensor) -> None:
        """Count the envs that failed this step in the bin of the frame they failed at (no host sync)."""
        self.update(clip, frame, terminated)

    def update(self, clip: Tensor, frame: Tensor, failed: Tensor) -> None:
        """One control step: ``failed[i]`` whether env ``i`` failed at ``(clip[i], frame[i])``."""
        self._record(self.bin_of(clip, frame.clamp_max(self.library.clip_length[clip] - 1)), failed)

    def _record(self, b: Tensor, failed: Tensor) -> None:
        fails = torch.zeros_like(self.failure_rate).index_add_(0, b, failed.float())
        self.failure_rate.mul_(1.0 - self.alpha).add_(fails, alpha=self.alpha)
        self.observations = self.observations + fails

    def stats(self) -> dict[str, float]:
        """Entropy and hardest-tenth share as for the start sampler; ``start/failures_per_step`` is
        the EMA of failures per control step over the batch (no per-episode rate exists here), and
        ``start/failures_per_bin`` the failures counted per bin since the run began."""
        return {**self._concentration(),
                "start/failures_per_step": float(self.failure_rate.sum()),
                "start/failures_per_bin": float(self.observations.mean())}


class FailureHazardSampler(FailureTimeSampler):
    """Start bins drawn by the failure *hazard* of each bin: failures counted where they happen
    (as ``FailureTimeSampler``), divided by the control steps envs spent in that bin.

    Counts alone grow with how often a bin is reached, and a bin is reached more often when starts
    are drawn in or just before it. Episodes that fail in their first second (start noise; most
    episodes early in a corpus run) then raise their own start bin, which draws more starts: a
    rich-get-richer loop that can single out a clip over its own mirror image. The hazard is the
    failure rate per step spent there, so a bin drawn twice as often counts twice the failures over
    twice the time. Bins no env has visited yet get the mean hazard. Not BeyondMimic's; rgmt's
    variant (``env.reset.adaptive_attribution hazard``).
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.time_spent = torch.zeros_like(self.failure_rate)  # EMA of env-steps per bin, per step

    def rates(self) -> Tensor:
        seen = self.time_spent > 0
        est = torch.where(seen, self.failure_rate / self.time_spent.clamp_min(1e-12), torch.zeros_like(self.failure_rate))
        fill = est.sum() / seen.sum().clamp_min(1)
        return torch.where(seen, est, fill)

    def _record(self, b: Tensor, failed: Tensor) -> None:
        """Every env of the step counts a step spent in its bin ``b``; the failed ones also fail there."""
        visits = torch.zeros_like(self.time_spent).index_add_(0, b, torch.ones_like(failed, dtype=self.time_spent.dtype))
        self.time_spent.mul_(1.0 - self.alpha).add_(visits, alpha=self.alpha)
        super()._record(b, failed)

    def state_dict(self) -> dict:
        return {**super().state_dict(), "time_spent": self.time_spent.clone()}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.time_spent = state["time_spent"].to(self.failure_rate.device)


def make_start_sampler(library: MotionLibrary, reset) -> UniformStartSampler | AdaptiveStartSampler:
    """The sampler ``ResetConfig`` asks for (``adaptive_sampling``, ``adaptive_attribution``)."""
    if not reset.adaptive_sampling:
        return UniformStartSampler(library)
    kinds = {"start": AdaptiveStartSampler, "failure": FailureTimeSampler, "hazard": FailureHazardSampler}
    if reset.adaptive_attribution not in kinds:
        raise ValueError(f"env.reset.adaptive_attribution must be one of {sorted(kinds)}, not {reset.adaptive_attribution!r}")
    return kinds[reset.adaptive_attribution](library, reset.adaptive_bin_s, reset.adaptive_uniform_ratio, reset.adaptive_alpha,
                                             reset.adaptive_kernel, reset.adaptive_kernel_decay)


def entropy_of(probs: Tensor) -> float:
    """Normalised entropy in [0, 1] (1 = uniform); handy to log how peaked adaptive sampling is."""
    p = probs[probs > 0]
    return float(-(p * p.log()).sum() / math.log(max(2, probs.numel())))
