"""Data-parallel training under torchrun (gloo, 2 CPU processes) and the env/learner placement.

The multi-process tests launch ``python -m torch.distributed.run`` on this very file, whose
``__main__`` part is the worker (see ``worker``); they write per-rank dumps the tests compare.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "recipes" / "train_full.py"
SMOKE = ["--preset", "smoke", "--run.logger", "none", "--run.evaluate", "false", "--run.progress", "false"]


def _env() -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("WORLD_SIZE", None)
    return env


def torchrun(nproc: int, *args, timeout: float = 240, **kw) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=_env(), cwd=kw.get("cwd", ROOT))


def torchrun_popen(nproc: int, *args, **kw) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}", *map(str, args)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=_env(), **kw)


def _worker_cfg(run_dir: Path, *extra):
    from rgmt.training import parse_config

    sys.path.insert(0, str(ROOT / "recipes"))
    import train_full

    cfg, _ = parse_config([*SMOKE, "--run-dir", str(run_dir), "--run.torch_threads", "1", *extra], train_full.defaults())
    return cfg


def _learner_state(tr) -> dict:
    return {"model": {**{f"actor.{k}": v.clone() for k, v in tr.actor.state_dict().items()},
                      **{f"critic.{k}": v.clone() for k, v in tr.critic.state_dict().items()}},
            "optimizer": tr.optimizer.state_dict(), "lr": [g["lr"] for g in tr.optimizer.param_groups],
            "schedule_lr": tr.lr_schedule.lr}


def _normaliser_check(rank: int) -> dict:
    """RunningNorm merged over ranks (the second batch has no valid rows on rank 1) vs one process
    seeing all the samples."""
    from rgmt.modules.normalization import RunningNorm
    from rgmt.training.distributed import Dist

    d = Dist(rank=rank, world_size=2)
    data = [torch.randn(50 + 30 * r, 3, generator=torch.Generator().manual_seed(r)) * (r + 1) + r for r in range(2)]
    merged, alone = RunningNorm(3), RunningNorm(3)
    merged.update(data[rank], reduce=d.sum_moments)
    alone.update(torch.cat(data))
    merged.update(data[rank], mask=torch.full((len(data[rank]),), rank == 0), reduce=d.sum_moments)
    alone.update(data[0])
    return {"merged": (merged.mean, merged.var, merged.count), "alone": (alone.mean, alone.var, alone.count)}


def worker(mode: str, out: Path) -> None:
    """Runs in every rank under torchrun."""
    import torch.distributed as dist

    import rgmt.training.trainer as trainer_mod
    from rgmt.training import Trainer

    rank = int(os.environ["RANK"])
    if mode == "train_resume":
        # The process group is ours here, so two trainers (a run and its resume) can share it.
        dist.init_process_group("gloo")
        writes = []
        real_save = trainer_mod.save_checkpoint
        trainer_mod.save_checkpoint = lambda path, payload: (writes.append(str(path)), real_save(path, payload))[1]
        # rank 1 asks for another folder: the run folder is rank 0's, and only rank 0 writes it
        cfg = _worker_cfg(out / ("a" if rank == 0 else "a_rank1"), "--run.iterations", "3", "--run.checkpoint_every", "2")
        tr = Trainer(cfg)
        data = []
        real_update = tr.update
        tr.update = lambda batch: (data.append(batch["next", "reward"].clone()), real_update(batch))[1]
        tr.train()
        dump = {"a": _learner_state(tr), "data": data, "writes": list(writes), "run_dir": str(tr.run_dir)}
        resumed = Trainer(None, resume=out / "a" / "checkpoints" / "iter_000002.pt", run_dir=out / "b")
        resumed.train()
        dump["b"] = _learner_state(resumed)
        dump["norm"] = _normaliser_check(rank)
        # a critic warm-up under two ranks: the actor waits (weights, Adam state) on every rank
        warm = Trainer(_worker_cfg(out / "w", "--run.iterations", "2", "--ppo.critic_warmup_iterations", "2"))
        before = _learner_state(warm)["model"]
        warm.train()
        actor_ids = {id(p) for p in warm.actor.parameters()}
        dump["warmup"] = {"before": before, "after": _learner_state(warm)["model"],
                          "actor_adam_states": sum(id(p) in actor_ids for p in warm.optimizer.state),
                          "critic_adam_states": sum(id(p) not in actor_ids for p in warm.optimizer.state)}
        torch.save(dump, out / f"rank{rank}.pt")
        # then rank 1 raises in its first update while rank 0 waits in a collective: the job must end
        tr = Trainer(_worker_cfg(out / "c", "--run.iterations", "50"))
        if rank == 1:
            def boom(batch):
                raise RuntimeError("rank 1 fails on purpose")
            tr.update = boom
        tr.train()
        dist.destroy_process_group()
    else:
        raise ValueError(mode)


# ------------------------------------------------------------------------------------- 2 processes
@pytest.fixture(scope="module")
def two_rank_job(tmp_path_factory):
    """One torchrun job: a 3-iteration run, its resume from iteration 2, then a run where rank 1 raises."""
    out = tmp_path_factory.mktemp("dist")
    proc = torchrun(2, __file__, "train_resume", out)
    return out, proc, time.time()


@pytest.fixture(scope="module")
def two_rank_run(two_rank_job):
    out, proc, _ = two_rank_job
    assert all((out / f"rank{r}.pt").is_file() for r in range(2)), proc.stdout[-3000:] + proc.stderr[-3000:]
    return out, [torch.load(out / f"rank{r}.pt", weights_only=False) for r in range(2)]


def _assert_same(a, b, where=""):
    if isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


def test_ranks_hold_one_learner_state_and_collect_different_data(two_rank_run):
    _, (r0, r1) = two_rank_run
    _assert_same(r0["a"], r1["a"], "after 3 iterations")  # parameters, normaliser buffers, optimiser, lr
    assert r0["a"]["optimizer"]["state"], "the optimiser stepped"
    assert len(r0["data"]) == len(r1["data"]) == 3
    assert not any(torch.equal(x, y) for x, y in zip(r0["data"], r1["data"])), "ranks must collect their own data"


def test_normalisers_merge_every_ranks_samples(two_rank_run):
    _, ranks = two_rank_run
    for r in ranks:
        for got, want in zip(r["norm"]["merged"], r["norm"]["alone"]):
            torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    _assert_same(ranks[0]["norm"]["merged"], ranks[1]["norm"]["merged"])


def test_critic_warmup_holds_the_actor_on_every_rank(two_rank_run):
    _, ranks = two_rank_run
    for r in ranks:
        w = r["warmup"]
        weights = [k for k in w["before"] if "norm" not in k]  # the normalisers keep counting
        assert all(torch.equal(w["before"][k], w["after"][k]) for k in weights if k.startswith("actor."))
        assert any(not torch.equal(w["before"][k], w["after"][k]) for k in weights if k.startswith("critic."))
        assert w["actor_adam_states"] == 0 and w["critic_adam_states"] > 0
    _assert_same(ranks[0]["warmup"]["after"], ranks[1]["warmup"]["after"], "warmup")  # one learner state


def test_only_rank_zero_writes_the_run_folder(two_rank_run):
    out, (r0, r1) = two_rank_run
    assert r0["run_dir"] == r1["run_dir"] == str(out / "a")
    assert not (out / "a_rank1").exists()
    assert r1["writes"] == [] and len(r0["writes"]) == 4  # iter 2 + last, iter 3 + last
    assert json.loads((out / "a" / "config.json").read_text())["world_size"] == 2
    ckpt = torch.load(out / "a" / "checkpoints" / "last.pt", weights_only=False)
    assert ckpt["world_size"] == 2 and len(ckpt["ranks"]) == 2
    assert not torch.equal(ckpt["ranks"][0]["rng"]["torch"], ckpt["ranks"][1]["rng"]["torch"])


def test_resume_under_two_processes_matches_the_uninterrupted_run(two_rank_run):
    out, (r0, r1) = two_rank_run
    _assert_same(r0["b"], r0["a"], "resumed iteration 3 vs uninterrupted")
    _assert_same(r1["b"], r0["b"], "ranks after resume")
    full = json.loads((out / "a" / "history.json").read_text())
    again = json.loads((out / "b" / "history.json").read_text())
    for key in ("loss/objective", "loss/critic", "ppo/kl", "train/reward"):
        assert dict(map(tuple, again[key]))[3] == dict(map(tuple, full[key]))[3], key


def test_resume_with_another_world_size_is_a_clear_error(two_rank_run):
    from rgmt.training import Trainer

    out, _ = two_rank_run
    with pytest.raises(ValueError, match="saved by 2 process"):
        Trainer(None, resume=out / "a" / "checkpoints" / "last.pt", run_dir=out / "c")


def test_a_rank_that_raises_ends_the_job(two_rank_job, two_rank_run):
    out, proc, ended = two_rank_job
    assert proc.returncode != 0
    assert "rank 1 fails on purpose" in proc.stdout + proc.stderr
    assert ended - (out / "rank1.pt").stat().st_mtime < 90  # bounded, far below the 600 s collective timeout


# ------------------------------------------------------------------------------------- SIGTERM
def _sigterm_after_checkpoint(proc: subprocess.Popen, run_dir: Path, iteration: int = 1, limit: float = 150) -> str:
    first = run_dir / "checkpoints" / f"iter_{iteration:06d}.pt"
    t0 = time.monotonic()
    while not first.exists():
        assert proc.poll() is None, proc.stdout.read()
        assert time.monotonic() - t0 < limit, "no checkpoint appeared"
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    text, _ = proc.communicate(timeout=90)
    return text


def test_sigterm_to_one_process_leaves_a_checkpoint_that_resumes(tmp_path):
    """In this process: SIGTERM arrives from another thread once the first checkpoint exists."""
    import threading

    from rgmt.training import Trainer

    run_dir = tmp_path / "run"
    tr = Trainer(_worker_cfg(run_dir, "--run.iterations", "1000"), quiet=True)

    def terminate():
        while not (run_dir / "checkpoints" / "iter_000001.pt").exists():
            time.sleep(0.05)
        os.kill(os.getpid(), signal.SIGTERM)

    before = signal.getsignal(signal.SIGTERM)
    threading.Thread(target=terminate, daemon=True).start()
    summary = tr.train()
    assert summary["interrupted"] and 1 <= summary["iterations"] < 1000
    assert signal.getsignal(signal.SIGTERM) is before  # the handler is gone after the run
    ckpt = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=False)
    assert ckpt["iteration"] == summary["iterations"] and json.loads((run_dir / "summary.json").read_text())["interrupted"]
    resumed = Trainer(None, resume=run_dir / "checkpoints" / "last.pt", run_dir=tmp_path / "resumed", quiet=True)
    resumed.cfg.run.iterations = ckpt["iteration"] + 1
    assert resumed.train()["iterations"] == ckpt["iteration"] + 1


@pytest.mark.slow
def test_sigterm_to_two_processes_leaves_a_checkpoint_that_resumes(tmp_path):
    run_dir = tmp_path / "run"
    proc = torchrun_popen(2, RECIPE, *SMOKE, "--run.iterations", "1000", "--run-dir", run_dir)
    text = _sigterm_after_checkpoint(proc, run_dir)
    ckpt = torch.load(run_dir / "checkpoints" / "last.pt", weights_only=False)
    assert ckpt["world_size"] == 2 and 1 <= ckpt["iteration"] < 1000, text
    assert json.loads((run_dir / "summary.json").read_text())["interrupted"], text
    n = ckpt["iteration"]
    # the resumed run keeps its saved config (1000 iterations): stop it the same way after one more
    proc = torchrun_popen(2, RECIPE, "--resume", run_dir / "checkpoints" / "last.pt", "--run-dir", tmp_path / "resumed")
    text = _sigterm_after_checkpoint(proc, tmp_path / "resumed", iteration=n + 1)
    again = torch.load(tmp_path / "resumed" / "checkpoints" / "last.pt", weights_only=False)
    assert again["world_size"] == 2 and again["iteration"] > n, text


# ------------------------------------------------------------------------------------- placement
def test_placement_of_each_part():
    from rgmt.training.placement import resolve_placement

    p = resolve_placement("cpu")
    assert p.learner == p.env == torch.device("cpu") and not p.split
    assert resolve_placement("cpu", "cpu").env == torch.device("cpu")
    with pytest.raises(ValueError, match="not a torch device"):
        resolve_placement("gpu")
    with pytest.raises(ValueError, match="cpu or cuda"):
        resolve_placement("meta")
    if not torch.cuda.is_available():
        with pytest.raises(RuntimeError, match="--device 'cuda'.*no CUDA device"):
            resolve_placement("cuda", "cpu")
        with pytest.raises(RuntimeError, match="--env-device 'cuda'.*no CUDA device"):
            resolve_placement("cpu", "cuda")


def test_placement_on_a_faked_two_gpu_machine(monkeypatch):
    from rgmt.training.placement import resolve_placement

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    p = resolve_placement("cuda", "cpu", local_rank=1, world_size=2)  # CPU simulator, this rank's GPU learner
    assert p.learner == torch.device("cuda", 1) and p.env == torch.device("cpu") and p.split
    p = resolve_placement("cuda", local_rank=1, world_size=2)
    assert p.learner == p.env == torch.device("cuda", 1) and not p.split
    assert resolve_placement("cuda:1").learner == torch.device("cuda", 1)
    with pytest.raises(ValueError, match="without an index"):
        resolve_placement("cuda:0", local_rank=1, world_size=2)
    with pytest.raises(RuntimeError, match="more ranks per node than GPUs"):
        resolve_placement("cuda", local_rank=2, world_size=3)
    with pytest.raises(ValueError, match="must share one GPU"):
        resolve_placement("cuda:0", "cuda:1")


def test_cross_device_policy_moves_only_the_policy_keys_and_matches_the_actor(tmp_path):
    """The CPU-simulator / GPU-learner path, exercised with both sides on the CPU."""
    from tensordict.nn import InteractionType, set_interaction_type

    from rgmt.training import Trainer
    from rgmt.training.placement import CrossDevicePolicy, Placement, to_learner

    tr = Trainer(_worker_cfg(tmp_path), quiet=True)
    td = tr.env.reset()
    wrapped = CrossDevicePolicy(tr.actor, "cpu")
    assert set(wrapped.in_keys) == set(tr.actor.in_keys) and set(wrapped.out_keys) == set(tr.actor.out_keys)
    with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        a = wrapped(td.clone())
        b = tr.actor(td.clone())
    assert a.device == td.device and torch.equal(a["action"], b["action"])
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    batch = td.clone()
    assert to_learner(batch, Placement(torch.device("cpu"), torch.device("cpu"))) is batch
    tr.collector.shutdown()


def test_split_placement_builds_the_collector_with_the_cross_device_policy(tmp_path, monkeypatch):
    """With env and learner placed apart (faked on the CPU), the collector runs the actor through
    CrossDevicePolicy on the env's device and the batch reaches the learner's."""
    import rgmt.training.trainer as trainer_mod
    from rgmt.training import Trainer
    from rgmt.training.placement import CrossDevicePolicy, Placement

    class Split(Placement):
        split = True  # both cpu here; on a GPU machine this is --device cuda --env-device cpu

    monkeypatch.setattr(trainer_mod, "resolve_placement", lambda *a, **k: Split(torch.device("cpu"), torch.device("cpu")))
    tr = Trainer(_worker_cfg(tmp_path, "--run.iterations", "1"), quiet=True)
    assert isinstance(tr.policy_on_env_device(), CrossDevicePolicy)
    assert isinstance(tr.collector.policy, CrossDevicePolicy) or any(isinstance(m, CrossDevicePolicy) for m in tr.collector.policy.modules())
    assert tr.train()["iterations"] == 1


if __name__ == "__main__":
    worker(sys.argv[1], Path(sys.argv[2]))
