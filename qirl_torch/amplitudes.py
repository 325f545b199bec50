"""Action amplitudes and measurement (Sec. II-B/C of Dong et al. 2012).

Each state holds |qa> = sum_x alpha_x |a_x> (eq. 6), a complex row ``[..., A]`` with
sum |alpha_x|^2 = 1 over the state's valid actions A(s). Invalid (masked) actions have amplitude
exactly zero, so they are never measured and no amplification can give them weight.
Measurement (the "collapse" of eq. 7) picks action x with probability |alpha_x|^2.
"""

from __future__ import annotations

import torch

from ._checks import check_complex, check_normalised, check_tensor


def uniform_amplitudes(action_mask: torch.Tensor, dtype: torch.dtype = torch.complex64, allow_empty: bool = False) -> torch.Tensor:
    """The uniform superposition over each row's valid actions: alpha_x = 1/sqrt(|A(s)|).

    Args:
        action_mask: bool ``[..., A]``, True where the action is valid. Every row needs one,
            unless ``allow_empty``: then rows without valid actions (terminal states, from which
            nothing is measured) are all zero.
        dtype: complex64 or complex128.

    Returns:
        complex ``[..., A]``, exactly zero on masked entries.
    """
    check_tensor(action_mask, "action_mask")
    if action_mask.dtype != torch.bool:
        raise TypeError(f"action_mask must be a bool tensor, got dtype {action_mask.dtype}")
    if dtype not in (torch.complex64, torch.complex128):
        raise TypeError(f"dtype must be complex64 or complex128, got {dtype}")
    if action_mask.ndim < 1:
        raise ValueError(f"action_mask must have shape [..., A], got {tuple(action_mask.shape)}")
    counts = action_mask.sum(-1, keepdim=True)
    if not allow_empty and (counts == 0).any():
        row = tuple(int(i) for i in (counts[..., 0] == 0).nonzero()[0])
        raise ValueError(f"action_mask row {row} has no valid action")
    real = torch.complex64 if dtype == torch.complex64 else torch.complex128
    value = counts.clamp_min(1).to(torch.float64).rsqrt()
    return torch.where(action_mask, value, 0.0).to(real)


def probabilities(amplitudes: torch.Tensor) -> torch.Tensor:
    """Selection probabilities |alpha_x|^2 (eq. 7): real ``[..., A]`` from complex ``[..., A]``."""
    check_complex(amplitudes, "amplitudes")
    return amplitudes.real.square() + amplitudes.imag.square()


def sample_categorical(probs: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Inverse-CDF sampling: row-wise categorical draws from uniforms, without checks.

    ``probs`` real ``[..., A]`` (need not sum to one; rows must have positive mass), ``u`` uniforms
    in [0, 1) of shape ``[...]``. Returns int64 ``[...]``. An entry of zero probability is never
    returned: the index counts the cumulative sums lying at or below ``u * total``, so it steps
    over zero-width bins, and is clamped to the last positive entry against round-off.
    """
    cdf = probs.to(torch.float64).cumsum(-1)
    threshold = u.to(torch.float64).unsqueeze(-1) * cdf[..., -1:]
    index = (cdf <= threshold).sum(-1)
    positive = probs > 0
    arange = torch.arange(probs.shape[-1], device=probs.device)
    last = torch.where(positive, arange, -1).amax(-1)
    return torch.minimum(index, last)


def measure(amplitudes: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """Measurement collapse (eq. 7): sample one action per row with probability |alpha_x|^2.

    Args:
        amplitudes: complex ``[..., A]``, rows normalised.
        generator: the ``torch.Generator`` the uniforms come from (on the amplitudes' device).

    Returns:
        int64 ``[...]``, the measured actions; masked (zero) entries are never chosen.
    """
    check_normalised(amplitudes)
    u = torch.rand(amplitudes.shape[:-1], generator=generator, dtype=torch.float64, device=amplitudes.device)
    return sample_categorical(probabilities(amplitudes), u)


def most_probable_action(amplitudes: torch.Tensor) -> torch.Tensor:
    """The greedy read-out of a table: argmax_x |alpha_x|^2 per row, ties to the lowest index.

    ``amplitudes`` complex ``[..., A]``; returns int64 ``[...]``.
    """
    return probabilities(amplitudes).argmax(-1)
