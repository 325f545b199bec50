"""Bad input: a clear error naming the bad value, or finite normalised output; never a silent NaN."""

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from qirl_torch import Hyperparameters, amplify, measure, probabilities, uniform_amplitudes

finite_or_not = st.one_of(st.floats(-3, 3), st.sampled_from([float("nan"), float("inf"), -float("inf")]))


@settings(max_examples=150, deadline=None)
@given(values=st.lists(st.tuples(finite_or_not, finite_or_not), min_size=1, max_size=6),
       action=st.integers(-2, 7), L=st.one_of(st.integers(-3, 20), st.floats(0, 3)),
       phi1=st.one_of(st.floats(-1, 4), st.just(float("nan"))), phi2=st.floats(-1, 4),
       normalise=st.booleans(), dtype=st.sampled_from([torch.complex64, torch.complex128, torch.float32]))
def test_amplify_errors_or_finite_normalised(values, action, L, phi1, phi2, normalise, dtype):
    row = torch.tensor([complex(a, b) for a, b in values], dtype=torch.complex128)
    if normalise and torch.isfinite(torch.view_as_real(row)).all() and row.abs().sum() > 0:
        row = row / row.abs().square().sum().sqrt()
    row = row.to(dtype) if dtype.is_complex else row.real.to(dtype)
    try:
        out = amplify(row, torch.tensor(action), L, phi1, phi2)
    except (TypeError, ValueError) as err:
        msg = str(err)
        assert any(name in msg for name in ("amplitudes", "action", "iterations", "phi1", "phi2")), msg
        return
    assert torch.isfinite(torch.view_as_real(out)).all()
    assert abs(float(probabilities(out).sum()) - 1) < 1e-5
    # valid inputs were indeed valid
    assert 0 <= action < row.shape[-1] and isinstance(L, int) and L >= 0
    assert -1e-12 <= phi1 <= math.pi + 1e-12 and -1e-12 <= phi2 <= math.pi + 1e-12


@settings(max_examples=60, deadline=None)
@given(values=st.lists(finite_or_not, min_size=1, max_size=5))
def test_measure_errors_or_valid_action(values):
    row = torch.tensor(values, dtype=torch.complex64)
    try:
        a = measure(row, torch.Generator().manual_seed(0))
    except (TypeError, ValueError) as err:
        assert "amplitudes" in str(err)
        return
    assert 0 <= int(a) < len(values) and float(probabilities(row)[a]) > 0


def test_specific_messages_name_the_value():
    row = uniform_amplitudes(torch.ones(3, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"action must lie in \[0, 3\), got 3"):
        amplify(row, torch.tensor(3), 1)
    with pytest.raises(TypeError, match="action must be an integer tensor"):
        amplify(row, torch.tensor(1.0), 1)
    with pytest.raises(ValueError, match="iterations must be >= 0, got -1"):
        amplify(row, torch.tensor(1), -1)
    with pytest.raises(TypeError, match="iterations must be an int"):
        amplify(row, torch.tensor(1), 1.5)
    with pytest.raises(ValueError, match=r"phi2 must lie in \[.*\], got 3.5"):
        amplify(row, torch.tensor(1), 1, math.pi, 3.5)
    with pytest.raises(ValueError, match=r"row \(\) has sum \|alpha\|\^2 = 3.99999"):
        amplify(2 * row, torch.tensor(0), 1)
    with pytest.raises(ValueError, match=r"action must have shape \(2,\), got \(3,\)"):
        amplify(row.expand(2, 3), torch.tensor([0, 1, 2]), 1)
    with pytest.raises(ValueError, match="does not broadcast"):
        amplify(row.expand(2, 3), torch.tensor([0, 1]), torch.tensor([1, 2, 3]))
    with pytest.raises(TypeError, match="complex64 or complex128"):
        amplify(row.real, torch.tensor(0), 1)


def test_normalisation_tolerance_is_stated_and_enforced():
    row = uniform_amplitudes(torch.ones(4, dtype=torch.bool), torch.complex128)
    amplify(row * (1 + 1e-12), torch.tensor(0), 1)  # inside the complex128 tolerance (1e-10)
    with pytest.raises(ValueError, match="within 1e-10"):
        amplify(row * (1 + 1e-6), torch.tensor(0), 1)
    amplify(row.to(torch.complex64) * (1 + 1e-5), torch.tensor(0), 1)  # complex64 tolerance 1e-4
    with pytest.raises(ValueError, match="within 0.0001"):
        amplify(row.to(torch.complex64) * 1.001, torch.tensor(0), 1)


@settings(max_examples=60, deadline=None)
@given(eta=st.one_of(st.floats(-1, 2), st.just(float("nan"))), gamma=st.floats(-1, 2), phi=st.floats(-1, 4), eps=st.floats(-1, 2),
       temp=st.floats(-1, 5))
def test_hyperparameters_validate(eta, gamma, phi, eps, temp):
    ok = (0 < eta <= 1) and (0 <= gamma <= 1) and (-1e-12 <= phi <= math.pi + 1e-12) and (0 <= eps <= 1) and temp > 0
    try:
        Hyperparameters.create(2, eta=eta, gamma=gamma, phi1=phi, epsilon=eps, temperature=temp)
    except ValueError as err:
        assert not ok
        assert any(n in str(err) for n in ("eta", "gamma", "phi1", "epsilon", "temperature")), str(err)
        return
    assert ok
