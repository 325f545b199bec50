"""Range sensing (Sec. V): grid range tables vs a brute-force ray march, segment rays, sensor models."""

import math

import pytest
import torch

from qirl_envs.sensors import (
    INFRARED,
    ULTRASONIC,
    RangeSensorModel,
    fuse_pair,
    point_segment_distance,
    range_tables,
    ray_march_reference,
    ray_segment_distance,
    read_ranges,
    sensor_angles,
)


def random_grid(seed, h=30, w=40, density=0.12):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(h, w, generator=g) < density


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_range_tables_match_brute_force_ray_march(seed):
    grid = random_grid(seed)
    max_range = 17.0 + seed  # not a multiple of the map size
    tables = range_tables(grid, num_sensors=16, max_range=max_range, step=0.5)
    g = torch.Generator().manual_seed(100 + seed)
    ys = torch.randint(0, grid.shape[0], (25,), generator=g).tolist()
    xs = torch.randint(0, grid.shape[1], (25,), generator=g).tolist()
    angles = sensor_angles(16).tolist()
    for x, y in zip(xs, ys):
        for i, a in enumerate(angles):
            assert tables[0, i, y, x].item() == pytest.approx(ray_march_reference(grid, x, y, a, max_range, 0.5), abs=1e-6)


def test_range_tables_hand_case():
    grid = torch.zeros(10, 10, dtype=torch.bool)
    grid[5, 8] = True  # obstacle 6 cells east of (2, 5)
    t = range_tables(grid, num_sensors=4, max_range=20.0, step=0.5)
    # east: first sample in cell x=8 is t = 5.5 (2.5 + t = 8.0); west: first sample left of x = 0 is t = 3.0
    assert t[0, 0, 5, 2].item() == 5.5
    assert t[0, 2, 5, 2].item() == 3.0
    assert t[0, 1, 5, 2].item() == 4.5  # north wall (outside at y = 10)
    assert t[0, 0, 5, 8].item() == 0.0  # inside an obstacle reads 0


def test_read_ranges_gathers_per_map():
    grids = torch.stack([random_grid(3), random_grid(4)])
    tables = range_tables(grids, 16, 10.0)
    g = torch.Generator().manual_seed(0)
    B = 50
    map_id = torch.randint(0, 2, (B,), generator=g)
    xy = torch.stack([torch.randint(0, 40, (B,), generator=g), torch.randint(0, 30, (B,), generator=g)], -1)
    got = read_ranges(tables, map_id, xy)
    for b in range(B):
        assert torch.equal(got[b], tables[map_id[b], :, xy[b, 1], xy[b, 0]])


def test_range_tables_errors():
    with pytest.raises(ValueError, match="bool"):
        range_tables(torch.zeros(5, 5), 16, 5.0)
    with pytest.raises(ValueError, match="max_range"):
        range_tables(torch.zeros(5, 5, dtype=torch.bool), 16, 0.0)


def brute_segment_ray(o, d, segs, max_range, h=2e-3):
    """March along the ray; the first sample within h of a segment."""
    ts = torch.arange(0, max_range, h, dtype=torch.float64)
    pts = o[None] + ts[:, None] * d[None]
    near = point_segment_distance(pts, segs) < h
    return ts[near.nonzero()[0, 0]].item() if near.any() else max_range


def test_ray_segment_distance_against_march():
    g = torch.Generator().manual_seed(0)
    segs = torch.rand(6, 2, 2, generator=g, dtype=torch.float64) * 4
    o = torch.rand(8, 1, 2, generator=g, dtype=torch.float64) * 4
    a = torch.rand(8, 1, generator=g, dtype=torch.float64) * 2 * math.pi
    d = torch.stack([torch.cos(a), torch.sin(a)], -1)
    got = ray_segment_distance(o, d, segs, max_range=6.0)
    for b in range(8):
        assert got[b, 0].item() == pytest.approx(brute_segment_ray(o[b, 0], d[b, 0], segs, 6.0), abs=5e-3)


