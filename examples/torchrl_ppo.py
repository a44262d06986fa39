"""PPO on rgmt with stock TorchRL pieces: what a TorchRL user writes around rgmt's env, transforms
and actor-critic (no rgmt trainer involved).

    python examples/torchrl_ppo.py --num-envs 64 --iterations 100

rgmt supplies G1TrackingEnv, make_paper_transforms and make_actor_critic; TorchRL the rest.
"""

import argparse

import torch
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from rgmt.envs import G1TrackingEnv
from rgmt.modules import make_actor_critic
from rgmt.transforms import make_paper_transforms


def main(argv=None) -> list[float]:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=24, help="collected steps per env and iteration")
    p.add_argument("--iterations", type=int, default=100)
    p.add_argument("--epochs", type=int, default=5)
    p.add_argument("--minibatches", type=int, default=4)
    p.add_argument("--n-embd", type=int, default=128)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--motions", nargs="*", default=None, help="motion files/folders (default: the bundled clips)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.manual_seed(args.seed)

    base = G1TrackingEnv(args.motions or None, num_envs=args.num_envs, seed=args.seed)
    env = TransformedEnv(base, make_paper_transforms(base, seed=args.seed))
    check_env_specs(env, seed=args.seed)  # TorchRL's own checks pass on the default stack
    actor, critic = make_actor_critic(env.observation_spec, env.action_spec, n_embd=args.n_embd, init_log_std=-1.2)
    frames = args.num_envs * args.steps
    collector = Collector(env, actor, frames_per_batch=frames, total_frames=frames * args.iterations,
                          auto_register_policy_transforms=False)
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames), sampler=SamplerWithoutReplacement(),
                          batch_size=frames // args.minibatches)
    gae = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=True)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.005, normalize_advantage=True)
    loss.set_keys(value="state_value")
    gae.set_keys(value="state_value")
    optim = torch.optim.Adam(loss.parameters(), lr=args.lr)

    mean_rewards = []
    for i, batch in enumerate(collector):  # batch: [num_envs, steps]
        with torch.no_grad():
            gae(batch)  # before the loss: the asymmetric critic reads ("next", proprio/command/privileged)
        buffer.empty()
        buffer.extend(batch.reshape(-1))
        for _ in range(args.epochs * args.minibatches):
            out = loss(buffer.sample())
            total = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            optim.zero_grad()
            total.backward()
            torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
            optim.step()
        collector.update_policy_weights_()
        mean_rewards.append(batch["next", "reward"].mean().item())
        print(f"iter {i:4d}  reward/step {mean_rewards[-1]:+.3f}  episodes ended {int(batch['next', 'done'].sum())}")
    collector.shutdown()
    return mean_rewards


if __name__ == "__main__":
    main()
