"""Input validation shared by the public functions.

Every check raises ``TypeError`` (wrong type or dtype) or ``ValueError`` (wrong value, shape,
range or device) with a message that names the argument and the offending value. Checks that need
the data on the host (NaN, normalisation, ranges) call ``.item()``/``.any()`` and therefore sync;
the public functions run them, the hot loops of the learner call the unchecked ``_``-prefixed cores.
"""

from __future__ import annotations

import math

import torch

#: Rows of an amplitude table must satisfy | sum |alpha|^2 - 1 | <= NORM_TOLERANCE[dtype].
NORM_TOLERANCE = {torch.complex64: 1e-4, torch.complex128: 1e-10}


def check_tensor(x, name: str) -> torch.Tensor:
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    return x


def check_complex(x, name: str) -> torch.Tensor:
    check_tensor(x, name)
    if x.dtype not in (torch.complex64, torch.complex128):
        raise TypeError(f"{name} must be complex64 or complex128, got dtype {x.dtype}")
    return x


def check_finite(x: torch.Tensor, name: str) -> torch.Tensor:
    if x.is_floating_point() or x.is_complex():
        bad = ~torch.isfinite(x)
        if bad.any():
            idx = tuple(int(i) for i in bad.nonzero()[0])
            raise ValueError(f"{name} contains a non-finite value {x[idx].item()} at index {idx}")
    return x


def check_normalised(amplitudes: torch.Tensor, name: str = "amplitudes") -> torch.Tensor:
    """Rows of ``amplitudes`` (complex ``[..., A]``) must have unit norm within the dtype's tolerance."""
    check_complex(amplitudes, name)
    if amplitudes.ndim < 1 or amplitudes.shape[-1] < 1:
        raise ValueError(f"{name} must have shape [..., A] with A >= 1, got {tuple(amplitudes.shape)}")
    check_finite(amplitudes, name)
    if amplitudes.numel() == 0:
        return amplitudes
    norms = amplitudes.abs().square().sum(-1)
    err = (norms - 1).abs()
    tol = NORM_TOLERANCE[amplitudes.dtype]
    worst = int(err.argmax())
    if err.flatten()[worst] > tol:
        idx = tuple(int(i) for i in torch.unravel_index(torch.tensor(worst), norms.shape))
        raise ValueError(
            f"{name} rows must be normalised (sum |alpha|^2 = 1 within {tol}); row {idx} has "
            f"sum |alpha|^2 = {norms.flatten()[worst].item():.8g}"
        )
    return amplitudes


def check_index(x, name: str, upper: int, shape=None, device=None) -> torch.Tensor:
    """``x`` must be an integer tensor with values in ``[0, upper)``."""
    check_tensor(x, name)
    if x.dtype not in (torch.int64, torch.int32, torch.int16, torch.int8, torch.uint8):
        raise TypeError(f"{name} must be an integer tensor (int64), got dtype {x.dtype}")
    if shape is not None and tuple(x.shape) != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {tuple(x.shape)}")
    if device is not None and x.device != device:
        raise ValueError(f"{name} is on {x.device} but must be on {device}")
    if x.numel():
        lo, hi = int(x.min()), int(x.max())
        if lo < 0 or hi >= upper:
            bad = lo if lo < 0 else hi
            raise ValueError(f"{name} must lie in [0, {upper}), got {bad}")
    return x


def check_same_device(name_a: str, a: torch.Tensor, name_b: str, b: torch.Tensor) -> None:
    if a.device != b.device:
        raise ValueError(f"{name_a} is on {a.device} but {name_b} is on {b.device}")


def check_range(x, name: str, lo: float, hi: float, lo_open: bool = False, hi_open: bool = False):
    """Scalar or tensor ``x`` must lie in the interval lo..hi (open ends as flagged); NaN fails."""
    values = x if isinstance(x, torch.Tensor) else torch.tensor(float(x), dtype=torch.float64)
    if values.is_complex():
        raise TypeError(f"{name} must be real, got dtype {values.dtype}")
    values = values.to(torch.float64)
    if values.numel() == 0:
        return x
    if torch.isnan(values).any():
        raise ValueError(f"{name} must lie in {_interval(lo, hi, lo_open, hi_open)}, got nan")
    vmin, vmax = values.min().item(), values.max().item()
    below = vmin <= lo if lo_open else vmin < lo
    above = vmax >= hi if hi_open else vmax > hi
    if below or above:
        bad = vmin if below else vmax
        raise ValueError(f"{name} must lie in {_interval(lo, hi, lo_open, hi_open)}, got {bad:g}")
    return x


def check_phase(phi, name: str):
    """A phase must lie in [0, pi] (a float tolerance of 1e-12 absorbs ``math.pi`` round-off)."""
    values = phi if isinstance(phi, torch.Tensor) else torch.tensor(float(phi), dtype=torch.float64)
    return check_range(values, name, -1e-12, math.pi + 1e-12)


def _interval(lo, hi, lo_open, hi_open) -> str:
    return f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def check_iterations(iterations, batch: tuple, like: torch.Tensor) -> None:
    """L of Q^L: a Python int >= 0 or an integer tensor broadcastable to ``batch`` on ``like``'s device."""
    if isinstance(iterations, torch.Tensor):
        if iterations.is_floating_point() or iterations.is_complex() or iterations.dtype == torch.bool:
            raise TypeError(f"iterations must be an integer tensor or int, got dtype {iterations.dtype}")
        check_same_device("iterations", iterations, "amplitudes", like)
        try:
            torch.broadcast_shapes(iterations.shape, batch)
        except RuntimeError:
            raise ValueError(f"iterations of shape {tuple(iterations.shape)} does not broadcast to {batch}") from None
        if iterations.numel() and int(iterations.min()) < 0:
            raise ValueError(f"iterations must be >= 0, got {int(iterations.min())}")
    elif isinstance(iterations, bool) or not isinstance(iterations, int):
        raise TypeError(f"iterations must be an int or an integer tensor, got {type(iterations).__name__}")
    elif iterations < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations}")


def check_phases(phi1, phi2, batch: tuple, like: torch.Tensor) -> None:
    """phi1, phi2: floats or real tensors broadcastable to ``batch`` on ``like``'s device, in [0, pi]."""
    for name, phi in (("phi1", phi1), ("phi2", phi2)):
        if isinstance(phi, torch.Tensor):
            check_tensor(phi, name)
            check_same_device(name, phi, "amplitudes", like)
            try:
                torch.broadcast_shapes(phi.shape, batch)
            except RuntimeError:
                raise ValueError(f"{name} of shape {tuple(phi.shape)} does not broadcast to {batch}") from None
        check_phase(phi, name)
