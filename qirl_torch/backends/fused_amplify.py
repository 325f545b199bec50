r"""A compiled ``amplify`` for large batches: the real-layout forms of :mod:`qirl_torch.backends.fused` under
``torch.compile``.

:func:`amplify_fast` is :func:`qirl_torch.amplify` (Q(U, chi, phi1, phi2)^L applied to each row)
without the input checks, computed by one compiled kernel on the ``(..., A, 2)`` real view of the
complex rows (Inductor generates no complex code):

* phi1 = phi2 = pi (Python floats, the paper's Grover operator): the closed form of eq. (12),
  :func:`qirl_torch.backends.fused.grover_real` (one atan2, sin, cos per row, a real scale per entry);
* any other phases: the general 2x2 algebra, :func:`qirl_torch.backends.fused.amplify_real`.

These are the same functions the learner's compiled step (``TabularLearner(backend="compiled")``)
inlines into its fused step. The readable :func:`qirl_torch.operator._amplify` stays the oracle:
the result agrees with it to a few float32 ulps (1e-6, tests/test_fast.py), not bit for bit
(other float64 formulas, and Inductor may reorder float32 sums). Without a C++ compiler the eager
real-layout function runs instead (same numbers to the same tolerance, slower).

Each (A, dtype, phase kind) compiles once (``dynamic=True`` on the batch dimension, so new batch
sizes do not recompile): 10-40 s on 2 CPU cores the first time.
"""

from __future__ import annotations

import math

import torch

from .fused import _compile, amplify_real, grover_real, phase_constants

_KERNELS: dict = {}


def _grover_kernel(row: torch.Tensor, action: torch.Tensor, iterations: torch.Tensor) -> torch.Tensor:
    power = row[..., 0].square() + row[..., 1].square()
    return grover_real(row, power, action, iterations)


def _general_kernel(row: torch.Tensor, action: torch.Tensor, iterations: torch.Tensor, consts: dict) -> torch.Tensor:
    power = row[..., 0].square() + row[..., 1].square()
    return amplify_real(row, power, action, iterations, consts)


def _kernel(kind: str):
    if kind not in _KERNELS:
        fn = _grover_kernel if kind == "grover" else _general_kernel
        _KERNELS[kind] = _compile(fn, dynamic=False)
    return _KERNELS[kind]


def amplify_fast(amplitudes: torch.Tensor, action: torch.Tensor, iterations, phi1=math.pi, phi2=math.pi) -> torch.Tensor:
    """Q(U, chi, phi1, phi2)^L of each row, compiled; no input checks (see :func:`qirl_torch.amplify`).

    Args:
        amplitudes: complex64/complex128 ``[..., A]``, normalised rows.
        action: int64 ``[...]`` in [0, A).
        iterations: L >= 0, int or integer tensor broadcastable to ``[...]``.
        phi1, phi2: floats or real tensors broadcastable to ``[...]`` in [0, pi].

    Returns:
        complex ``[..., A]`` of the input dtype, normalised, out of place.
    """
    batch, A = amplitudes.shape[:-1], amplitudes.shape[-1]
    row = torch.view_as_real(amplitudes.reshape(-1, A))
    n = row.shape[0]
    L = torch.as_tensor(iterations, device=amplitudes.device).expand(batch).reshape(n)
    act = action.reshape(n)
    if isinstance(phi1, float) and isinstance(phi2, float) and phi1 == math.pi and phi2 == math.pi:
        out = _kernel("grover")(row, act, L)
    else:
        f64 = dict(dtype=torch.float64, device=amplitudes.device)
        p1 = torch.as_tensor(phi1, **f64).expand(batch).reshape(n)
        p2 = torch.as_tensor(phi2, **f64).expand(batch).reshape(n)
        out = _kernel("general")(row, act, L, phase_constants(p1, p2))
    return torch.view_as_complex(out.contiguous()).reshape(*batch, A)


__all__ = ["amplify_fast"]
