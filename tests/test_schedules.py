"""Amplification schedules L = F(r, V) (Sec. III-B) and the Grover cap of Dong et al. 2008."""

import math

import pytest
import torch

from qirl_torch import amplify, probabilities, uniform_amplitudes
from qirl_torch.schedules import GroverCap, MaxClamp, PaperSchedule, TruncatedSchedule, UNBOUNDED, optimal_grover_iterations


def call(schedule, r, v, g=0.5, k=0.01, dtype=torch.float32):
    r, v = torch.tensor(r, dtype=dtype), torch.tensor(v, dtype=dtype)
    return schedule(r, v, torch.full_like(r, g), torch.full_like(r, k)).tolist()


def test_paper_ceil_and_negative_gives_zero():
    assert call(PaperSchedule(), [-1, 0, 0.5, 100, 150, -300], [0, 0, 0, 0, 60, 0]) == [0, 0, 1, 1, 3, 0]


def test_rounding_trap():
    # 0.07 * 100 is 7.000000000000001 in float64: a naive ceil gives 8 iterations instead of 7.
    assert math.ceil(0.07 * 100) == 8
    k = torch.tensor([0.07], dtype=torch.float64)
    assert PaperSchedule()(torch.tensor([100.0]), torch.zeros(1), torch.ones(1) * 0.5, k).tolist() == [7]
    # a value genuinely above an integer (beyond the 1e-6 allowance) still rounds up
    assert PaperSchedule()(torch.tensor([100.001]), torch.zeros(1), torch.ones(1), torch.tensor([0.01])).tolist() == [2]


def test_truncated_variant():
    assert call(TruncatedSchedule(), [-1, 99, 100, 250, -50], [0, 0, 0, 0, 0]) == [0, 0, 1, 2, 0]


def test_optimal_grover_count_robust_at_four_actions():
    g = torch.tensor([0.25])
    raw = math.pi / (4 * math.asin(math.sqrt(0.25))) - 0.5
    assert raw < 1 and int(raw) == 0  # the float trap
    assert optimal_grover_iterations(g).tolist() == [1]
    # 1/8: floor(pi/(4 asin(sqrt(1/8))) - 1/2) = 1 ; g = 1 -> 0 ; g = 0 -> unbounded
    assert optimal_grover_iterations(torch.tensor([1 / 8, 1.0, 0.0, 1 / 100])).tolist() == [1, 0, UNBOUNDED, 7]


@pytest.mark.parametrize("num_actions", [2, 3, 4, 5, 8, 16, 64, 1000])
def test_grover_cap_is_the_last_count_before_the_peak(num_actions):
    """int(pi/(4θ) - 1/2) is the largest L with (2L+1)θ <= pi/2: no over-rotation up to it."""
    g = 1 / num_actions
    theta = math.asin(math.sqrt(g))
    cap = optimal_grover_iterations(torch.tensor([g])).item()
    assert (2 * cap + 1) * theta <= math.pi / 2 + 1e-9
    assert (2 * cap + 3) * theta > math.pi / 2 + 1e-9
    row = uniform_amplitudes(torch.ones(num_actions, dtype=torch.bool), torch.complex128)
    probs = [float(probabilities(amplify(row, torch.tensor(0), L))[0]) for L in range(cap + 1)]
    assert all(b >= a - 1e-12 for a, b in zip(probs, probs[1:]))


def test_grover_cap_never_amplifies_three_uniform_actions():
    # Documented consequence: for g = 1/3, pi/(4θ) - 1/2 = 0.776, so the cap is 0.
    assert optimal_grover_iterations(torch.tensor([1 / 3])).tolist() == [0]


def test_cap_and_clamp_compose():
    sched = MaxClamp(GroverCap(PaperSchedule()), 2)
    assert call(sched, [500, 500, 500], [0, 0, 0], g=1 / 64) == [2, 2, 2]
    assert call(GroverCap(PaperSchedule()), [500], [0], g=0.25) == [1]
    with pytest.raises(ValueError, match="max_iterations"):
        MaxClamp(PaperSchedule(), -1)
