"""Env throughput against ``mujoco.rollout`` of the same model on the same threads, in one process.

    python benchmarks/env_throughput.py [--num-envs 64 256 1024] [--sims mujoco mujoco_threads]
                                        [--steps 4] [--repeats 11] [--threads 0] [--scaling-n 256]

For each N, timed in alternating blocks of ``--steps`` control steps (``--repeats`` rounds, so that
the noise of a shared machine hits every variant alike):

* rollout: ``mujoco.rollout.Rollout`` with a persistent pool of ``--threads`` threads stepping N
  worlds of rgmt's G1 ``decimation`` physics steps per control step (one C call per control step,
  the machine's limit for this model); the controls hold the default pose;
* raw <sim>: the simulator backend's ``step`` alone with the same controls (state conversion to
  torch included, as the env reads it);
* env <sim>: ``G1TrackingEnv.step_and_maybe_reset`` with zero actions (PD on the reference;
  observations, rewards, terminations and auto-resets included).

Worlds whose pelvis drops below 0.45 m are put back on the standing keyframe in rollout and raw
stepping, so that they see a mix of standing and fallen robots like the env's (contact-rich
standing worlds cost more to step). Printed: medians in env-steps/s with [min-max] over rounds,
and the ratio to rollout (median of the per-round ratios [min-max]), also per CPU-second of the
process (work done, less sensitive to other jobs than wall time); target env >= 0.8 x rollout
at N = 256; with several ``--sims``, the first against each other one, round by round. Then the scaling from 1 to 2 threads at ``--scaling-n`` of rollout and of the env
(target: the env's within 10 % of rollout's).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import mujoco
import mujoco.rollout
import numpy as np
import torch

from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig
from rgmt.envs.sim import make_sim_backend
from rgmt.robot import g1

FALLEN_Z = 0.45


class RolloutStepper:
    """N worlds in ``mujoco.rollout`` with a persistent pool; state carried between calls."""

    def __init__(self, num_envs: int, decimation: int, threads: int):
        self.model = m = g1.load_model()
        self.n, self.nstep = num_envs, decimation
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, m.key("stand").id)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
        self.s0 = np.zeros(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, self.s0, spec)
        self.state = np.tile(self.s0, (num_envs, 1))
        self.ctrl = np.ascontiguousarray(np.broadcast_to(g1.DEFAULT_JOINT_POS, (num_envs, decimation, m.nu)))
        self.out = np.empty((num_envs, decimation, len(self.s0)))
        self.sens = np.empty((num_envs, decimation, m.nsensordata))
        self.models = [m] * num_envs
        self.datas = [mujoco.MjData(m) for _ in range(max(1, threads))]
        self.pool = mujoco.rollout.Rollout(nthread=threads)
        self.z = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME.value) + 2  # qpos[2] in a FULLPHYSICS row

    def run(self, steps: int) -> float:
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            self.pool.rollout(self.models, self.datas, self.state, self.ctrl, nstep=self.nstep, skip_checks=True,
                              state=self.out, sensordata=self.sens)
            self.state[:] = self.out[:, -1]
            fallen = self.state[:, self.z] < FALLEN_Z
            self.state[fallen] = self.s0
        self.cpu_rate = self.n * steps / max(time.process_time() - c0, 1e-9)
        return self.n * steps / (time.perf_counter() - t0)

    def close(self) -> None:
        self.pool.close()


class RawStepper:
    """The backend's ``step`` (and the state the env reads), fallen worlds put back standing."""

    def __init__(self, sim: str, num_envs: int, decimation: int, threads: int):
        model = g1.load_model()
        self.n = num_envs
        self.sim = make_sim_backend(sim, model, num_envs, decimation=decimation, device="cpu", num_threads=threads)
        key = model.key("stand")
        self.q0 = torch.as_tensor(key.qpos, dtype=torch.float32)
        self.ctrl = torch.as_tensor(g1.DEFAULT_JOINT_POS, dtype=torch.float32).repeat(num_envs, 1)
        self.sim.set_state(torch.arange(num_envs), self.q0.repeat(num_envs, 1), torch.zeros(num_envs, model.nv))

    def run(self, steps: int) -> float:
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            self.sim.step(self.ctrl)
            st = self.sim.state
            ids = (st.qpos[:, 2] < FALLEN_Z).nonzero().squeeze(-1)
            if ids.numel():
                self.sim.set_state(ids, self.q0.repeat(len(ids), 1), torch.zeros(len(ids), st.qvel.shape[1]))
        self.cpu_rate = self.n * steps / max(time.process_time() - c0, 1e-9)
        return self.n * steps / (time.perf_counter() - t0)

    def close(self) -> None:
        self.sim.close()


