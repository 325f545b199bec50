"""Counter-based random numbers: one independent stream per learner, whatever the batch size.

A batched run of B learners must give learner b exactly what a run of learner b alone gives. A
shared ``torch.Generator`` cannot do that (the draws of one learner depend on how many others share
the generator), so the learner draws its uniforms from a stateless hash of
``(seed_b, stream, counter)``, the approach of JAX's keys and of Philox/Random123 counters.

The hash is Chris Wellons' ``lowbias32`` mixer, applied three times, in int64 arithmetic on 32-bit
words (the 32x32-bit products are split so nothing overflows int64); it runs on any device.
Resolution of the uniforms: 2^-32. Counters must stay below 2^32.
"""

from __future__ import annotations

import torch

_MASK32 = 0xFFFFFFFF

#: Named streams, so that different uses of randomness never share numbers.
STREAM_ACTION = 1
STREAM_TRANSITION = 2
STREAM_EXPLORE = 3
STREAM_EXPLORE_ACTION = 4


def _mul32(x: torch.Tensor, m: int) -> torch.Tensor:
    """(x * m) mod 2^32 for x in [0, 2^32), m < 2^32, without overflowing int64."""
    lo = x & 0xFFFF
    hi = x >> 16
    return (lo * m + (((hi * m) & 0xFFFF) << 16)) & _MASK32


def mix32(x: torch.Tensor) -> torch.Tensor:
    """The lowbias32 bijection on 32-bit words held in int64 tensors."""
    x = x ^ (x >> 16)
    x = _mul32(x, 0x7FEB352D)
    x = x ^ (x >> 15)
    x = _mul32(x, 0x846CA68B)
    return x ^ (x >> 16)


def stream_key(seed: torch.Tensor, stream: int) -> torch.Tensor:
    """A 32-bit key (int64 ``[...]``) per seed (int64 ``[...]``) and stream id."""
    seed = seed.to(torch.int64)
    lo = seed & _MASK32
    hi = (seed >> 32) & _MASK32
    key = mix32(lo ^ ((stream * 0x9E3779B9) & _MASK32))
    return mix32(key ^ hi)


def uniform(key: torch.Tensor, counter: int | torch.Tensor, dtype=torch.float64) -> torch.Tensor:
    """Uniform numbers in [0, 1), one per key, for the given counter (a step index below 2^32).

    ``key`` int64 ``[...]`` from :func:`stream_key`; ``counter`` an int or an int64 tensor
    broadcastable to ``key``. Same key and counter, same number, on every device.
    """
    if isinstance(counter, int):
        c = (counter * 0x85EBCA6B) & _MASK32
    else:
        c = _mul32(counter.to(torch.int64) & _MASK32, 0x85EBCA6B)
    h = mix32(mix32(key ^ c) ^ ((key << 7) & _MASK32))
    return h.to(dtype) * (1.0 / 4294967296.0)
