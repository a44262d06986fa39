"""Released trackers (peers) evaluated beside rgmt's policies under the same protocol.

Peer files (policies, models, meshes) are never part of rgmt: each peer reads them from a
folder, by default ``$RGMT_PEERS_DIR/<name>`` or else ``<project root>/../shared/peers/<name>``.
"""

from __future__ import annotations

import argparse
import copy
import os
from dataclasses import dataclass
from pathlib import Path

from rgmt.evaluation.peers.base import Peer, PeerError, ReferenceFrames, evaluate_peer
from rgmt.evaluation.peers.twist2 import Twist2, Twist2Config, Twist2Observation

__all__ = ["Peer", "PeerError", "ReferenceFrames", "evaluate_peer", "Twist2", "Twist2Config", "Twist2Observation", "PEERS", "PeerUnderTest",
           "default_peer_dir", "make_peer", "resolve_peers", "add_peer_arguments", "peers_from_args"]

PEERS = {"twist2": Twist2}


def default_peer_dir(name: str) -> Path:
    """Where peer ``name``'s files are looked for when no folder is given."""
    root = os.environ.get("RGMT_PEERS_DIR")
    base = Path(root) if root else Path(__file__).resolve().parents[3].parent / "shared" / "peers"
    return base / name


def make_peer(name: str, peer_dir: str | Path | None = None, config=None) -> Peer:
    if name not in PEERS:
        raise ValueError(f"unknown peer {name!r}; known peers: {sorted(PEERS)}")
    return PEERS[name](default_peer_dir(name) if peer_dir is None else peer_dir, config)


@dataclass
class PeerUnderTest:
    """A named peer, next to :class:`rgmt.evaluation.policies.PolicyUnderTest` in reports and sweeps."""

    name: str
    peer: Peer


def resolve_peers(names=(), dirs=(), configs: dict | None = None) -> list[PeerUnderTest]:
    """The peers of a command line: ``--peer NAME`` each with the ``--peer-dir`` of the same
    position (missing ones: :func:`default_peer_dir`) and ``configs[NAME]`` (default: the peer's own)."""
    names, dirs, configs = list(names), list(dirs), configs or {}
    if len(dirs) > len(names):
        raise ValueError(f"{len(dirs)} --peer-dir for {len(names)} --peer; give one folder per peer, in the same order")
    out, seen = [], set()
    for i, name in enumerate(names):
        peer = make_peer(name, dirs[i] if i < len(dirs) else None, copy.deepcopy(configs.get(name)))
        label, k = name, 2
        while label in seen:
            label, k = f"{name}#{k}", k + 1
        seen.add(label)
        out.append(PeerUnderTest(label, peer))
    return out


def add_peer_arguments(parser: argparse.ArgumentParser) -> None:
    """``--peer``, ``--peer-dir`` and one ``--NAME.FIELD`` flag per field of each peer's config
    (e.g. ``--twist2.physics_dt 0.005``), as a recipe's command line offers them."""
    from rgmt.training.config import add_config_arguments  # the training CLI's flag builder

    parser.add_argument("--peer", action="append", default=[], choices=sorted(PEERS), help="a released tracker to evaluate beside (repeatable)")
    parser.add_argument("--peer-dir", action="append", default=[], metavar="PATH",
                        help="folder of the peer's files, one per --peer in the same order (default: $RGMT_PEERS_DIR/NAME or ../shared/peers/NAME)")
    for name, peer in PEERS.items():
        add_config_arguments(parser.add_argument_group(f"{name} (with --peer {name})"), peer.config_type(), prefix=f"{name}.")


def peers_from_args(args: argparse.Namespace) -> list[PeerUnderTest]:
    """The peers of :func:`add_peer_arguments`' flags; a ``--NAME.FIELD`` flag without ``--peer NAME`` is an error."""
    from rgmt.training.config import apply_overrides

    configs = {}
    for name, peer in PEERS.items():
        cfg = peer.config_type()
        changed = apply_overrides(cfg, args, prefix=f"{name}.")
        if changed and name not in args.peer:
            raise ValueError(f"{', '.join('--' + c for c in changed)} given without --peer {name}")
        configs[name] = cfg
    return resolve_peers(args.peer, args.peer_dir, configs)
