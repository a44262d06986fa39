"""Training: recipes run end to end, exact resume, adaptive lr, curriculum, config overrides."""

import dataclasses
import json
import os

import pytest
import torch

from rgmt.objectives import AdaptiveKLSchedule, AssistForceCurriculum, CurriculumConfig, FallRecoveryCurriculum, PPOConfig, gaussian_kl
from rgmt.training import Trainer, TrainConfig, parse_config
from tests.scripts import RECIPES, load_script

RECIPE_NAMES = ["train_full", "ablate_selfattn", "ablate_cnn_histenc", "ablate_no_fall_recovery", "train_mlp_baseline"]


def recipe_defaults(name: str) -> TrainConfig:
    return load_script(RECIPES / f"{name}.py", name).defaults()


def smoke_args(tmp_path, *extra):
    return ["--preset", "smoke", "--run-dir", str(tmp_path), "--run.logger", "none", "--run.progress", "false", *extra]


@pytest.mark.parametrize("name", RECIPE_NAMES)
def test_every_recipe_runs_a_smoke_training(name, tmp_path):
    cfg, _ = parse_config(smoke_args(tmp_path, "--run.eval_segment_s", "0.2"), recipe_defaults(name))
    summary = Trainer(cfg, quiet=True).train()
    assert summary["iterations"] == 2
    assert (tmp_path / "checkpoints" / "last.pt").is_file()
    assert (tmp_path / "checkpoints" / "iter_000001.pt").is_file()
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["arch"] == recipe_defaults(name).to_dict()["arch"]
    assert (tmp_path / "learning_curves.png").is_file()
    ev = json.loads((tmp_path / "evaluation.json").read_text())
    assert set(ev) == {"trained", "zero_residual"} and len(ev["trained"]["per_clip"]) == 7
    ckpt = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=False)
    assert {"actor", "critic", "optimizer", "lr_schedule", "curriculum", "rng", "config", "iteration"} <= set(ckpt)


