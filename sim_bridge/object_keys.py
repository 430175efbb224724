"""What follows from an object's key alone: stable random numbers and its train / val / test split (SHA-256, never
Python's hash(), so every machine and process agrees). The object sets (`objects`, `household`) build on it."""
from __future__ import annotations

import hashlib
import struct
from typing import Sequence


def unit_floats(key: str, n: int) -> list[float]:
    """n numbers in [0, 1) derived from SHA-256 of ``key`` (stable everywhere)."""
    out: list[float] = []
    counter = 0
    while len(out) < n:
        digest = hashlib.sha256(f"{key}#{counter}".encode("utf-8")).digest()
        out.extend(v / 2.0 ** 64 for v in struct.unpack(">4Q", digest))
        counter += 1
    return out[:n]


def split_of(key: str, fractions: Sequence[float] = (0.7, 0.15, 0.15)) -> str:
    """'train' | 'val' | 'test' for a key, from the first 8 bytes of its SHA-256 (stable; never Python's hash())."""
    fr = [float(f) for f in fractions]
    if len(fr) != 3 or min(fr) < 0 or abs(sum(fr) - 1.0) > 1e-6:
        raise ValueError(f"split fractions must be 3 non-negative numbers summing to 1, got {tuple(fractions)}")
    x = int.from_bytes(hashlib.sha256(key.encode("utf-8")).digest()[:8], "big") / 2.0 ** 64
    if x < fr[0]:
        return "train"
    return "val" if x < fr[0] + fr[1] else "test"


def category_of(key: str) -> str:
    """The category of an object key: ``household/<category>/NNNN`` -> category; other sources -> the source
    (``random_urdfs/012`` -> ``random_urdfs``)."""
    parts = key.split("/")
    return parts[1] if parts[0] == "household" and len(parts) >= 3 else parts[0]
