"""Released trackers (peers) evaluated beside rgmt's policies under the same protocol.

Peer files (policies, models, meshes) are never part of rgmt: each peer reads them from a
folder, by default ``$RGMT_PEERS_DIR/<name>`` or else ``<project root>/../shared/peers/<name>``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from rgmt.evaluation.peers.base import Peer, PeerError, ReferenceFrames, evaluate_peer
from rgmt.evaluation.peers.twist2 import Twist2, Twist2Config, Twist2Observation

__all__ = ["Peer", "PeerError", "ReferenceFrames", "evaluate_peer", "Twist2", "Twist2Config", "Twist2Observation", "PEERS", "PeerUnderTest",
           "default_peer_dir", "make_peer", "resolve_peers"]

PEERS = {"twist2": Twist2}


def default_peer_dir(name: str) -> Path:
    """Where peer ``name``'s files are looked for when no folder is given."""
    root = os.environ.get("RGMT_PEERS_DIR")
    base = Path(root) if root else Path(__file__).resolve().parents[3].parent / "shared" / "peers"
    return base / name


def make_peer(name: str, peer_dir: str | Path | None = None) -> Peer:
    if name not in PEERS:
        raise ValueError(f"unknown peer {name!r}; known peers: {sorted(PEERS)}")
    return PEERS[name](default_peer_dir(name) if peer_dir is None else peer_dir)


@dataclass
class PeerUnderTest:
    """A named peer, next to :class:`rgmt.evaluation.policies.PolicyUnderTest` in reports and sweeps."""

    name: str
    peer: Peer


def resolve_peers(names=(), dirs=()) -> list[PeerUnderTest]:
    """The peers of a command line: ``--peer NAME`` each with the ``--peer-dir`` of the same
    position (missing ones: :func:`default_peer_dir`)."""
    names, dirs = list(names), list(dirs)
    if len(dirs) > len(names):
        raise ValueError(f"{len(dirs)} --peer-dir for {len(names)} --peer; give one folder per peer, in the same order")
    out, seen = [], set()
    for i, name in enumerate(names):
        peer = make_peer(name, dirs[i] if i < len(dirs) else None)
        label, k = name, 2
        while label in seen:
            label, k = f"{name}#{k}", k + 1
        seen.add(label)
        out.append(PeerUnderTest(label, peer))
    return out