def test_wandb_offline_logging(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    cfg, _ = parse_config(["--preset", "smoke", "--run-dir", str(tmp_path), "--run.iterations", "1",
                           "--run.evaluate", "false", "--run.progress", "false"], recipe_defaults("train_full"))
    assert cfg.run.logger == "wandb"
    Trainer(cfg, quiet=True).train()
    assert any((tmp_path / "wandb").glob("offline-run-*"))


def test_resume_reproduces_the_next_iteration(tmp_path):
    args = ["--run.iterations", "3", "--run.checkpoint_every", "2", "--run.evaluate", "false"]
    cfg, _ = parse_config(smoke_args(tmp_path / "a", *args), recipe_defaults("train_full"))
    Trainer(cfg, quiet=True).train()
    full = json.loads((tmp_path / "a" / "history.json").read_text())
    resumed = Trainer(None, resume=tmp_path / "a" / "checkpoints" / "iter_000002.pt", quiet=True)
    assert resumed.iteration == 2
    resumed.run_dir = tmp_path / "b"
    (resumed.run_dir / "checkpoints").mkdir(parents=True)
    resumed.train()
    again = json.loads((tmp_path / "b" / "history.json").read_text())
    for key in ("loss/objective", "loss/critic", "ppo/kl", "train/reward"):
        assert dict(map(tuple, again[key]))[3] == dict(map(tuple, full[key]))[3], key


def test_resume_extends_a_finished_run_and_refuses_flags_that_change_learning(tmp_path):
    from rgmt.training import run_recipe

    defaults = recipe_defaults("train_full")
    run_recipe(defaults, smoke_args(tmp_path / "a", "--run.iterations", "2", "--run.evaluate", "false"))
    last = str(tmp_path / "a" / "checkpoints" / "last.pt")
    summary = run_recipe(defaults, ["--resume", last, "--run.iterations", "3", "--run-dir", str(tmp_path / "b"), "--env.num_threads", "1",
                                    "--run.evaluate", "false", "--run.progress", "false", "--run.logger", "none"])
    assert summary["iterations"] == 3  # trained one more iteration instead of stopping at the saved 2
    saved = json.loads((tmp_path / "b" / "config.json").read_text())
    assert saved["run"]["iterations"] == 3 and saved["ppo"]["epochs"] == 1  # the smoke run's own config otherwise
    assert saved["env"]["num_threads"] == 1
    with pytest.raises(ValueError, match="--ppo.lr"):
        run_recipe(defaults, ["--resume", last, "--ppo.lr", "1e-4"])


def test_amend_changes_the_reward_of_a_resumed_run_and_keeps_the_change_on_record(tmp_path, capsys):
    """``--resume --amend`` may change what the run is paid for (not its shapes nor its learning
    rate): the new run folder's config has the new weight, the checkpoint records the change with
    its iteration, a second resume with the same flags records nothing new."""
    from rgmt.training import run_recipe

    defaults = recipe_defaults("train_full")
    run_recipe(defaults, smoke_args(tmp_path / "a", "--run.iterations", "2", "--run.evaluate", "false"))
    last = str(tmp_path / "a" / "checkpoints" / "last.pt")
    quiet = ["--run.evaluate", "false", "--run.progress", "false", "--run.logger", "none"]
    with pytest.raises(ValueError, match="--env.reward.recovery_height_weight.*with --amend"):
        run_recipe(defaults, ["--resume", last, "--env.reward.recovery_height_weight", "1"])
    with pytest.raises(ValueError, match="--ppo.lr"):  # the KL schedule owns it: not even with --amend
        run_recipe(defaults, ["--resume", last, "--amend", "--ppo.lr", "1e-4"])
    with pytest.raises(ValueError, match="--resume"):
        run_recipe(defaults, ["--amend", "--env.reward.recovery_height_weight", "1"])
    amend = ["--amend", "--env.reward.recovery_height_weight", "1", "--env.fall_recovery.probability", "0.3"]
    run_recipe(defaults, ["--resume", last, "--run.iterations", "3", "--run-dir", str(tmp_path / "b"), *amend, *quiet])
    assert "amended at iteration 2: --env.reward.recovery_height_weight 0.0 -> 1.0" in capsys.readouterr().out
    saved = json.loads((tmp_path / "b" / "config.json").read_text())
    assert saved["env"]["reward"]["recovery_height_weight"] == 1.0 and saved["env"]["fall_recovery"]["probability"] == 0.3
    ckpt = torch.load(tmp_path / "b" / "checkpoints" / "last.pt", weights_only=False)
    assert ckpt["amendments"] == [{"iteration": 2, "changes": {"env.reward.recovery_height_weight": [0.0, 1.0],
                                                               "env.fall_recovery.probability": [0.15, 0.3]}}]
    run_recipe(defaults, ["--resume", str(tmp_path / "b" / "checkpoints" / "last.pt"), "--run.iterations", "4",
                          "--run-dir", str(tmp_path / "c"), *amend, *quiet])
    assert torch.load(tmp_path / "c" / "checkpoints" / "last.pt", weights_only=False)["amendments"] == ckpt["amendments"]


def test_stop_at_ends_early_with_the_schedules_of_the_full_length(tmp_path, capsys):
    """``--run.stop_at 2`` of a 4-iteration run stops after 2 with the curriculum a 4-iteration run
    has there (a smaller ``--run.iterations`` would anneal faster); resumed without it, the run
    goes on to 4 exactly as if never stopped. A resume that changes ``--run.iterations`` says the
    schedules stretch."""
    from rgmt.training import run_recipe

    defaults = recipe_defaults("train_full")
    common = ("--run.evaluate", "false", "--run.checkpoint_every", "2")  # episodes restart at 2 in both (exact resume)
    full = run_recipe(defaults, smoke_args(tmp_path / "full", "--run.iterations", "4", *common))
    stopped = run_recipe(defaults, smoke_args(tmp_path / "stop", "--run.iterations", "4", "--run.stop_at", "2", *common))
    short = run_recipe(defaults, smoke_args(tmp_path / "short", "--run.iterations", "2", *common))
    assert (full["iterations"], stopped["iterations"], short["iterations"]) == (4, 2, 2)
    hist = {k: json.loads((tmp_path / k / "history.json").read_text()) for k in ("full", "stop", "short")}
    assist = {k: dict(map(tuple, h["curriculum/assist_scale"])) for k, h in hist.items()}
    assert assist["stop"] == {i: assist["full"][i] for i in (1, 2)}
    assert assist["short"][2] != assist["full"][2]  # the schedule a shorter run has: what stop_at avoids
    capsys.readouterr()
    run_recipe(defaults, ["--resume", str(tmp_path / "stop" / "checkpoints" / "last.pt"), "--run.stop_at", "0",
                          "--run-dir", str(tmp_path / "on"), "--run.progress", "false", "--run.logger", "none"])
    assert "stretches the schedules" not in capsys.readouterr().out
    on = dict(map(tuple, json.loads((tmp_path / "on" / "history.json").read_text())["loss/objective"]))
    assert on[4] == dict(map(tuple, hist["full"]["loss/objective"]))[4]
    run_recipe(defaults, ["--resume", str(tmp_path / "short" / "checkpoints" / "last.pt"), "--run.iterations", "3",
                          "--run-dir", str(tmp_path / "longer"), "--run.progress", "false", "--run.logger", "none"])
    assert "--run.iterations 2 -> 3 stretches the schedules" in capsys.readouterr().out


def test_lineage_recipe_chains_its_stages_and_picks_up_where_it_stopped(tmp_path, monkeypatch, capsys):
    """``recipes/train_lineage.py`` at smoke scale: each stage starts from the last one's final
    checkpoint (or its mean), with the schedules of its full length; a second call trains
    nothing; a stage stopped midway is resumed from its ``last.pt``."""
    import shutil

    from rgmt.training.checkpoint import load_checkpoint

    lineage = load_script(RECIPES / "train_lineage.py", "train_lineage")
    Stage = lineage.Stage
    monkeypatch.setattr(lineage, "STAGES", (
        Stage("one", 4, stop_at=2),
        Stage("two", 3, flags=("--ppo.entropy_coeff", "0.001"), average=(2, 3)),
        Stage("three", 2, flags=("--ppo.lr", "0.0002")),
    ))
    monkeypatch.setattr(lineage, "PRESET", "smoke")
    argv = ["--root", str(tmp_path), "--", "--run.logger", "none", "--run.progress", "false", "--run.evaluate", "false",
            "--run.checkpoint_every", "1"]
    assert lineage.main(argv) == 0
    cfg = {k: load_checkpoint(tmp_path / k / "checkpoints" / "last.pt")["config"] for k in ("one", "two", "three")}
    assert cfg["one"]["run"]["iterations"] == 4 and cfg["one"]["run"]["stop_at"] == 2
    assert load_checkpoint(tmp_path / "one" / "checkpoints" / "last.pt")["iteration"] == 2
    assert cfg["two"]["run"]["init_from"] == str(tmp_path / "one" / "checkpoints" / "iter_000002.pt")
    assert cfg["two"]["ppo"]["entropy_coeff"] == 0.001 and cfg["three"]["ppo"]["lr"] == 0.0002
    assert cfg["three"]["run"]["init_from"] == str(tmp_path / "two" / "avg_2_3.pt")
    assert load_checkpoint(tmp_path / "two" / "avg_2_3.pt")["averaged"]["iterations"] == [2, 3]
    capsys.readouterr()
    assert lineage.main(argv) == 0  # everything there: nothing trains
    assert capsys.readouterr().out.count(": done (") == 3
    ckpts = tmp_path / "three" / "checkpoints"
    (ckpts / "iter_000002.pt").unlink()  # as if stopped after its first iteration
    shutil.copy(ckpts / "iter_000001.pt", ckpts / "last.pt")
    assert lineage.main(argv) == 0
    out = capsys.readouterr().out
    assert (f"--resume {ckpts / 'last.pt'} --run.iterations 2 --run.stop_at 0 --run.logger none --run.progress false "
            "--run.evaluate false --run.checkpoint_every 1") in out
    assert "stretches the schedules" not in out
    assert load_checkpoint(ckpts / "iter_000002.pt")["iteration"] == 2


def test_a_second_trainer_on_a_busy_run_folder_fails_naming_the_first(tmp_path):
    """While a process trains into a run folder (here: holds its lock), another one training into
    it stops at once with an error naming the holder, and writes no checkpoint; once the first is
    done, the folder trains again."""
    from rgmt.training.runlock import RunFolderBusy, run_lock

    cfg, _ = parse_config(smoke_args(tmp_path, "--run.iterations", "1", "--run.evaluate", "false"), recipe_defaults("train_full"))
    with run_lock(tmp_path):
        with pytest.raises(RunFolderBusy, match=f"pid {os.getpid()}"):
            Trainer(cfg, quiet=True).train()
        assert not (tmp_path / "checkpoints" / "last.pt").exists()
    assert Trainer(cfg, quiet=True).train()["iterations"] == 1


def _source_run(tmp_path):
    """A 2-iteration smoke run to start others from: (the args it used, its last checkpoint's path, the checkpoint)."""
    from rgmt.training.checkpoint import load_checkpoint

    args = ["--run.iterations", "2", "--run.evaluate", "false"]
    cfg, _ = parse_config(smoke_args(tmp_path / "a", *args), recipe_defaults("train_full"))
    Trainer(cfg, quiet=True).train()
    src_path = tmp_path / "a" / "checkpoints" / "last.pt"
    return args, src_path, load_checkpoint(src_path)


def test_init_from_starts_from_another_runs_weights_and_counts_its_cost(tmp_path):
    from rgmt.training.checkpoint import load_checkpoint, training_cost

    args, src_path, src = _source_run(tmp_path)
    cfg, _ = parse_config(smoke_args(tmp_path / "b", *args, "--run.init_from", str(src_path), "--run.iterations", "1"),
                          recipe_defaults("train_full"))
    tuned = Trainer(cfg, quiet=True)
    assert tuned.iteration == 0
    for k, v in tuned.actor.state_dict().items():  # starts from the source's weights...
        assert torch.equal(v, src["actor"][k]), k
    for k, v in tuned.critic.state_dict().items():
        assert torch.equal(v, src["critic"][k]), k
    assert tuned.optimizer.state_dict()["state"] == {}  # ...with a fresh optimiser
    tuned.train()
    out = load_checkpoint(tmp_path / "b" / "checkpoints" / "last.pt")
    assert out["pretraining"]["checkpoint"] == str(src_path) and out["pretraining"]["iteration"] == 2
    samples, hours = training_cost(out)
    assert samples == 3 * 4 * 8 and hours > training_cost(src)[1] > 0  # 2 + 1 iterations of 4 envs x 8 steps
    # a network that does not fit is named, not half-loaded
    bad, _ = parse_config(smoke_args(tmp_path / "c", *args, "--run.init_from", str(src_path), "--model.n_embd", "16"),
                          recipe_defaults("train_full"))
    with pytest.raises(ValueError, match="model.n_embd: 32 there, 16 here"):
        Trainer(bad, quiet=True)
    other, _ = parse_config(smoke_args(tmp_path / "d", *args, "--run.init_from", str(src_path), "--transforms.ref_root_orientation", "true"),
                            recipe_defaults("train_full"))
    with pytest.raises(ValueError, match="weights do not fit this run's network"):
        Trainer(other, quiet=True)


def test_init_optimizer_carries_adam_moments_and_lr_or_says_why_not(tmp_path):
    args, src_path, src = _source_run(tmp_path)
    cfg, _ = parse_config(smoke_args(tmp_path / "b", *args, "--run.init_from", str(src_path), "--run.init_optimizer", "true",
                                     "--ppo.lr", "0.5"), recipe_defaults("train_full"))
    tuned = Trainer(cfg, quiet=True)
    mine, theirs = tuned.optimizer.state_dict()["state"], src["optimizer"]["state"]
    assert mine.keys() == theirs.keys() and len(mine) > 0
    for i in mine:
        assert torch.equal(mine[i]["exp_avg_sq"], theirs[i]["exp_avg_sq"]) and int(mine[i]["step"]) == int(theirs[i]["step"]) > 0
    assert tuned.lr_schedule.lr == src["lr_schedule"]["lr"] != 0.5  # the source's adapted lr, not the flag's start value
    assert all(g["lr"] == tuned.lr_schedule.lr for g in tuned.optimizer.param_groups)
    weights_only = {k: v for k, v in src.items() if k not in ("optimizer", "lr_schedule")}
    torch.save(weights_only, tmp_path / "weights.pt")
    cfg, _ = parse_config(smoke_args(tmp_path / "c", *args, "--run.init_from", str(tmp_path / "weights.pt"), "--run.init_optimizer", "true"),
                          recipe_defaults("train_full"))
    with pytest.raises(ValueError, match="holds no optimiser state"):
        Trainer(cfg, quiet=True)


def test_critic_warmup_holds_the_actor_then_lets_it_learn(tmp_path):
    """An actor-only checkpoint (as a release keeps) with a fresh critic: the first iterations fit
    the critic alone at its own lr, and the actor's weights, lr schedule and Adam state wait."""
    args, src_path, src = _source_run(tmp_path)
    actor_only = {k: v for k, v in src.items() if k in ("config", "actor", "iteration")}
    torch.save(actor_only, tmp_path / "actor_only.pt")
    cfg, _ = parse_config(smoke_args(tmp_path / "b", *args, "--run.init_from", str(tmp_path / "actor_only.pt"),
                                     "--ppo.critic_warmup_iterations", "2", "--ppo.critic_warmup_lr", "0.01"),
                          recipe_defaults("train_full"))
    tuned = Trainer(cfg, quiet=True)
    weights = lambda m: {k: v.clone() for k, v in m.state_dict().items() if "norm" not in k}  # normalisers keep counting
    actor0, critic0, lr0 = weights(tuned.actor), weights(tuned.critic), tuned.lr_schedule.lr
    batch = next(iter(tuned.collector))
    for it in range(2):
        out = tuned.update(batch.clone())
        tuned.iteration += 1
        assert out["ppo/critic_warmup"] == 1.0 and out["ppo/lr"] == 0.01
        assert all(torch.equal(v, actor0[k]) for k, v in weights(tuned.actor).items())
        assert all(g["lr"] == 0.01 for g in tuned.optimizer.param_groups)
    assert any(not torch.equal(v, critic0[k]) for k, v in weights(tuned.critic).items())
    actor_params = {id(p) for p in tuned.actor.parameters()}
    assert not any(id(p) in actor_params for p in tuned.optimizer.state)  # no Adam moments for the actor yet
    assert tuned.lr_schedule.lr == lr0
    out = tuned.update(batch.clone())
    assert out["ppo/critic_warmup"] == 0.0
    assert any(not torch.equal(v, actor0[k]) for k, v in weights(tuned.actor).items())


def test_kl_target_anneals_only_when_asked_and_moves_the_thresholds():
    opt = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=1e-3)
    fixed = AdaptiveKLSchedule(opt, PPOConfig(target_kl=0.05))
    assert fixed.set_progress(0.9) == 0.05
    sched = AdaptiveKLSchedule(opt, PPOConfig(lr=1e-3, target_kl=0.05, target_kl_end=0.01, target_kl_anneal_start=0.5))
    assert sched.set_progress(0.25) == pytest.approx(0.05)  # before the anneal starts
    assert sched.set_progress(0.75) == pytest.approx(0.03)  # halfway
    assert sched.set_progress(1.0) == pytest.approx(0.01)
    sched.step(0.03)  # above 2 x the final target 0.01: the lr shrinks
    assert sched.lr == pytest.approx(1e-3 / 1.5)
    sched.set_progress(0.0)
    sched.step(0.03)  # within [0.025, 0.1] at the initial target: unchanged
    assert sched.lr == pytest.approx(1e-3 / 1.5)


