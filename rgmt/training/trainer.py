"""The PPO trainer: TorchRL's Collector, GAE and ClipPPOLoss around rgmt's env and modules.

Read top to bottom: ``Trainer.__init__`` builds everything from a :class:`TrainConfig`,
``Trainer.train`` runs the loop (collect → GAE → epochs of minibatch updates with the adaptive KL
learning rate → normaliser update → curriculum → log → checkpoint) and finishes with a plot and a
comparison against the zero-residual policy.

Exact resume: a checkpoint is written at an iteration boundary and every episode is restarted
right after it from seeds derived from (run seed, iteration). A resumed run restores weights,
optimiser, schedules and RNG states and restarts episodes the same way, so its next iteration is
the uninterrupted run's next iteration.

Under torchrun every rank runs this same trainer on its own envs (seed + rank) and the
collectives of :mod:`rgmt.training.distributed` keep one learner state; rank 0 alone logs,
writes the run folder and checkpoints (with every rank's RNG and sampler state) and evaluates.
SIGTERM and Ctrl-C stop the run at the end of the current iteration with a checkpoint.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from tqdm.auto import tqdm

from rgmt.envs.tracking_env import REWARD_TERMS, make_library
from rgmt.errors import FlagValueError, require_file
from rgmt.modules import make_actor_critic, parameter_counts, update_normalizers
from rgmt.motion.preprocess import check_motion_sources
from rgmt.objectives import AdaptiveKLSchedule, FallRecoveryCurriculum, make_ppo_loss
from rgmt.policy import policy_interface
from rgmt.training.checkpoint import load_checkpoint, pretraining_record, rng_state, save_checkpoint, set_rng_state
from rgmt.training.config import TrainConfig, amendment, apply_resume_overrides
from rgmt.training.distributed import StopRequest
from rgmt.training.distributed import setup as setup_distributed
from rgmt.training.environment import make_env
from rgmt.training.logging import History, make_logger, plot_learning_curves
from rgmt.training.placement import CrossDevicePolicy, resolve_placement, to_learner
from rgmt.paths import new_run_dir
from rgmt.training.runlock import run_lock
from rgmt.transforms import seed_transforms


class Trainer:
    """One training run: the env, transforms and actor-critic a :class:`TrainConfig` describes, a
    torchrl ``Collector``, GAE and PPO, with checkpoints, logging and a final evaluation in the run
    folder. ``Trainer(cfg).train()`` runs it; ``resume=CHECKPOINT`` continues a run exactly."""

    def __init__(self, cfg: TrainConfig, resume: str | Path | None = None, quiet: bool = False, run_dir: str | Path | None = None,
                 overrides: dict | None = None):
        ckpt = load_checkpoint(resume) if resume else None
        if ckpt is not None and not {"critic", "optimizer", "rng"} <= set(ckpt):
            raise FlagValueError(f"{resume}: holds no training state (critic, optimiser, RNG); a released or averaged "
                                 "policy (recipes/release.py, recipes/average_checkpoints.py) is for evaluation, play, export "
                                 "and --run.init_from, and cannot be resumed")
        self._schedule_note = ""
        self.amendments: list[dict] = []
        if ckpt is not None:
            cfg = TrainConfig.from_dict(ckpt["config"])  # the run continues with its own config...
            saved_iterations = cfg.run.iterations
            changes = amendment(cfg, overrides or {})
            apply_resume_overrides(cfg, overrides or {})  # ...run longer or log differently (config.RESUMABLE_FIELDS)
            # ...or, with --amend, learn differently from here on: on the record with its iteration
            self.amendments = list(ckpt.get("amendments", []))
            if changes:
                self.amendments.append({"iteration": int(ckpt["iteration"]), "changes": changes})
                self._schedule_note += "  amended at iteration {}: {}".format(
                    int(ckpt["iteration"]), ", ".join(f"--{p} {a} -> {b}" for p, (a, b) in changes.items()))
            if cfg.run.iterations != saved_iterations:
                self._schedule_note += ("\n" if self._schedule_note else "") + (f"  note: --run.iterations {saved_iterations} -> {cfg.run.iterations} stretches the "
                                       f"schedules (fall-recovery assist, recovery ramp, KL anneal) over the new length from "
                                       f"here on; --run.stop_at ends a run early and keeps them")
        if run_dir:
            cfg.run.run_dir = str(run_dir)  # e.g. resume into another folder
        self.cfg = cfg
        run = cfg.run
        if run.stop_at < 0:
            raise FlagValueError(f"--run.stop_at must be >= 0 (0: run to --run.iterations), got {run.stop_at}")
        # every file the run reads exists, before its folder is made or anything is built
        check_motion_sources(list(run.motions))
        if run.init_from and ckpt is None:
            require_file(run.init_from, "--run.init_from checkpoint")
        if run.torch_threads > 0:
            torch.set_num_threads(run.torch_threads)
        self.dist = setup_distributed(run.device.split(":")[0], run.dist_timeout_s)
        self.quiet = quiet or not self.dist.is_main
        if ckpt is not None and int(ckpt.get("world_size", 1)) != self.dist.world_size:
            raise FlagValueError(f"{resume}: the run was saved by {ckpt.get('world_size', 1)} process(es) and resumes with "
                                 f"{self.dist.world_size}; resume with the same torchrun --nproc_per_node x --nnodes")
        torch.manual_seed(run.seed + self.dist.rank)
        self.placement = resolve_placement(run.device, run.env_device, self.dist.local_rank, self.dist.world_size)
        self.device, self.env_device = self.placement.learner, self.placement.env
        self.run_dir = Path(self.dist.broadcast(run.run_dir or str(new_run_dir(run.name))))
        run.run_dir = str(self.run_dir)

        # --- data, env, model, objective
        self.library = make_library(list(run.motions) or None, self.env_device, mirror=run.mirror_motions)
        if self.dist.is_main:  # after the motions are read: a malformed file leaves no run folder behind
            (self.run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
            (self.run_dir / "config.json").write_text(json.dumps({**cfg.to_dict(), "world_size": self.dist.world_size}, indent=2))
        self.env = make_env(self.library, run.num_envs, cfg.env, cfg.transforms, device=str(self.env_device), seed=run.seed + self.dist.rank)
        self.actor, self.critic = make_actor_critic(
            self.env.observation_spec, self.env.action_spec,
            history_encoder=cfg.arch.history_encoder, command_encoder=cfg.arch.command_encoder, config=cfg.model,
        )
        self.actor.to(self.device)
        self.critic.to(self.device)
        self.pretraining = ckpt.get("pretraining") if ckpt is not None else None
        src = None
        if run.init_from and ckpt is None:
            src = load_checkpoint(run.init_from)
            self.pretraining = self._init_weights(run.init_from, src)
        self.loss, self.gae = make_ppo_loss(self.actor, self.critic, cfg.ppo)
        self.params = list(self.loss.parameters())
        self.optimizer = torch.optim.Adam(self.params, lr=cfg.ppo.lr)
        self.lr_schedule = AdaptiveKLSchedule(self.optimizer, cfg.ppo)
        if src is not None and run.init_optimizer:
            self._init_optimizer(run.init_from, src)
        self.curriculum = FallRecoveryCurriculum(cfg.curriculum)
        self.frames_per_batch = run.num_envs * cfg.ppo.steps_per_env
        devices = (dict(env_device=self.env_device, storing_device=self.env_device) if self.placement.split
                   else dict(device=self.device))  # split: CrossDevicePolicy moves the policy's keys, to_learner the batch
        self.collector = Collector(self.env, self.policy_on_env_device(), frames_per_batch=self.frames_per_batch, total_frames=-1,
                                   auto_register_policy_transforms=False, **devices)
        self.history = History()
        self.iteration = 0
        self.logger = make_logger(run.logger, self.run_dir, self.run_dir.name, run.wandb_project, run.wandb_mode) if self.dist.is_main else None
        if ckpt is not None:
            self._load_state(ckpt)
            set_rng_state(self._own_state(ckpt)["rng"])  # after construction, which consumed random numbers
            self._restart_episodes(self.iteration)
        self.dist.broadcast_modules(self.actor, self.critic)  # one learner state on every rank

    # ------------------------------------------------------------------ state
    @property
    def base_env(self):
        return self.env.base_env

    def policy_on_env_device(self):
        """The actor as the env calls it: itself, or behind one copy each way when the learner sits elsewhere."""
        return CrossDevicePolicy(self.actor, self.device) if self.placement.split else self.actor

    def _own_state(self, ckpt: dict) -> dict:
        """This rank's RNG and sampler state in a checkpoint (rank 0's at the top level)."""
        return ckpt["ranks"][self.dist.rank] if "ranks" in ckpt else ckpt

    def _init_weights(self, path: str, src: dict) -> dict:
        """Fine-tuning (``run.init_from``): the actor's and critic's weights from another checkpoint."""
        if "actor" not in src or "config" not in src:
            raise FlagValueError(f"--run.init_from {path}: not an rgmt checkpoint (it has no actor or config)")
        mine, theirs = self.cfg.to_dict(), src["config"]
        diff = [f"{sec}.{k}: {theirs.get(sec, {}).get(k)!r} there, {v!r} here" for sec in ("arch", "model")
                for k, v in mine[sec].items() if _plain(theirs.get(sec, {}).get(k)) != _plain(v)]
        if diff:
            raise FlagValueError(f"--run.init_from {path}: the network differs from this run's, so its weights do not fit: " + "; ".join(diff))
        try:
            self.actor.load_state_dict(src["actor"])
            if "critic" in src:
                self.critic.load_state_dict(src["critic"])
        except RuntimeError as err:  # e.g. another observation layout (transforms.ref_root_orientation)
            raise FlagValueError(f"--run.init_from {path}: its weights do not fit this run's network ({err})") from None
        return pretraining_record(path, src)

    def _init_optimizer(self, path: str, src: dict) -> None:
        """``run.init_optimizer``: the optimiser's moments and the adaptive lr of ``path`` (a training checkpoint)."""
        if "optimizer" not in src or "lr_schedule" not in src:
            raise FlagValueError(f"--run.init_optimizer: {path} holds no optimiser state (an averaged checkpoint or a "
                                 "release keeps only weights); leave --run.init_optimizer false")
        try:
            self.optimizer.load_state_dict(src["optimizer"])
        except ValueError as err:
            raise FlagValueError(f"--run.init_optimizer: the optimiser state of {path} does not fit this run's ({err})") from None
        self.lr_schedule.load_state_dict(src["lr_schedule"])

    def _restart_episodes(self, iteration: int) -> None:
        seed = (self.cfg.run.seed + self.dist.rank) * 1_000_003 + iteration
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
            "world_size": self.dist.world_size,
            "pretraining": self.pretraining,
            "amendments": self.amendments,  # --resume --amend: [{"iteration", "changes": {flag: [old, new]}}]
            # what rgmt.load_policy rebuilds the actor from without an env
            "interface": policy_interface(self.actor, self.env.observation_spec, self.base_env.step_dt,
                                          self.base_env.action_scale.tolist(), self.base_env.default_joint_pos.tolist()),
        }

    def _load_state(self, ckpt: dict) -> None:
        self.iteration = int(ckpt["iteration"])
        self.actor.load_state_dict(ckpt["actor"])
        self.critic.load_state_dict(ckpt["critic"])
        self.optimizer.load_state_dict(ckpt["optimizer"])
        self.lr_schedule.load_state_dict(ckpt["lr_schedule"])
        self.curriculum.load_state_dict(ckpt["curriculum"])
        self.base_env.sampler.load_state_dict(self._own_state(ckpt)["sampler"])
        self.history.load_state_dict(ckpt["history"])

    def save(self, name: str | None = None) -> Path:
        """Every rank calls it (it gathers each rank's RNG and sampler state); rank 0 writes."""
        path = self.run_dir / "checkpoints" / (name or f"iter_{self.iteration:06d}.pt")
        ranks = self.dist.all_gather({"rng": rng_state(), "sampler": self.base_env.sampler.state_dict()})
        if not self.dist.is_main:
            return path
        state = self.state_dict()
        if self.dist.enabled:
            state["ranks"] = ranks
        save_checkpoint(path, state)
        save_checkpoint(self.run_dir / "checkpoints" / "last.pt", state)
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
        warmup = self.iteration < ppo.critic_warmup_iterations  # the critic alone learns (ppo.critic_warmup_iterations)
        if warmup or not ppo.adaptive_lr:
            for group in self.optimizer.param_groups:
                group["lr"] = ppo.critic_warmup_lr if warmup else self.lr_schedule.lr
        for _ in range(ppo.epochs):
            perm = torch.randperm(flat.numel(), device=flat.device)
            for j in range(ppo.minibatches):
                mb = flat[perm[j * mb_size : (j + 1) * mb_size]]
                out = self.loss(mb)
                kl = self.dist.mean(out["kl"])  # collecting vs current policy, before this minibatch's step (mean over ranks)
                if warmup:  # no actor gradient: Adam leaves the actor's weights and moments as they are
                    total = out["loss_critic"]
                else:
                    if ppo.adaptive_lr:
                        self.lr_schedule.step(kl)  # sets the lr of the step below
                    total = out["loss_objective"] + out["loss_critic"] + out.get("loss_entropy", zero)
                self.optimizer.zero_grad(set_to_none=True)
                total.backward()
                # in the warm-up only the critic has gradients; the actor's stay None on every rank, so
                # Adam keeps no state for it (a zero-filled gradient would advance its step count)
                params = [p for p in self.params if p.grad is not None] if warmup else self.params
                self.dist.average_gradients(params)
                grad_norm = torch.nn.utils.clip_grad_norm_(params, ppo.max_grad_norm)
                self.optimizer.step()
                stats = {
                    "loss/objective": out["loss_objective"], "loss/critic": out["loss_critic"],
                    "loss/entropy": out.get("loss_entropy", zero), "policy/entropy": out.get("entropy", zero),
                    "ppo/clip_fraction": out.get("clip_fraction", zero), "ppo/grad_norm": grad_norm, "ppo/kl": kl,
                }
                for k, v in stats.items():  # summed as tensors: no host sync per minibatch for the logs
                    sums[k] = sums.get(k, zero) + v.detach()
                count += 1
        update_normalizers(self.actor, self.critic, tensordict=flat, reduce=self.dist.sum_moments if self.dist.enabled else None)
        out = {k: float(v) / count for k, v in sums.items()}
        out["ppo/lr"] = ppo.critic_warmup_lr if warmup else self.lr_schedule.lr
        out["ppo/critic_warmup"] = float(warmup)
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
        """Train to ``run.iterations`` (or ``run.stop_at``), checkpointing; returns the run's summary.
        One process at a time per run folder (:mod:`rgmt.training.runlock`)."""
        with run_lock(self.run_dir, enabled=self.dist.is_main):
            return self._train()

    def _train(self) -> dict:
        cfg = self.cfg
        total = cfg.run.iterations
        end = min(total, cfg.run.stop_at) if cfg.run.stop_at > 0 else total
        counts = parameter_counts(self.actor, self.critic)
        ranks = f" per rank × {self.dist.world_size} ranks" if self.dist.enabled else ""
        stopping = f" (stopping at {end})" if end < total else ""
        self._print(f"rgmt training → {self.run_dir}\n  {self.library}\n  {self.cfg.run.num_envs} envs × {cfg.ppo.steps_per_env} steps"
                    f" per iteration{ranks}, {total} iterations{stopping}, learner {self.device}, env {self.env_device}\n"
                    f"  parameters: {counts}" + (f"\n{self._schedule_note}" if self._schedule_note else ""))
        bar = tqdm(total=end, initial=self.iteration, desc="train", unit="it", disable=not cfg.run.progress or self.quiet)
        collector_iter = iter(self.collector)
        interrupted = False
        stop = StopRequest(multi_rank=self.dist.enabled).__enter__()
        try:
            while self.iteration < end:
                progress = self.iteration / max(1, total)
                scalars = self.curriculum.update(progress, self.base_env, getattr(self.env, "transform", None))
                scalars["ppo/target_kl"] = self.lr_schedule.set_progress(progress)
                t0 = time.perf_counter()
                batch = to_learner(next(collector_iter), self.placement)
                t1 = time.perf_counter()
                scalars.update(self.rollout_stats(batch))
                scalars.update(self.base_env.sampler.stats())
                scalars.update(self.update(batch))
                t2 = time.perf_counter()
                scalars["perf/env_steps_per_s"] = batch.numel() / (t1 - t0)
                scalars["perf/iteration_s"] = t2 - t0
                scalars["perf/learn_s"] = t2 - t1
                self.iteration += 1
                scalars = self.dist.mean_scalars(scalars, sum_keys=("perf/env_steps_per_s",))
                self._log(scalars)
                bar.update(1)
                bar.set_postfix(reward=f"{scalars['train/reward']:.4f}", ep_len=f"{self.history.last('train/episode_length'):.0f}",
                                sps=f"{scalars['perf/env_steps_per_s']:.0f}")
                if self.dist.any(stop.requested):  # every rank stops at the same iteration boundary
                    interrupted = True
                    self._print(f"\n{stop.signal_name}: stopping after iteration {self.iteration}, writing a final checkpoint")
                    break
                if self.iteration % cfg.run.checkpoint_every == 0 and self.iteration < end:
                    self.save()
                    self._restart_episodes(self.iteration)
        except KeyboardInterrupt:
            interrupted = True
            self._print("\ninterrupted: writing a final checkpoint")
        except BaseException:
            stop.__exit__(None, None, None)  # a failed run leaves the signal handlers as they were
            raise
        finally:
            bar.close()
        try:
            path = self.save()
        finally:
            stop.__exit__(None, None, None)
        self.dist.barrier()
        self.dist.close()  # rank 0 evaluates alone; the job ends when it is done
        summary = {"checkpoint": str(path), "iterations": self.iteration, "interrupted": interrupted, "world_size": self.dist.world_size}
        if not self.dist.is_main:
            self.collector.shutdown()
            return summary
        self.history.save(self.run_dir / "history.json")
        plot = plot_learning_curves(self.history, self.run_dir / "learning_curves.png")
        summary["learning_curves"] = str(plot) if plot else None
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
                  config=ecfg, device=str(self.env_device))
        self.actor.eval()
        trained = evaluate(self.policy_on_env_device(), **kw)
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


def _plain(value):
    """Config values as JSON would hold them (tuples as lists), to compare two configs."""
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value