def test_point_segment_distance_against_dense_sampling():
    g = torch.Generator().manual_seed(1)
    segs = torch.rand(5, 2, 2, generator=g, dtype=torch.float64)
    pts = torch.rand(20, 2, generator=g, dtype=torch.float64) * 2 - 0.5
    u = torch.linspace(0, 1, 20001, dtype=torch.float64)
    dense = (segs[:, None, 0] + u[None, :, None] * (segs[:, None, 1] - segs[:, None, 0])).reshape(-1, 2)
    ref = torch.cdist(pts, dense).amin(1)
    assert torch.allclose(point_segment_distance(pts, segs), ref, atol=1e-4)


@pytest.mark.parametrize("model,d", [(ULTRASONIC, 3.0), (ULTRASONIC, 0.5), (INFRARED, 0.4)])
def test_sensor_statistics(model, d):
    n = 200_000
    g = torch.Generator().manual_seed(7)
    r = model(torch.full((n,), d, dtype=torch.float64), g)
    missed = r == model.max_range
    p = model.dropout
    assert abs(missed.double().mean().item() - p) < 5 * math.sqrt(p * (1 - p) / n)
    ok = r[~missed]
    sigma = model.sigma_abs + model.sigma_rel * d
    assert abs(ok.mean().item() - d) < 5 * sigma / math.sqrt(ok.numel())
    assert ok.std().item() == pytest.approx(sigma, rel=0.02)


def test_sensor_range_limits():
    g = torch.Generator().manual_seed(0)
    far = ULTRASONIC(torch.full((1000,), 9.0), g)
    assert torch.all(far == ULTRASONIC.max_range)
    near = ULTRASONIC(torch.full((1000,), 0.05), g)
    assert torch.all(near >= ULTRASONIC.min_range) and torch.all(near <= ULTRASONIC.max_range)
    ir_far = INFRARED(torch.full((1000,), 2.0), g)
    assert torch.all(ir_far == INFRARED.max_range)


def test_noise_free_model_and_determinism():
    exact = RangeSensorModel(0.2, 7.0, 0.0, 0.0, 0.0)
    d = torch.tensor([0.1, 0.2, 3.0, 7.0, 8.0])
    assert torch.equal(exact(d), torch.tensor([0.2, 0.2, 3.0, 7.0, 7.0]))
    a = ULTRASONIC(torch.full((100,), 2.0), torch.Generator().manual_seed(3))
    b = ULTRASONIC(torch.full((100,), 2.0), torch.Generator().manual_seed(3))
    assert torch.equal(a, b)


def test_fuse_pair_rule():
    us = torch.tensor([0.2, 3.0, 7.0, 0.5])
    ir = torch.tensor([0.1, 0.8, 0.8, 0.8])  # IR sees the first only
    assert torch.equal(fuse_pair(us, ir), torch.tensor([0.1, 3.0, 7.0, 0.5]))


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(min_range=1.0, max_range=0.5, sigma_abs=0, sigma_rel=0, dropout=0), "min_range"),
        (dict(min_range=0.1, max_range=1.0, sigma_abs=-1, sigma_rel=0, dropout=0), "noise"),
        (dict(min_range=0.1, max_range=1.0, sigma_abs=0, sigma_rel=0, dropout=1.5), "dropout"),
    ],
)
def test_sensor_model_errors(kw, match):
    with pytest.raises(ValueError, match=match):
        RangeSensorModel(**kw)


def test_scaled_noise():
    """RangeSensorModel.scaled(f): the three noise figures x f (dropout capped at 1), ranges kept;
    x0 is noiseless; a bad factor is refused by name."""
    x4 = ULTRASONIC.scaled(4)
    assert (x4.sigma_abs, x4.sigma_rel, x4.dropout) == pytest.approx((0.04, 0.04, 0.2))
    assert (x4.min_range, x4.max_range) == (ULTRASONIC.min_range, ULTRASONIC.max_range)
    assert ULTRASONIC.scaled(30).dropout == 1.0 and ULTRASONIC.scaled(1) == ULTRASONIC
    d = torch.tensor([0.1, 0.5, 3.0, 8.0])
    assert torch.equal(INFRARED.scaled(0)(d), d.clamp(INFRARED.min_range, INFRARED.max_range))
    for bad in (-1.0, float("nan"), float("inf"), True, "2"):
        with pytest.raises(ValueError, match=f"noise factor must be a finite number >= 0, got {bad!r}"):
            ULTRASONIC.scaled(bad)