def test_adaptive_lr_moves_the_right_way():
    cfg = PPOConfig(lr=1e-3, target_kl=0.01)
    opt = torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))], lr=cfg.lr)
    sched = AdaptiveKLSchedule(opt, cfg)
    assert sched.step(0.05) == pytest.approx(1e-3 / 1.5)  # KL too large: smaller steps
    assert opt.param_groups[0]["lr"] == pytest.approx(1e-3 / 1.5)
    sched.step(0.001)  # KL too small: larger steps
    assert sched.lr == pytest.approx(1e-3)
    sched.step(0.01)  # within [target/2, 2 target]: unchanged
    assert sched.lr == pytest.approx(1e-3)
    for _ in range(100):
        sched.step(1.0)
    assert sched.lr == cfg.min_lr


def test_gaussian_kl():
    loc, scale = torch.zeros(4, 3), torch.ones(4, 3)
    assert gaussian_kl(loc, scale, loc, scale).item() == pytest.approx(0.0)
    # KL(N(0,1) || N(1,1)) = 0.5 per dim
    assert gaussian_kl(loc, scale, loc + 1, scale).item() == pytest.approx(1.5)


class _CurriculumEnv:
    scale = recovery = None

    def set_assist_scale(self, s):
        self.scale = s

    def set_recovery_scale(self, s):
        self.recovery = s


