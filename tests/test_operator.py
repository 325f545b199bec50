"""amplify against the dense-matrix oracle of eqs. (8)-(10), eq. (12), and the documented behaviours."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from oracles import dense_amplify, dense_q
from qirl_torch import amplification_factors, amplify, probabilities, uniform_amplitudes

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def random_rows(n, a, seed, dtype=torch.complex128, mask_frac=0.0):
    g = torch.Generator().manual_seed(seed)
    rows = torch.randn(n, a, dtype=dtype, generator=g)
    if mask_frac:
        mask = torch.rand(n, a, generator=g) >= mask_frac
        mask[:, 0] = True
        rows = torch.where(mask, rows, 0)
    return rows / rows.abs().square().sum(-1, keepdim=True).sqrt()


@settings(max_examples=60, deadline=None)
@given(a=st.integers(1, 8), L=st.integers(0, 10), phi1=st.floats(0, math.pi), phi2=st.floats(0, math.pi),
       seed=st.integers(0, 10_000), masked=st.booleans())
def test_amplify_matches_dense_oracle(a, L, phi1, phi2, seed, masked):
    rows = random_rows(4, a, seed, mask_frac=0.4 if masked else 0.0)
    action = torch.randint(0, a, (4,), generator=torch.Generator().manual_seed(seed + 1))
    out = amplify(rows, action, L, phi1, phi2)
    for i in range(4):
        expected = dense_amplify(rows[i].numpy(), int(action[i]), L, phi1, phi2)
        np.testing.assert_allclose(out[i].numpy(), expected, atol=1e-10)
    # masked (zero) entries stay exactly zero
    assert torch.equal(out[rows == 0], torch.zeros_like(out[rows == 0]))


def test_per_row_phases_and_iterations_broadcast():
    rows = random_rows(6, 5, 3)
    action = torch.tensor([0, 1, 2, 3, 4, 0])
    L = torch.tensor([0, 1, 2, 3, 7, 10])
    phi1 = torch.linspace(0, math.pi, 6, dtype=torch.float64)
    phi2 = torch.linspace(math.pi, 0.3, 6, dtype=torch.float64)
    out = amplify(rows, action, L, phi1, phi2)
    for i in range(6):
        expected = dense_amplify(rows[i].numpy(), int(action[i]), int(L[i]), float(phi1[i]), float(phi2[i]))
        np.testing.assert_allclose(out[i].numpy(), expected, atol=1e-10)


@pytest.mark.parametrize("L", [0, 1, 2, 5, 17])
def test_eq12_closed_form_at_pi(L):
    rows = random_rows(50, 6, 7)
    action = torch.randint(0, 6, (50,), generator=torch.Generator().manual_seed(2))
    g = probabilities(rows).gather(-1, action[:, None]).squeeze(-1)
    theta = torch.asin(g.sqrt())
    out = amplify(rows, action, L)
    g_new = probabilities(out).gather(-1, action[:, None]).squeeze(-1)
    torch.testing.assert_close(g_new, torch.sin((2 * L + 1) * theta) ** 2, atol=1e-10, rtol=0)
    # and the full vector of eq. (12): sin((2L+1)θ)/sqrt(g) Φ_g + cos((2L+1)θ)/sqrt(b) Φ_b
    chosen = torch.nn.functional.one_hot(action, 6).bool()
    scale = torch.where(chosen, (torch.sin((2 * L + 1) * theta) / g.sqrt())[:, None],
                        (torch.cos((2 * L + 1) * theta) / (1 - g).sqrt())[:, None])
    torch.testing.assert_close(out, rows * scale, atol=1e-10, rtol=0)


def test_corrected_eq11_factors_match_dense_q():
    rows = random_rows(20, 4, 11)
    for i in range(20):
        a = i % 4
        phi1, phi2 = 0.3 + 0.1 * i, 2.9 - 0.12 * i
        q = dense_q(rows[i].numpy(), a, phi1, phi2)
        phi = rows[i].numpy()
        g = abs(phi[a]) ** 2
        c_g, c_b = amplification_factors(torch.tensor(g), phi1, phi2)
        good = np.zeros(4, complex)
        good[a] = phi[a]
        np.testing.assert_allclose(q @ phi, complex(c_g) * good + complex(c_b) * (phi - good), atol=1e-12)


def test_printed_eq11_is_wrong_at_pi():
    # The paper prints (1 - e1)(1 - g - g e2) - e2: at phi = pi that is 3 for every g, not 3 - 4g.
    g = torch.tensor([0.1, 0.25, 0.6])
    c_g, _ = amplification_factors(g)
    torch.testing.assert_close(c_g.real, (3 - 4 * g).double())
    e = -1.0
    printed = (1 - e) * (1 - g - g * e) - e
    assert torch.allclose(printed, torch.full_like(g, 3.0))
    assert not torch.allclose(printed.double(), c_g.real)


def test_two_action_invariance_at_pi():
    row = uniform_amplitudes(torch.ones(2, dtype=torch.bool), torch.complex128)
    for L in range(0, 12):
        p = probabilities(amplify(row, torch.tensor(0), L))
        torch.testing.assert_close(p, torch.full((2,), 0.5, dtype=torch.float64))
    # general phases do change a two-action state
    p = probabilities(amplify(row, torch.tensor(0), 1, 2.0, 2.0))
    assert abs(float(p[0]) - 0.5) > 0.1


def test_four_actions_saturate_eight_actions_values():
    p4 = probabilities(amplify(uniform_amplitudes(torch.ones(4, dtype=torch.bool), torch.complex128), torch.tensor(1), 1))
    torch.testing.assert_close(p4[1], torch.tensor(1.0, dtype=torch.float64))
    row8 = uniform_amplitudes(torch.ones(8, dtype=torch.bool), torch.complex128)
    assert abs(float(probabilities(amplify(row8, torch.tensor(0), 1))[0]) - 0.78125) < 1e-12
    assert abs(float(probabilities(amplify(row8, torch.tensor(0), 2))[0]) - 0.9453125) < 1e-12


def test_over_rotation_lowers_a_large_probability():
    row = torch.tensor([math.sqrt(0.9), math.sqrt(0.1)], dtype=torch.complex128)
    p = probabilities(amplify(row, torch.tensor(0), 1))[0]
    theta = math.asin(math.sqrt(0.9))
    assert abs(float(p) - math.sin(3 * theta) ** 2) < 1e-12
    assert float(p) < 0.33


def test_edge_cases_g0_g1_single_action_L0():
    row = torch.tensor([0.6, 0.8j, 0.0], dtype=torch.complex128)
    # g = 0: a zero-amplitude action is not amplified; the row only changes phase
    out = amplify(row, torch.tensor(2), 3, 1.0, 2.0)
    torch.testing.assert_close(probabilities(out), probabilities(row))
    assert out[2] == 0
    # g = 1
    one = torch.tensor([0.0, 1.0, 0.0], dtype=torch.complex128)
    torch.testing.assert_close(probabilities(amplify(one, torch.tensor(1), 5, 0.7, 2.0)), probabilities(one))
    # single valid action
    single = torch.tensor([1.0 + 0j], dtype=torch.complex128)
    assert torch.allclose(probabilities(amplify(single, torch.tensor(0), 4)), torch.ones(1, dtype=torch.float64))
    # L = 0 is the identity
    rows = random_rows(5, 4, 1)
    torch.testing.assert_close(amplify(rows, torch.zeros(5, dtype=torch.long), 0, 1.3, 0.4), rows)


def test_very_large_L_agrees_with_eq12():
    rows = random_rows(8, 3, 5)
    action = torch.zeros(8, dtype=torch.long)
    L = 10**9
    g = probabilities(rows)[:, 0]
    theta = torch.asin(g.sqrt())
    out = amplify(rows, action, L)
    expected = torch.sin((2 * L + 1) * theta) ** 2
    # the phase (2L+1)θ carries an absolute error of about L * 1e-16
    torch.testing.assert_close(probabilities(out)[:, 0], expected, atol=1e-5, rtol=0)
    assert torch.isfinite(out).all()


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("dtype", [torch.complex64, torch.complex128])
def test_dtypes_and_devices(dtype, device):
    rows = random_rows(16, 5, 9, dtype=dtype).to(device)
    action = torch.arange(16, device=device) % 5
    out = amplify(rows, action, 2, 2.5, 1.0)
    assert out.dtype == dtype and out.device.type == device
    expected = torch.stack([torch.from_numpy(dense_amplify(rows[i].cpu().numpy(), int(action[i]), 2, 2.5, 1.0))
                            for i in range(16)])
    atol = 1e-5 if dtype == torch.complex64 else 1e-10
    torch.testing.assert_close(out.cpu().to(torch.complex128), expected, atol=atol, rtol=0)


def test_leading_batch_dims():
    rows = random_rows(24, 4, 2).reshape(2, 3, 4, 4)
    action = (torch.arange(24) % 4).reshape(2, 3, 4)
    out = amplify(rows, action, 1, 1.0, 2.0)
    flat = amplify(rows.reshape(24, 4), action.reshape(24), 1, 1.0, 2.0)
    torch.testing.assert_close(out.reshape(24, 4), flat)


def test_norm_does_not_drift_complex64():
    """Successive amplifications renormalise: the norm error does not accumulate.
    (10^4 updates here; benchmarks/norm_drift.py runs the full 10^6.)"""
    row = random_rows(1, 5, 4, dtype=torch.complex64)[0]
    for i in range(10_000):
        row = amplify(row, torch.tensor(i % 5), 1 + i % 4, 0.5 + (i % 7) * 0.35, math.pi - (i % 5) * 0.4)
    assert abs(float(row.abs().square().sum()) - 1) < 1e-5
