"""MuJoCo Warp: raw physics stepping vs the env on top of it, same model, same graph, same N.

    python benchmarks/warp_throughput.py [--device cuda] [--num-envs 1024 4096 8192] [--steps 50]

For each N, one ``G1TrackingEnv(sim="warp")`` (bundled clips, default config: fall recovery on, so
the recovery bank is live) and, alternating in the same process:

* raw physics: the backend's captured control step alone (``decimation`` x ``mjw.step`` plus the
  contact forces and the bank's steps: the very graph the env replays), env-steps/s = N x replays / s;
* backend step: ``sim.step`` (the graph + control copy + divergence/overflow checks);
* env: ``env.step_and_maybe_reset`` with zero actions (PD on the reference, observations, rewards,
  terminations, partial resets, recovery starts from the bank).

Prints medians over ``--repeats`` rounds and the env/raw ratio. On CUDA each timed block ends with
``torch.cuda.synchronize()``. Defaults: N = 1024, 4096, 8192 on CUDA; 4, 16 on Warp's CPU device.
``--baseline mujoco`` (default on CPU) also times the same env on that CPU backend, alternating in
the same rounds, and prints warp env / baseline env.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import torch

from rgmt.envs import G1TrackingEnv, G1TrackingEnvConfig


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def measure(num_envs: int, device: torch.device, steps: int, repeats: int, warmup: int, baseline: str | None = None) -> dict:
    env = G1TrackingEnv(None, num_envs=num_envs, device=device, config=G1TrackingEnvConfig(sim="warp"), seed=0)
    base = None
    if baseline:
        base = G1TrackingEnv(None, num_envs=num_envs, device="cpu", config=G1TrackingEnvConfig(sim=baseline), seed=0)
        td_base = base.reset()
    sim = env.sim
    td = env.reset()
    zero = torch.zeros(num_envs, 29, device=device)
    for _ in range(warmup):  # compiles, captures the graphs, fills the recovery bank
        _, td = env.step_and_maybe_reset(td.set("action", zero))
    ctrl = sim.v["ctrl"].clone()
    key = ("step", sim._bank_live and sim.recovery == "bank")

    def raw():
        for _ in range(steps):
            sim._launch(sim._physics, key=key)

    def backend():
        for _ in range(steps):
            sim.step(ctrl)

    def env_steps():
        nonlocal td
        for _ in range(steps):
            _, td = env.step_and_maybe_reset(td.set("action", zero))

    def base_steps():
        nonlocal td_base
        for _ in range(steps):
            _, td_base = base.step_and_maybe_reset(td_base.set("action", torch.zeros(num_envs, 29)))

    blocks = [("raw", raw), ("backend", backend), ("env", env_steps)] + ([("baseline", base_steps)] if base else [])
    rates: dict[str, list[float]] = {name: [] for name, _ in blocks}
    for _ in range(repeats):  # alternate, so drifts hit all alike
        for name, fn in blocks:
            _sync(device)
            t0 = time.perf_counter()
            fn()
            _sync(device)
            rates[name].append(num_envs * steps / (time.perf_counter() - t0))
    env.close()
    if base:
        base.close()
    med = {k: statistics.median(v) for k, v in rates.items()}
    out = {"num_envs": num_envs, "device": str(device), **{f"{k}_steps_per_s": v for k, v in med.items()},
           "env_over_raw": med["env"] / med["raw"], "bank_size": sim.bank_size}
    if base:
        out["baseline"] = baseline
        out["env_over_baseline_env"] = med["env"] / med["baseline"]
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--num-envs", type=int, nargs="+", default=None)
    p.add_argument("--steps", type=int, default=None, help="control steps per timed block (default 50 CUDA, 5 CPU)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--warmup", type=int, default=None, help="env steps before timing (default 30 CUDA, 3 CPU)")
    p.add_argument("--json", default=None, help="also write the results to this file")
    p.add_argument("--baseline", default=None, help="CPU backend timed alongside (default: mujoco on CPU, none on CUDA; 'none')")
    args = p.parse_args()
    device = torch.device(args.device)
    cuda = device.type == "cuda"
    sizes = args.num_envs or ([1024, 4096, 8192] if cuda else [4, 16])
    steps = args.steps or (50 if cuda else 5)
    warmup = args.warmup if args.warmup is not None else (30 if cuda else 3)
    baseline = args.baseline or (None if cuda else "mujoco")
    baseline = None if baseline == "none" else baseline
    if not cuda:
        torch.set_num_threads(1)
    name = torch.cuda.get_device_name(device) if cuda else "Warp CPU device"
    print(f"MuJoCo Warp throughput | {name} | {steps} control steps x {args.repeats} rounds | env-steps/s (medians)")
    extra = f" {'env (' + baseline + ')':>16} {'warp/' + baseline:>12}" if baseline else ""
    print(f"{'N':>6} {'raw physics':>12} {'backend step':>13} {'env':>10} {'env/raw':>8}{extra}")
    results = []
    for n in sizes:
        r = measure(n, device, steps, args.repeats, warmup, baseline)
        results.append(r)
        tail = f" {r['baseline_steps_per_s']:>16.0f} {r['env_over_baseline_env']:>12.3f}" if baseline else ""
        print(f"{n:>6} {r['raw_steps_per_s']:>12.0f} {r['backend_steps_per_s']:>13.0f} {r['env_steps_per_s']:>10.0f} {r['env_over_raw']:>8.2f}{tail}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