def test_assist_anneal_reaches_its_final_value():
    Env = _CurriculumEnv

    env = Env()
    cur = AssistForceCurriculum(CurriculumConfig(assist_start=1.0, assist_end=0.01, assist_end_progress=0.8))
    cur.update(0.0, env)
    assert env.scale == pytest.approx(1.0)
    cur.update(0.4, env)
    assert env.scale == pytest.approx(0.505)
    cur.update(0.8, env)
    assert env.scale == pytest.approx(0.01)
    cur.update(1.0, env)
    assert env.scale == pytest.approx(0.01)
    assert env.recovery == 1.0  # the paper's default: recovery starts at full probability throughout


def test_recovery_starts_phase_in_and_reach_the_paper_probability():
    env = _CurriculumEnv()
    cur = FallRecoveryCurriculum(CurriculumConfig(recovery_start_progress=0.3, recovery_full_progress=0.8))
    seen = [cur.update(p, env)["curriculum/recovery_scale"] for p in (0.0, 0.3, 0.55, 0.8, 1.0)]
    assert seen == pytest.approx([0.0, 0.0, 0.5, 1.0, 1.0])
    # the env draws recovery starts with probability p * scale: none at 0, the paper's share at 1
    from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig

    cfg = G1TrackingEnvConfig()
    cfg.fall_recovery.probability = 0.5
    g1env = G1TrackingEnv(None, num_envs=64, config=cfg, seed=0)
    g1env.set_recovery_scale(0.0)
    assert not g1env.reset()["is_recovery"].any()
    g1env.set_recovery_scale(1.0)
    share = g1env.reset()["is_recovery"].float().mean()
    assert 0.3 < float(share) < 0.7
    with pytest.raises(ValueError, match="recovery scale"):
        g1env.set_recovery_scale(1.5)
    g1env.close()


