"""CleanRL-style PPO on rgmt's gymnasium vector env: one file, plain torch, no TorchRL.

    python examples/cleanrl_ppo.py --num-envs 64 --iterations 100

The env is ``gymnasium.make_vec("rgmt/G1Tracking-v0", ...)`` (one batched simulator) in
:class:`rgmt.envs.TorchVectorEnv` for torch tensors. It autoresets in the same step
(``metadata["autoreset_mode"]`` is SAME_STEP): a finished row's returned observation already
starts its next episode, so truncated rows bootstrap from ``info["final_obs"]``.
"""

import argparse

import gymnasium
import torch
from torch import nn

import rgmt.envs  # noqa: F401 - registers rgmt/G1Tracking-v0
from rgmt.envs import TorchVectorEnv


def mlp(sizes, out_std=1.0):
    layers = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.ELU()]
    layers = layers[:-1]
    nn.init.orthogonal_(layers[-1].weight, out_std)
    return nn.Sequential(*layers)


class Agent(nn.Module):
    """Actor on proprio + command, critic also on the privileged state (asymmetric)."""

    def __init__(self, space, action_dim, hidden=256):
        super().__init__()
        d = {k: space[k].shape[-1] for k in ("proprio", "command", "privileged")}
        self.actor = mlp([d["proprio"] + d["command"], hidden, hidden, action_dim], 0.01)
        self.critic = mlp([sum(d.values()), hidden, hidden, 1])
        self.log_std = nn.Parameter(torch.full((action_dim,), -1.2))

    def value(self, obs):
        return self.critic(torch.cat([obs["proprio"], obs["command"], obs["privileged"]], -1)).squeeze(-1)

    def dist(self, obs):
        loc = self.actor(torch.cat([obs["proprio"], obs["command"]], -1))
        return torch.distributions.Normal(loc, self.log_std.exp())


def main(argv=None) -> list[float]:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=24)
    p.add_argument("--iterations", type=int, default=100)
    p.add_argument("--epochs", type=int, default=5)
    p.add_argument("--minibatches", type=int, default=4)
    p.add_argument("--hidden", type=int, default=256)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--lmbda", type=float, default=0.95)
    p.add_argument("--motions", nargs="*", default=None)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.manual_seed(args.seed)
    envs = TorchVectorEnv(gymnasium.make_vec("rgmt/G1Tracking-v0", num_envs=args.num_envs, motions=args.motions or None))
    agent = Agent(envs.single_observation_space, envs.single_action_space.shape[0], args.hidden)
    optim = torch.optim.Adam(agent.parameters(), lr=args.lr, eps=1e-5)
    T, N = args.steps, args.num_envs
    obs, _ = envs.reset(seed=args.seed)
    mean_rewards = []
    for it in range(args.iterations):
        buf = {k: [] for k in ("obs", "act", "logp", "val", "rew", "done")}
        raw_reward = 0.0
        with torch.no_grad():
            for _ in range(T):
                d = agent.dist(obs)
                act = d.sample()
                buf["obs"].append(obs), buf["act"].append(act), buf["logp"].append(d.log_prob(act).sum(-1))
                buf["val"].append(agent.value(obs))
                obs, rew, term, trunc, info = envs.step(act)
                raw_reward += rew.mean().item() / T
                if trunc.any():  # time limit / end of clip: bootstrap from the finished episode's last state
                    rew = rew + args.gamma * agent.value(info["final_obs"]) * (trunc & ~term)
                buf["rew"].append(rew), buf["done"].append((term | trunc).float())
            # GAE over [T, N]
            next_val, adv, last = agent.value(obs), torch.zeros(T, N), torch.zeros(N)
            for t in reversed(range(T)):
                nv = next_val if t == T - 1 else buf["val"][t + 1]
                nonterminal = 1.0 - buf["done"][t]
                delta = buf["rew"][t] + args.gamma * nv * nonterminal - buf["val"][t]
                adv[t] = last = delta + args.gamma * args.lmbda * nonterminal * last
        flat = lambda x: torch.stack(x).reshape(T * N, *torch.stack(x).shape[2:])  # noqa: E731
        b_obs = {k: flat([o[k] for o in buf["obs"]]) for k in ("proprio", "command", "privileged")}
        b_act, b_logp, b_adv = flat(buf["act"]), flat(buf["logp"]), adv.reshape(-1)
        b_ret = b_adv + flat(buf["val"])
        for _ in range(args.epochs):
            for idx in torch.randperm(T * N).chunk(args.minibatches):
                mb = {k: v[idx] for k, v in b_obs.items()}
                ratio = (agent.dist(mb).log_prob(b_act[idx]).sum(-1) - b_logp[idx]).exp()
                a = (b_adv[idx] - b_adv[idx].mean()) / (b_adv[idx].std() + 1e-8)
                pg = -torch.min(ratio * a, ratio.clamp(0.8, 1.2) * a).mean()
                v_loss = 0.5 * (agent.value(mb) - b_ret[idx]).pow(2).mean()
                loss = pg + v_loss - 0.005 * agent.dist(mb).entropy().sum(-1).mean()
                optim.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), 1.0)
                optim.step()
        mean_rewards.append(raw_reward)
        print(f"iter {it:4d}  reward/step {mean_rewards[-1]:+.3f}  episodes ended {int(torch.stack(buf['done']).sum())}")
    envs.close()
    return mean_rewards


if __name__ == "__main__":
    main()
