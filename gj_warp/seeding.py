"""Seeds: any non-negative int, as gymnasium takes them, folded where a consumer takes fewer bits.

gymnasium's ``reset(seed=...)`` takes every non-negative int (its np_random goes through NumPy's SeedSequence),
SB3's ``VecEnv.seed()`` draws uint32 seeds and rl-zoo3 draws them up to 2**32 - 1. The consumers take fewer bits:
the kernels' counter-based streams start from ``wp.rand_init(seed: int32, ...)`` and the per-env seed lives in an
int32 tensor (kernels/reset.py), ``np.random.seed`` takes 32 bits and torch's generators 64.

A seed that already fits a consumer reaches it unchanged, so every stream of a seed below 2**31 stays as it was,
bit for bit. A larger seed is folded into the consumer's range by a hash (the low bits of BLAKE2b of its bytes):
deterministic on every machine, Python and process, so env i's episode e is still a function of
(seed, i, e) alone. Two large seeds can fold to the same stream, with a chance of about 2**-31 per pair for
the kernels' seed; a folded seed is itself a seed that restarts the same stream (the episode logs record it).
"""

from __future__ import annotations

import hashlib

import numpy as np

from gj_warp.errors import ConfigError

KERNEL_SEED_BITS = 31
"""The kernels' seed is a non-negative int32 (SimState.seed)."""


def check_seed(seed, name: str = "seed") -> int:
    """``seed`` (a Python or NumPy int, not a bool) as a Python int, or a ConfigError naming what is allowed."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or int(seed) < 0:
        raise ConfigError(f"{name} must be a non-negative int; got {seed!r}")
    return int(seed)


def fold_seed(seed: int, bits: int) -> int:
    """``seed`` itself below 2**bits; above, the low ``bits`` bits of the BLAKE2b hash of its little-endian bytes."""
    if seed < 1 << bits:
        return seed
    raw = seed.to_bytes((seed.bit_length() + 7) // 8, "little")
    digest = hashlib.blake2b(raw, digest_size=8, person=b"gj_warp seed").digest()
    return int.from_bytes(digest, "little") & ((1 << bits) - 1)


def kernel_seed(seed: int) -> int:
    """The kernels' 31-bit seed of ``seed`` (SimState.seed): ``seed`` itself below 2**31."""
    return fold_seed(seed, KERNEL_SEED_BITS)