def test_latency_phases_in_on_the_env_and_the_observation_delay():
    """The latency curriculum sets one share on the env's action delay and on every ObservationDelay
    of the stack (found inside Compose); at share 0 no reset draws a delay, at 1 the full range."""
    from tensordict import TensorDict
    from torchrl.envs.transforms import Compose

    from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig
    from rgmt.transforms import ObservationDelay

    cur = FallRecoveryCurriculum(CurriculumConfig(latency_start_progress=0.2, latency_full_progress=0.6))
    cfg = G1TrackingEnvConfig()
    cfg.action_delay_steps = (0, 1)
    g1env = G1TrackingEnv(None, num_envs=256, config=cfg, seed=0)
    delay = ObservationDelay((0, 1), seed=0)
    stack = Compose(Compose(delay))
    seen = [cur.update(p, g1env, stack)["curriculum/latency_scale"] for p in (0.0, 0.2, 0.4, 0.6, 1.0)]
    assert seen == pytest.approx([0.0, 0.0, 0.5, 1.0, 1.0])
    obs = TensorDict({"actor_proprio": torch.zeros(256, 6 + 3 * 29)}, batch_size=[256])
    for share, lo_hi in ((0.0, (0.0, 0.0)), (0.25, (0.05, 0.2)), (1.0, (0.4, 0.6))):
        cur.latency_scale = share
        g1env.set_latency_scale(share)
        delay.set_latency_scale(share)
        g1env.reset()
        delay._reset(None, obs)
        for drawn in (g1env.action_delay, delay.delay):
            assert lo_hi[0] <= float(drawn.float().mean()) <= lo_hi[1]  # U{0,1} for a share: mean share / 2
    # resumed runs get the scale back
    cur2 = FallRecoveryCurriculum(CurriculumConfig())
    cur2.load_state_dict(cur.state_dict())
    assert cur2.latency_scale == 1.0
    with pytest.raises(ValueError, match="latency share"):
        g1env.set_latency_scale(1.5)
    g1env.close()


