"""Uniform initialisation, probabilities and measurement (eq. 7)."""

import numpy as np
import pytest
import torch
from scipy import stats

from qirl_torch import measure, most_probable_action, probabilities, sample_categorical, uniform_amplitudes


def test_uniform_over_valid_actions_masked_exactly_zero():
    mask = torch.tensor([[True, True, False, True], [True, False, False, False]])
    amps = uniform_amplitudes(mask)
    assert amps.dtype == torch.complex64
    torch.testing.assert_close(probabilities(amps), torch.tensor([[1 / 3, 1 / 3, 0, 1 / 3], [1.0, 0, 0, 0]]))
    assert torch.equal(amps[~mask], torch.zeros_like(amps[~mask]))


def test_uniform_rejects_empty_rows_and_bad_dtypes():
    with pytest.raises(ValueError, match=r"row \(1,\) has no valid action"):
        uniform_amplitudes(torch.tensor([[True, False], [False, False]]))
    with pytest.raises(TypeError, match="bool"):
        uniform_amplitudes(torch.ones(2, 3))
    with pytest.raises(TypeError, match="complex64 or complex128"):
        uniform_amplitudes(torch.ones(3, dtype=torch.bool), torch.float32)


def test_measure_frequencies_match_probabilities_chi_square():
    amps = torch.tensor([0.5, 0.5j, 0.0, -0.5, 0.5 * np.exp(0.3j)], dtype=torch.complex64)
    n = 40_000
    actions = measure(amps.expand(n, 5), generator=torch.Generator().manual_seed(123))
    counts = torch.bincount(actions, minlength=5).numpy()
    assert counts[2] == 0  # a zero-amplitude action is never measured
    p = probabilities(amps).double().numpy()
    valid = p > 0
    chi2 = stats.chisquare(counts[valid], n * p[valid] / p[valid].sum())
    assert chi2.pvalue > 1e-3


def test_measure_is_reproducible_from_a_generator():
    amps = uniform_amplitudes(torch.ones(100, 4, dtype=torch.bool))
    a = measure(amps, torch.Generator().manual_seed(5))
    b = measure(amps, torch.Generator().manual_seed(5))
    c = measure(amps, torch.Generator().manual_seed(6))
    assert torch.equal(a, b) and not torch.equal(a, c)


def test_sample_categorical_never_picks_zero_probability_entries():
    probs = torch.tensor([[0.0, 0.5, 0.0, 0.5, 0.0]]).expand(5, 5)
    u = torch.tensor([0.0, 0.4999999, 0.5, 0.9999999999, 1.0 - 2**-40])
    out = sample_categorical(probs, u)
    assert set(out.tolist()) <= {1, 3}
    assert out.tolist() == [1, 1, 3, 3, 3]


def test_most_probable_action_breaks_ties_to_lowest_index():
    amps = uniform_amplitudes(torch.tensor([[False, True, True, True]]))
    assert most_probable_action(amps).tolist() == [1]


def test_measure_rejects_bad_amplitudes():
    with pytest.raises(ValueError, match="normalised"):
        measure(torch.tensor([1.0, 1.0], dtype=torch.complex64))
    with pytest.raises(TypeError, match="complex64 or complex128"):
        measure(torch.tensor([1.0, 0.0]))
    with pytest.raises(ValueError, match="non-finite"):
        measure(torch.tensor([float("nan"), 1.0], dtype=torch.complex64))