class EnvStepper:
    def __init__(self, sim: str, num_envs: int, threads: int, seed: int = 0):
        self.env = G1TrackingEnv(None, num_envs=num_envs, config=G1TrackingEnvConfig(sim=sim, num_threads=threads), seed=seed)
        self.td = self.env.reset()
        self.zero = torch.zeros(num_envs, g1.NUM_JOINTS)
        self.n = num_envs

    def run(self, steps: int) -> float:
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            self.td.set("action", self.zero.clone())
            _, self.td = self.env.step_and_maybe_reset(self.td)
        self.cpu_rate = self.n * steps / max(time.process_time() - c0, 1e-9)
        return self.n * steps / (time.perf_counter() - t0)

    def close(self) -> None:
        self.env.close()


def _timed(variants: dict, steps: int, repeats: int) -> dict[str, list[float]]:
    for v in variants.values():
        v.run(2)  # warm-up
    rates = {k: [] for k in variants}
    cpu = {k: [] for k in variants}
    for _ in range(repeats):
        for k, v in variants.items():
            rates[k].append(v.run(steps))
            cpu[k].append(v.cpu_rate)
    return rates, cpu


def _fmt(xs: list[float]) -> str:
    return f"{statistics.median(xs):8.0f} [{min(xs):.0f}-{max(xs):.0f}]"


def _ratio(a: list[float], b: list[float]) -> str:
    r = [x / y for x, y in zip(a, b)]
    return f"{statistics.median(r):.2f} [{min(r):.2f}-{max(r):.2f}]"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=int, nargs="+", default=[64, 256, 1024])
    p.add_argument("--sims", nargs="+", default=["mujoco", "mujoco_threads"], help="backends (SIM_BACKENDS names)")
    p.add_argument("--steps", type=int, default=4, help="control steps per timed block (short: noise hits all alike)")
    p.add_argument("--repeats", type=int, default=11, help="alternating rounds")
    p.add_argument("--threads", type=int, default=0, help="0 = all cores")
    p.add_argument("--scaling-n", type=int, default=256, help="N of the 1 -> 2 thread scaling (0 = skip)")
    args = p.parse_args()
    torch.set_num_threads(1)
    threads = args.threads or os.cpu_count() or 1
    dec = g1.DECIMATION
    print(f"rgmt env throughput | torch {torch.__version__} | mujoco {mujoco.__version__} | threads {threads} "
          f"| decimation {dec} | {args.repeats} rounds x {args.steps} steps | env-steps/s median [min-max]")
    for n in args.num_envs:
        variants = {"rollout": RolloutStepper(n, dec, threads)}
        for s in args.sims:
            variants[f"raw {s}"] = RawStepper(s, n, dec, threads)
            variants[f"env {s}"] = EnvStepper(s, n, threads)
        rates, cpu = _timed(variants, args.steps, args.repeats)
        print(f"N = {n}")
        for k, r in rates.items():
            ratio = "" if k == "rollout" else (f"  x rollout {_ratio(r, rates['rollout'])}"
                                               f" | per CPU-second x rollout {_ratio(cpu[k], cpu['rollout'])}")
            print(f"  {k:<22} {_fmt(r)}{ratio}", flush=True)
        first = args.sims[0]
        for s in args.sims[1:]:  # the backends head to head, per round
            print(f"  {first} / {s}: raw {_ratio(rates[f'raw {first}'], rates[f'raw {s}'])}, "
                  f"env {_ratio(rates[f'env {first}'], rates[f'env {s}'])}")
        for v in variants.values():
            v.close()
    if args.scaling_n and threads >= 2:
        n, sim = args.scaling_n, args.sims[0]
        variants = {"rollout 1": RolloutStepper(n, dec, 1), "rollout 2": RolloutStepper(n, dec, 2),
                    f"env {sim} 1": EnvStepper(sim, n, 1), f"env {sim} 2": EnvStepper(sim, n, 2)}
        rates, _ = _timed(variants, args.steps, args.repeats)
        roll, env = _ratio(rates["rollout 2"], rates["rollout 1"]), _ratio(rates[f"env {sim} 2"], rates[f"env {sim} 1"])
        rel = [(e2 / e1) / (r2 / r1) for e1, e2, r1, r2 in
               zip(rates[f"env {sim} 1"], rates[f"env {sim} 2"], rates["rollout 1"], rates["rollout 2"])]
        print(f"1 -> 2 threads at N = {n}")
        for k, r in rates.items():
            print(f"  {k:<22} {_fmt(r)}")
        print(f"  scaling rollout {roll} | env {sim} {env} | env / rollout scaling "
              f"{statistics.median(rel):.2f} [{min(rel):.2f}-{max(rel):.2f}]")
        for v in variants.values():
            v.close()


if __name__ == "__main__":
    main()