def test_config_overrides_reach_the_components(tmp_path):
    cfg, _ = parse_config(smoke_args(tmp_path, "--ppo.lr", "3e-4", "--env.reward.body_pos_sigma", "0.25",
                                     "--model.n_embd", "16", "--ppo.adaptive_lr", "false", "--run.num_envs", "3",
                                     "--env.fall_recovery.probability", "0.5", "--transforms.command_noise.level", "2.0"),
                          recipe_defaults("train_full"))
    tr = Trainer(cfg, quiet=True)
    assert tr.optimizer.param_groups[0]["lr"] == pytest.approx(3e-4)
    assert tr.base_env.config.reward.body_pos_sigma == 0.25
    assert tr.base_env.config.fall_recovery.probability == 0.5
    assert tr.base_env.num_envs == 3
    from rgmt.transforms import CommandNoise, find_transform

    assert find_transform(tr.env.transform, CommandNoise).level == 2.0
    from rgmt.modules import actor_net

    assert actor_net(tr.actor).history_encoder.out_dim == 16
    assert not cfg.ppo.adaptive_lr
    tr.collector.shutdown()


def test_help_lists_every_field(capsys):
    with pytest.raises(SystemExit):
        parse_config(["--help"], recipe_defaults("train_full"))
    out = capsys.readouterr().out
    for flag in ("--ppo.lr", "--env.reward.body_pos_sigma", "--model.n_embd", "--run.num_envs", "--transforms.command_noise.level",
                 "--env.fall_recovery.window_s", "--curriculum.assist_end", "--resume", "--motions", "--run-dir", "--preset"):
        assert flag in out, flag


