"""The PPO trainer: TorchRL's Collector, GAE and ClipPPOLoss around rgmt's env and modules.

Read top to bottom: ``Trainer.__init__`` builds everything from a :class:`TrainConfig`,
``Trainer.train`` runs the loop (collect → GAE → epochs of minibatch updates with the adaptive KL
learning rate → normaliser update → curriculum → log → checkpoint) and finishes with a plot and a
comparison against the zero-residual policy.

Exact resume: a checkpoint is written at an iteration boundary and every episode is restarted
right after it from seeds derived from (run seed, iteration). A resumed run restores weights,
optimiser, schedules and RNG states and restarts episodes the same way, so its next iteration is
the uninterrupted run's next iteration.
"""

from __future__ import annotations

import json
import time
from datetime import datetime
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from tqdm.auto import tqdm

from rgmt.envs.tracking_env import REWARD_TERMS, make_library
from rgmt.modules import make_actor_critic, parameter_counts, update_normalizers
from rgmt.objectives import AdaptiveKLSchedule, AssistForceCurriculum, make_ppo_loss
from rgmt.training.checkpoint import load_checkpoint, rng_state, save_checkpoint, set_rng_state
from rgmt.training.config import TrainConfig
from rgmt.training.environment import make_env
from rgmt.training.logging import History, make_logger, plot_learning_curves
from rgmt.transforms import seed_transforms


def default_run_dir(name: str) -> Path:
    return Path("runs") / f"{name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}"


