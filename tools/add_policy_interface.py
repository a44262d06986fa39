"""Record the policy interface in checkpoints written before rgmt recorded one, so that
``rgmt.load_policy`` loads them without building an env (the weights and everything else stay).

    python tools/add_policy_interface.py pretrained/*/policy.pt pretrained/ablations/*/policy.pt
"""

from __future__ import annotations

import sys

import torch


def main(paths: list[str]) -> int:
    from rgmt.checkpoint_io import load_checkpoint
    from rgmt.evaluation.policies import legacy_interface
    from rgmt.policy import load_policy
    from rgmt.training.checkpoint import save_checkpoint

    for path in paths:
        ckpt = load_checkpoint(path, require=("config", "actor"))
        if "action_scale" in ckpt.get("interface", {}):
            print(f"{path}: has one")
            continue
        ckpt.pop("interface", None)
        before = load_policy(path)
        ckpt["interface"] = legacy_interface(path, ckpt)
        save_checkpoint(path, ckpt)
        after = load_policy(path)
        assert "interface" in load_checkpoint(path)
        obs = before.observation_spec.rand((3,))
        same = torch.equal(before(obs.clone())["action"], after(obs.clone())["action"])
        print(f"{path}: interface recorded ({', '.join(ckpt['interface']['in_keys'])}); same actions: {same}")
        if not same:
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
