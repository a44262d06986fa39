"""rgmt.load_policy and the guide "Use a released policy in your own code" (docs/guides/own-code.md):
a checkpoint loads without an env, acts as the env-built actor does, and every snippet of the guide runs."""

from __future__ import annotations

import re
import subprocess
import sys
import warnings

import pytest
import torch

from tests.scripts import REPO

GUIDE = REPO / "docs" / "guides" / "own-code.md"
RELEASES = sorted(str(p.relative_to(REPO)) for p in (REPO / "pretrained").rglob("policy.pt"))


def _legacy_actor(path):
    """The actor the way rgmt built it before the interface: from a one-env env's specs."""
    from rgmt.evaluation.policies import build_actor
    from rgmt.motion.library import MotionLibrary
    from rgmt.training.checkpoint import load_checkpoint
    from rgmt.training.config import TrainConfig
    from rgmt.training.environment import make_env

    ckpt = load_checkpoint(path)
    cfg = TrainConfig.from_dict(ckpt["config"])
    env = make_env(MotionLibrary.bundled(), 1, cfg.env, cfg.transforms)
    actor = build_actor(cfg, env)
    env.close()
    actor.load_state_dict(ckpt["actor"])
    return actor.eval()


def test_the_guides_snippets_run_in_order(monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", GUIDE.read_text(), flags=re.S)
    assert len(blocks) >= 4
    monkeypatch.chdir(REPO)
    namespace: dict = {}
    for i, code in enumerate(blocks):
        try:
            exec(compile(code, f"{GUIDE.name} snippet {i + 1}", "exec"), namespace)
        except Exception as err:  # name the snippet that broke
            raise AssertionError(f"snippet {i + 1} of {GUIDE} failed: {err!r}") from err


def test_loading_imports_nothing_from_the_env(smoke_checkpoint):
    code = ("import sys, rgmt\n"
            f"for path in {[*RELEASES, str(smoke_checkpoint)]!r}:\n"
            "    p = rgmt.load_policy(path)\n"
            "    assert p(p.observation_spec.zero())['action'].shape == (29,)\n"
            "    assert 'action' in p.out_keys and set(p.in_keys) == set(p.observation_spec.keys())\n"
            "print(sorted(m for m in sys.modules if m.startswith('rgmt.envs') or m == 'rgmt.motion.library'))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "[]"
    assert "records no policy interface" not in out.stderr


@pytest.mark.parametrize("which", ["release", "smoke"])
def test_the_action_is_the_env_built_actors(which, smoke_checkpoint):
    import rgmt

    path = str(REPO / RELEASES[0]) if which == "release" else str(smoke_checkpoint)
    policy, legacy = rgmt.load_policy(path), _legacy_actor(path)
    torch.manual_seed(0)
    obs = policy.observation_spec.rand((5,))
    with torch.no_grad():
        assert torch.equal(policy(obs.clone())["action"], legacy(obs.clone())["action"])


def test_a_checkpoint_from_before_the_interface_loads_and_warns_once(smoke_checkpoint, tmp_path, monkeypatch):
    import rgmt
    import rgmt.policy

    old = torch.load(smoke_checkpoint, weights_only=False)
    old.pop("interface")
    path = tmp_path / "old.pt"
    torch.save(old, path)
    monkeypatch.setattr(rgmt.policy, "_warned_legacy", False)
    with pytest.warns(UserWarning, match="records no policy interface"):
        policy = rgmt.load_policy(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = rgmt.load_policy(path)  # said once
    new = rgmt.load_policy(smoke_checkpoint)
    assert policy.interface == new.interface == again.interface
    obs = new.observation_spec.rand((2,))
    with torch.no_grad():
        assert torch.equal(policy(obs.clone())["action"], new(obs.clone())["action"])


def test_files_that_are_not_policies_are_named_in_the_error(tmp_path):
    import rgmt
    from rgmt.errors import CheckpointError

    bad = tmp_path / "notes.pt"
    bad.write_text("not a checkpoint")
    with pytest.raises(CheckpointError, match="notes.pt"):
        rgmt.load_policy(bad)
    torch.save({"config": {}, "actor": {}, "interface": {"version": 99}}, tmp_path / "future.pt")
    with pytest.raises(CheckpointError, match="version 99"):
        rgmt.load_policy(tmp_path / "future.pt")
