"""PPO for the asymmetric tracker: torchrl's ClipPPOLoss and GAE, wired, plus the adaptive KL
learning-rate schedule that torchrl does not provide.

The schedule needs the exact KL between the collecting policy and the current one before each
minibatch step. :class:`TrackingPPOLoss` reads it off the distribution the loss's own forward pass
builds, instead of a second actor pass over the minibatch (measured: that pass was 25-29 % of the
update's time with the cpu preset, ``benchmarks/update_profile.py``).

GAE runs before the loss (DESIGN.md): ``ClipPPOLoss.in_keys`` omit the critic's ``("next", key)``
inputs, so an asymmetric critic reading privileged keys would silently miss them inside the loss.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from rgmt import keys
from rgmt.objectives.curriculum import linear_ramp


@dataclass
class PPOConfig:
    """BeyondMimic's PPO settings (rsl_rl defaults for the G1 tracking task)."""

    steps_per_env: int = 24  # rollout length per env per iteration
    epochs: int = 5
    minibatches: int = 4
    lr: float = 1e-3
    gamma: float = 0.99
    lmbda: float = 0.95
    clip_epsilon: float = 0.2
    value_clip: float = 0.2  # clipped value loss (same epsilon as the policy)
    entropy_coeff: float = 0.005
    value_coeff: float = 1.0
    max_grad_norm: float = 1.0
    normalize_advantage: bool = True
    # adaptive learning rate on the measured KL (rsl_rl's "adaptive" schedule)
    adaptive_lr: bool = True
    target_kl: float = 0.01
    # Optional: the KL target moves linearly from target_kl to target_kl_end between this share of
    # training and its end (smaller steps at the end leave a settled policy to evaluate). None = off.
    target_kl_end: float | None = None
    target_kl_anneal_start: float = 0.75
    lr_factor: float = 1.5
    min_lr: float = 1e-5
    max_lr: float = 1e-2
    # Fine-tuning an actor-only checkpoint (a release keeps no critic): the first N iterations train
    # only the fresh critic, at critic_warmup_lr, so the actor's first updates follow a fitted value
    # rather than a random one. The actor, its lr schedule and its Adam moments wait until then.
    critic_warmup_iterations: int = 0
    critic_warmup_lr: float = 1e-3

    def to_dict(self) -> dict:
        return asdict(self)


class TrackingPPOLoss(ClipPPOLoss):
    """``ClipPPOLoss`` that also returns ``"kl"``: the exact KL(collecting ‖ current) of the
    diagonal Gaussian policy on the minibatch, from the distribution its forward pass built
    (detached; ``loc``/``scale`` of the collecting policy are read from the minibatch)."""

    def _log_weight(self, tensordict: TensorDictBase, adv_shape: torch.Size):
        old_loc, old_scale = tensordict.get("loc"), tensordict.get("scale")  # before the actor overwrites them
        log_weight, dist, kl_approx, log_is_weight = super()._log_weight(tensordict, adv_shape=adv_shape)
        self._last_kl = gaussian_kl(old_loc, old_scale, dist.mean.detach(), dist.stddev.detach())
        return log_weight, dist, kl_approx, log_is_weight

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = super().forward(tensordict)
        out.set("kl", self._last_kl)
        del self._last_kl
        return out


def make_ppo_loss(actor: nn.Module, critic: nn.Module, cfg: PPOConfig) -> tuple[ClipPPOLoss, GAE]:
    """ClipPPOLoss (clipped value loss, entropy bonus, advantage normalisation, exact KL) and its GAE."""
    loss = TrackingPPOLoss(
        actor_network=actor,
        critic_network=critic,
        clip_epsilon=cfg.clip_epsilon,
        entropy_bonus=cfg.entropy_coeff > 0,
        entropy_coeff=cfg.entropy_coeff,
        critic_coeff=cfg.value_coeff,
        loss_critic_type="l2",
        normalize_advantage=cfg.normalize_advantage,
        clip_value=cfg.value_clip if cfg.value_clip > 0 else None,
    )
    loss.set_keys(value=keys.STATE_VALUE)
    gae = GAE(gamma=cfg.gamma, lmbda=cfg.lmbda, value_network=critic, average_gae=False)
    gae.set_keys(value=keys.STATE_VALUE)
    return loss, gae


def gaussian_kl(old_loc, old_scale, new_loc, new_scale) -> torch.Tensor:
    """KL(old ‖ new) of diagonal Gaussians, summed over action dims, mean over the batch."""
    kl = (
        torch.log(new_scale / old_scale)
        + (old_scale.square() + (old_loc - new_loc).square()) / (2.0 * new_scale.square())
        - 0.5
    )
    return kl.sum(-1).mean()


class AdaptiveKLSchedule:
    """lr ÷ factor when KL > 2·target, lr × factor when KL < target / 2 (rsl_rl's rule)."""

    def __init__(self, optimizer: torch.optim.Optimizer, cfg: PPOConfig):
        self.optimizer = optimizer
        self.cfg = cfg
        self.lr = cfg.lr
        self.target_kl = cfg.target_kl

    def set_progress(self, progress: float) -> float:
        """The KL target at this share of training (``PPOConfig.target_kl_end``); returns it."""
        c = self.cfg
        if c.target_kl_end is None:
            self.target_kl = c.target_kl
        else:
            t = linear_ramp(progress, c.target_kl_anneal_start, 1.0)
            self.target_kl = c.target_kl + t * (c.target_kl_end - c.target_kl)
        return self.target_kl

    def step(self, kl: float | torch.Tensor) -> float:
        c = self.cfg
        kl = float(kl)
        if kl > 2.0 * self.target_kl:
            self.lr = max(c.min_lr, self.lr / c.lr_factor)
        elif 0.0 < kl < 0.5 * self.target_kl:
            self.lr = min(c.max_lr, self.lr * c.lr_factor)
        for group in self.optimizer.param_groups:
            group["lr"] = self.lr
        return self.lr

    def state_dict(self) -> dict:
        return {"lr": self.lr}

    def load_state_dict(self, state: dict) -> None:
        self.lr = float(state["lr"])
        for group in self.optimizer.param_groups:
            group["lr"] = self.lr


@torch.no_grad()
def measure_kl(actor: nn.Module, batch: TensorDictBase, max_samples: int) -> float:
    """Exact KL between the collecting policy (``loc``/``scale`` stored in ``batch``) and ``actor``."""
    sub = batch[:max_samples] if batch.numel() > max_samples else batch
    old_loc, old_scale = sub.get("loc"), sub.get("scale")
    new = actor.get_dist(sub.clone(False))
    return float(gaussian_kl(old_loc, old_scale, new.mean, new.stddev))
