"""Shared helpers of the input-robustness tests."""

import numpy as np
import pytest


def mutate(good: bytes, rng: np.random.Generator, max_edits: int = 6) -> bytes:
    """A randomly damaged copy of ``good``: byte flips, truncations and insertions."""
    data = bytearray(good)
    for _ in range(int(rng.integers(1, max_edits + 1))):
        kind = int(rng.integers(3))
        pos = int(rng.integers(len(data)))
        if kind == 0:
            data[pos] = int(rng.integers(256))
        elif kind == 1:
            del data[pos:]
        else:
            data[pos:pos] = bytes(rng.integers(0, 256, int(rng.integers(1, 32))).tolist())
        if not data:
            break
    return bytes(data)


@pytest.fixture
def mutated():
    return mutate