def _help(capsys, *argv) -> str:
    with pytest.raises(SystemExit):
        parse_config([*argv, "--help"], recipe_defaults("train_full"))
    return " ".join(capsys.readouterr().out.split())  # argparse wraps lines: compare words


def test_help_says_what_each_field_is_for_with_the_presets_defaults(capsys):
    """A flag's help is the comment beside its field in the config source, with the default the
    preset given would use (once, not argparse's None)."""
    from rgmt.training.config import RunConfig, field_comments

    @dataclasses.dataclass
    class Example:
        # above,
        # two lines
        a: int = 1  # and beside
        b: float = 0.5
        c: str = "#"  # a '#' in the value is not a comment

    assert field_comments(Example) == {"a": "above, two lines and beside", "c": "a '#' in the value is not a comment"}
    notes = field_comments(RunConfig)
    assert notes["stop_at"].startswith("end after this iteration") and "iterations" in notes
    out = _help(capsys)
    assert "--run.stop_at VALUE end after this iteration (0 = at iterations), with a checkpoint" in out  # markup read plainly
    assert "--env.reward.*: BeyondMimic's dense tracking reward" in out  # one group per section, its docstring
    assert "--env.*: Everything G1TrackingEnv is built from" in out
    assert "--ppo.target_kl VALUE (default: 0.05)" in out  # the cpu preset's, not PPOConfig's 0.01
    assert "--run.iterations VALUE" in out and "(default: 280)" in out
    assert "checkpoints in DIR/checkpoints/) --device" in out  # no "(default: None)" after it
    corpus = _help(capsys, "--preset", "corpus_cpu")
    assert "is measured against (default: 8000)" in corpus


def test_corpus_preset_is_the_cpu_preset_plus_heading_budget_and_checkpoints():
    """``corpus_cpu`` changes exactly what its docstring names; everything else is the cpu preset."""
    from rgmt.training.config import PRESETS, TrainConfig

    cpu, corpus = TrainConfig(), TrainConfig()
    PRESETS["cpu"](cpu)
    PRESETS["corpus_cpu"](corpus)
    a, b = cpu.to_dict(), corpus.to_dict()
    changed = {f"{s}.{k}" for s in a for k in a[s] if a[s][k] != b[s][k]}
    assert changed == {"transforms.ref_root_orientation", "run.iterations", "run.checkpoint_every"}
    assert corpus.transforms.ref_root_orientation and corpus.run.iterations * 256 * 24 <= 50_000_000
