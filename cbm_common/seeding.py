"""Seeding conventions.

Every stochastic API takes ``seed: int | numpy.random.Generator | numpy.random.SeedSequence | None``.
Parallel work never shares a generator: the parent :class:`~numpy.random.SeedSequence` is spawned
into one child per *work item* (not per worker), so a result is the same whatever the number of
workers.
"""

from __future__ import annotations

import numpy as np

__all__ = ["as_generator", "as_seed_sequence", "spawn"]

SeedLike = int | np.random.Generator | np.random.SeedSequence | None


def as_seed_sequence(seed: SeedLike) -> np.random.SeedSequence:
    """Return a :class:`SeedSequence` for ``seed`` (a Generator contributes fresh entropy from itself)."""
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, np.random.Generator):
        return np.random.SeedSequence(int(seed.integers(0, 2**63 - 1)))
    if seed is None:
        return np.random.SeedSequence()
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
        return np.random.SeedSequence(int(seed))
    raise ValueError(f"seed: must be a non-negative int, Generator, SeedSequence or None (got {seed!r})")


def as_generator(seed: SeedLike) -> np.random.Generator:
    """Return a :class:`numpy.random.Generator`; a Generator passes through unchanged."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(as_seed_sequence(seed))


def spawn(seed: SeedLike, n: int) -> list[np.random.SeedSequence]:
    """Spawn ``n`` independent child seed sequences, one per work item."""
    return as_seed_sequence(seed).spawn(int(n))