class Trainer:
    def __init__(self, cfg: TrainConfig, resume: str | Path | None = None, quiet: bool = False):
        ckpt = load_checkpoint(resume) if resume else None
        if ckpt is not None:
            cfg = TrainConfig.from_dict(ckpt["config"])  # the run continues with its own config
        self.cfg = cfg
        self.quiet = quiet
        run = cfg.run
        if run.torch_threads > 0:
            torch.set_num_threads(run.torch_threads)
        torch.manual_seed(run.seed)
        self.device = torch.device(run.device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise RuntimeError("--device cuda was requested but torch sees no CUDA device")
        self.run_dir = Path(run.run_dir) if run.run_dir else default_run_dir(run.name)
        run.run_dir = str(self.run_dir)
        (self.run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
        (self.run_dir / "config.json").write_text(cfg.to_json())

        # --- data, env, model, objective
        self.library = make_library(list(run.motions) or None, self.device)
        self.env = make_env(self.library, run.num_envs, cfg.env, cfg.transforms, device=str(self.device), seed=run.seed)
        self.actor, self.critic = make_actor_critic(
            self.env.observation_spec, self.env.action_spec,
            history_encoder=cfg.arch.history_encoder, command_encoder=cfg.arch.command_encoder, config=cfg.model,
        )
        self.actor.to(self.device)
        self.critic.to(self.device)
        self.loss, self.gae = make_ppo_loss(self.actor, self.critic, cfg.ppo)
        self.params = list(self.loss.parameters())
        self.optimizer = torch.optim.Adam(self.params, lr=cfg.ppo.lr)
        self.lr_schedule = AdaptiveKLSchedule(self.optimizer, cfg.ppo)
        self.curriculum = AssistForceCurriculum(cfg.curriculum)
        self.frames_per_batch = run.num_envs * cfg.ppo.steps_per_env
        self.collector = Collector(self.env, self.actor, frames_per_batch=self.frames_per_batch, total_frames=-1,
                                   device=self.device, auto_register_policy_transforms=False)
        self.history = History()
        self.iteration = 0
        self.logger = make_logger(run.logger, self.run_dir, self.run_dir.name, run.wandb_project, run.wandb_mode)
        if ckpt is not None:
            self._load_state(ckpt)
            set_rng_state(ckpt["rng"])  # after construction, which consumed random numbers
            self._restart_episodes(self.iteration)

    # ------------------------------------------------------------------ state
    @property
    def base_env(self):
        return self.env.base_env

    def _restart_episodes(self, iteration: int) -> None:
        seed = self.cfg.run.seed * 1_000_003 + iteration
        self.base_env.set_seed(seed)
        seed_transforms(self.env.transform, seed)
        self.collector.reset()

    def state_dict(self) -> dict:
        return {
            "iteration": self.iteration,
            "config": self.cfg.to_dict(),
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "lr_schedule": self.lr_schedule.state_dict(),
            "curriculum": self.curriculum.state_dict(),
            "sampler": self.base_env.sampler.state_dict(),
            "history": self.history.state_dict(),
            "rng": rng_state(),
            "parameter_counts": parameter_counts(self.actor, self.critic),
        }

    def _load_state(self, ckpt: dict) -> None:
        self.iteration = int(ckpt["iteration"])
        self.actor.load_state_dict(ckpt["actor"])
        self.critic.load_state_dict(ckpt["critic"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.lr_schedule.load_state_dict(ckpt["lr_schedule"])
        self.curriculum.load_state_dict(ckpt["curriculum"])
        self.base_env.sampler.load_state_dict(ckpt["sampler"])
        self.history.load_state_dict(ckpt["history"])

    def save(self, name: str | None = None) -> Path:
        path = self.run_dir / "checkpoints" / (name or f"iter_{self.iteration:06d}.pt")
        save_checkpoint(path, self.state_dict())
        save_checkpoint(self.run_dir / "checkpoints" / "last.pt", self.state_dict())
        return path

    # ------------------------------------------------------------------ one iteration
    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """GAE, then epochs × minibatches of clipped PPO steps; returns the learning scalars."""
        ppo = self.cfg.ppo
        with torch.no_grad():
            self.gae(batch)
        flat = batch.reshape(-1)
        mb_size = max(1, flat.numel() // ppo.minibatches)
        sums: dict[str, torch.Tensor] = {}
        count = 0
        zero = torch.zeros((), device=flat.device)
        for _ in range(ppo.epochs):
            perm = torch.randperm(flat.numel(), device=flat.device)
            for j in range(ppo.minibatches):
                mb = flat[perm[j * mb_size : (j + 1) * mb_size]]
                out = self.loss(mb)
                kl = out["kl"]  # collecting vs current policy, before this minibatch's step
                if ppo.adaptive_lr:
                    self.lr_schedule.step(kl)  # sets the lr of the step below
                total = out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", zero)
                self.optimizer.zero_grad(set_to_none=True)
                total.backward()
                grad_norm = torch.nn.utils.clip_grad_norm_(self.params, ppo.max_grad_norm)
                self.optimizer.step()
                stats = {
                    "loss/objective": out["loss_objective"], "loss/critic": out["loss_critic"],
                    "loss/entropy": out.get("loss_entropy", zero), "policy/entropy": out.get("entropy", zero),
                    "ppo/clip_fraction": out.get("clip_fraction", zero), "ppo/grad_norm": grad_norm, "ppo/kl": kl,
                }
                for k, v in stats.items():  # summed as tensors: no host sync per minibatch for the logs
                    sums[k] = sums.get(k, zero) + v.detach()
                count += 1
        update_normalizers(self.actor, self.critic, tensordict=flat)
        out = {k: float(v) / count for k, v in sums.items()}
        out["ppo/lr"] = self.lr_schedule.lr
        return out

    @staticmethod
    def rollout_stats(batch: TensorDictBase) -> dict[str, float]:
        nxt = batch["next"]
        info = nxt["info"]
        done = nxt["done"].squeeze(-1)
        stats = {"train/reward": float(nxt["reward"].mean())}
        for k in REWARD_TERMS:
            stats[f"reward/{k}"] = float(info[k].float().mean())
        if done.any():
            stats["train/episode_length"] = float(nxt["step_count"].squeeze(-1)[done].float().mean())
            stats["train/success"] = float((~nxt["terminated"].squeeze(-1)[done]).float().mean())
        rec_ok, rec_fail = float(info["recovery_success"].sum()), float(info["recovery_failure"].sum())
        if rec_ok + rec_fail > 0:
            stats["recovery/success_rate"] = rec_ok / (rec_ok + rec_fail)
        stats["recovery/share"] = float(batch["is_recovery"].float().mean())
        stats["recovery/assist_force"] = float(info["assist_force"].mean())
        stats["train/unstable"] = float(info["unstable"].float().sum())
        stats["train/fell"] = float(info["fell"].float().mean())
        stats["policy/std"] = float(batch["scale"].mean())
        return stats

    # ------------------------------------------------------------------ loop
    def train(self) -> dict:
        cfg = self.cfg
        total = cfg.run.iterations
        counts = parameter_counts(self.actor, self.critic)
        self._print(f"rgmt training → {self.run_dir}\n  {self.library}\n  {self.cfg.run.num_envs} envs × {cfg.ppo.steps_per_env} steps"
                    f" per iteration, {total} iterations, device {self.device}\n  parameters: {counts}")
        bar = tqdm(total=total, initial=self.iteration, desc="train", unit="it", disable=not cfg.run.progress or self.quiet)
        collector_iter = iter(self.collector)
        interrupted = False
        try:
            while self.iteration < total:
                scalars = self.curriculum.update(self.iteration / max(1, total), self.base_env)
                t0 = time.perf_counter()
                batch = next(collector_iter)
                t1 = time.perf_counter()
                scalars.update(self.rollout_stats(batch))
                scalars.update(self.update(batch))
                t2 = time.perf_counter()
                scalars["perf/env_steps_per_s"] = batch.numel() / (t1 - t0)
                scalars["perf/iteration_s"] = t2 - t0
                scalars["perf/learn_s"] = t2 - t1
                self.iteration += 1
                self._log(scalars)
                bar.update(1)
                bar.set_postfix(reward=f"{scalars['train/reward']:.4f}", ep_len=f"{self.history.last('train/episode_length'):.0f}",
                                sps=f"{scalars['perf/env_steps_per_s']:.0f}")
                if self.iteration % cfg.run.checkpoint_every == 0 and self.iteration < total:
                    self.save()
                    self._restart_episodes(self.iteration)
        except KeyboardInterrupt:
            interrupted = True
            self._print("\ninterrupted: writing a final checkpoint")
        finally:
            bar.close()
        path = self.save()
        self.history.save(self.run_dir / "history.json")
        plot = plot_learning_curves(self.history, self.run_dir / "learning_curves.png")
        summary = {"checkpoint": str(path), "iterations": self.iteration, "interrupted": interrupted,
                   "learning_curves": str(plot) if plot else None}
        if cfg.run.evaluate and not interrupted:
            summary["evaluation"] = self.final_evaluation()
        (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        self.collector.shutdown()
        return summary

    def _log(self, scalars: dict[str, float]) -> None:
        self.history.add(self.iteration, scalars)
        if self.logger is not None:
            for k, v in scalars.items():
                self.logger.log_scalar(k, v, step=self.iteration)

    def _print(self, text: str) -> None:
        if not self.quiet:
            print(text, flush=True)

    # ------------------------------------------------------------------ end of run
    def final_evaluation(self) -> dict:
        """Trained policy vs zero-residual PD tracking on the training clips (success, MPJPE)."""
        from rgmt.evaluation import EvaluationConfig, ZeroResidualPolicy, evaluate  # evaluation builds on training's make_env

        r = self.cfg.run
        ecfg = EvaluationConfig(segment_s=r.eval_segment_s, seeds=tuple(range(max(1, r.eval_seeds))),
                                max_segments_per_clip=r.eval_max_segments_per_clip or None)
        kw = dict(library=self.library, env_config=self.cfg.env, transforms_config=self.cfg.transforms,
                  config=ecfg, device=str(self.device))
        self.actor.eval()
        trained = evaluate(self.actor, **kw)
        zero = evaluate(ZeroResidualPolicy(), **kw)
        self.actor.train()
        text = trained.table(f"trained policy (iteration {self.iteration})") + "\n\n" + zero.table("zero-residual policy (a = 0)")
        lines = [f"{'clip':<36} {'success trained/zero':>22} {'MPJPE trained/zero (mm)':>26}"]
        for a, b in zip(trained.per_clip + [dict(trained.aggregate, clip="ALL")], zero.per_clip + [dict(zero.aggregate, clip="ALL")]):
            lines.append(f"{a['clip'][:36]:<36} {100 * a['success']:>10.1f}% / {100 * b['success']:>5.1f}% {a['mpjpe_mm']:>14.1f} / {b['mpjpe_mm']:>7.1f}")
        text += "\n\ncomparison\n" + "\n".join(lines)
        self._print("\n" + text)
        (self.run_dir / "evaluation.txt").write_text(text + "\n")
        result = {"trained": trained.to_dict(), "zero_residual": zero.to_dict()}
        (self.run_dir / "evaluation.json").write_text(json.dumps(result, indent=2))
        return result
