"""Random numbers that belong to a row's identity, not to its place in a batch.

An evaluation rolls many segments side by side. With one ``torch.Generator`` per batch, the noise
a segment sees depends on which segments sit beside it and on how many envs a batch holds: a 6-s
kick clip scored 100 % alone and 0 % beside any of five LAFAN1 clips (issue 53). Here every row
has a 32-bit key (for an evaluation: the segment's clip name, start frame, length and the seed,
:func:`segment_keys`) and a draw counter, and a draw is a hash of (key, counter, element): a
counter-based generator in the manner of Philox (Salmon et al. 2011, "Parallel random numbers: as
easy as 1, 2, 3"), with a 32-bit integer hash in place of its block cipher. A row's numbers then
depend only on its own key and how many draws it has made.

The hash works on int64 tensors holding 32-bit values; each multiplier is below 2**31, so no
product leaves int64 and the result is the same on every device. Its two multipliers and shifts
are the ``lowbias32`` parameters from C. Wellons' hash-prospector search
(https://github.com/skeeto/hash-prospector), a bijection on 32-bit words with low bias.

Training keeps its ``torch.Generator`` streams (the env makes exactly the ``torch.rand`` calls it
always made when no streams are set), so its runs and resumes are unchanged.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import torch
from torch import Tensor

M32 = 0xFFFFFFFF
_MUL1, _MUL2 = 0x21F0AAAD, 0x735A2D97  # hash-prospector's lowbias32 multipliers (both < 2**31)


def mix32(x: Tensor) -> Tensor:
    """A bijective 32-bit integer hash, elementwise on int64 tensors with values in [0, 2**32)."""
    x = x ^ (x >> 16)
    x = (x * _MUL1) & M32
    x = x ^ (x >> 15)
    x = (x * _MUL2) & M32
    return x ^ (x >> 15)


def text_key(text: str) -> int:
    """A stable 32-bit key of a string (CRC-32: the same in every process and on every machine)."""
    return zlib.crc32(text.encode("utf-8")) & M32


def combine_keys(*parts: Tensor | int) -> Tensor:
    """One key from several (each an int or an int64 tensor; broadcast): hashed in order."""
    key = torch.as_tensor(0x9E3779B9, dtype=torch.int64)
    for p in parts:
        p = torch.as_tensor(p, dtype=torch.int64) & M32
        key = mix32(mix32(key) ^ p)
    return key


def segment_keys(clip_names: Sequence[str], starts: Sequence[int], steps: Sequence[int], seed: int, device=None) -> Tensor:
    """A key per segment from what it is (its clip's name, first frame, length) and the seed:
    the same segment gets the same key in any motion set, batch or order."""
    names = torch.tensor([text_key(n) for n in clip_names], dtype=torch.int64)
    return combine_keys(names, torch.as_tensor(list(starts), dtype=torch.int64),
                        torch.as_tensor(list(steps), dtype=torch.int64), int(seed)).to(device)


class KeyedStreams:
    """U[0, 1) draws per row from ``keys`` [N]: ``uniform(shape, rows)`` gives [len(rows), *shape]
    and advances only those rows' counters. ``child(name)`` is an independent stream for another
    consumer (observation noise, command noise, the env's draws) on the same rows."""

    def __init__(self, keys: Tensor, name: str = ""):
        keys = torch.as_tensor(keys, dtype=torch.int64).reshape(-1)
        self.root = keys
        self.name = name
        self.keys = combine_keys(keys, text_key(name)) if name else keys & M32
        self.counter = torch.zeros_like(self.keys)
        self._children: dict[str, KeyedStreams] = {}

    @property
    def num_rows(self) -> int:
        return self.keys.numel()

    @property
    def device(self) -> torch.device:
        return self.keys.device

    def child(self, name: str) -> KeyedStreams:
        """The stream ``name`` of these rows (made once, then the same object: its counters go on)."""
        if name not in self._children:
            self._children[name] = KeyedStreams(self.root, f"{self.name}/{name}" if self.name else name)
        return self._children[name]

    def to(self, device) -> KeyedStreams:
        """These streams on ``device`` (the children start again from their keys)."""
        out = KeyedStreams(self.root.to(device), self.name)
        out.counter = self.counter.to(device)
        return out

    def _bits(self, shape: tuple[int, ...], rows: Tensor | None) -> Tensor:
        if rows is None:
            keys, counter = self.keys, self.counter
            self.counter = self.counter + 1
        else:
            rows = rows.to(self.device)
            keys, counter = self.keys[rows], self.counter[rows]
            self.counter = self.counter.index_add(0, rows, torch.ones_like(counter))
        width = 1
        for s in shape:
            width *= int(s)
        base = mix32(mix32(keys ^ counter))  # one word per (row, draw)
        j = torch.arange(width, dtype=torch.int64, device=self.device)
        return mix32(mix32(base[:, None] ^ j)).reshape(keys.numel(), *shape)

    def uniform(self, shape: tuple[int, ...] = (), rows: Tensor | None = None, dtype=torch.float32) -> Tensor:
        """U[0, 1) with 24 random bits, [k, *shape] for the ``rows`` (indices; None: every row)."""
        return (self._bits(tuple(shape), rows) >> 8).to(dtype) * (1.0 / (1 << 24))

    def randint(self, low: int, high: int, shape: tuple[int, ...] = (), rows: Tensor | None = None) -> Tensor:
        """Integers uniform in [low, high) (``torch.randint``'s convention)."""
        span = int(high) - int(low)
        return int(low) + (self._bits(tuple(shape), rows) % span)

    def state_dict(self) -> dict:
        return {"keys": self.root.clone(), "name": self.name, "counter": self.counter.clone()}

