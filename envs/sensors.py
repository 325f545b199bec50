"""Range sensing: grid range tables (Sec. V-A, 16 range sensors, Fig. 5), rays against wall
segments, and the ultrasonic/infrared sensor models with their fusion (Sec. V-B, MT-R, Fig. 8).

Grid sensors. A sensor at angle ``a`` reads the distance ``t`` to the first sample point
``(x + 1/2 + t cos a, y + 1/2 + t sin a)``, ``t = 0, d, 2d, ...`` (``d = step`` cells, 0.5 by
default) that falls in an obstacle cell or outside the map, or ``max_range`` if there is none up to
``max_range``. Since robots sit at cell centres, the cells a ray visits are the same integer offsets
from every start cell, so :func:`range_tables` computes the reading of every (direction, cell) once
per map by shifting the map (``[M, N, H, W]``), and a step reads ranges with one gather
(:func:`read_ranges`). The brute-force oracle is :func:`ray_march_reference` (a plain loop).

Segment sensors. :func:`ray_segment_distance` intersects ``[B, R]`` rays with ``[S]`` wall segments
in closed form. :func:`ultrasonic_model`, :func:`infrared_model` turn true distances into readings
(noise, blind zone, out-of-range, missed echoes) and :func:`fuse_pair` combines a pair.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch


# ----------------------------------------------------------------------------- grid range sensors
def sensor_angles(num_sensors: int = 16, dtype=torch.float64) -> torch.Tensor:
    """Angles ``2 pi i / N`` (radians, counter-clockwise from +x, y up) of ``N`` sensors, ``[N]``."""
    if int(num_sensors) < 1:
        raise ValueError(f"num_sensors must be >= 1, got {num_sensors}")
    return torch.arange(int(num_sensors), dtype=dtype) * (2 * math.pi / int(num_sensors))


def _unit(angle: float) -> tuple[float, float]:
    c, s = math.cos(angle), math.sin(angle)
    # Snap round-off (cos(pi/2) = 6e-17) so axis rays stay exactly on a row/column.
    return (0.0 if abs(c) < 1e-12 else c), (0.0 if abs(s) < 1e-12 else s)


def ray_offsets(angle: float, max_range: float, step: float = 0.5) -> tuple[list[int], list[int], list[float]]:
    """Integer cell offsets ``(dx, dy)`` visited by a ray and the first ``t`` at which each is hit.

    Lists of equal length, ``t`` increasing from 0 (the robot's own cell); consecutive duplicate
    cells are merged (a straight ray never revisits a cell).
    """
    c, s = _unit(angle)
    n = int(math.floor(max_range / step + 1e-9))
    dxs, dys, ts = [], [], []
    for k in range(n + 1):
        t = k * step
        dx, dy = math.floor(0.5 + t * c), math.floor(0.5 + t * s)
        if not dxs or (dx, dy) != (dxs[-1], dys[-1]):
            dxs.append(dx)
            dys.append(dy)
            ts.append(t)
    return dxs, dys, ts


def range_tables(
    grids: torch.Tensor, num_sensors: int = 16, max_range: float = 60.0, step: float = 0.5
) -> torch.Tensor:
    """Readings of every sensor direction from every cell, float32 ``[M, N, H, W]``.

    ``grids`` bool ``[M, H, W]`` (or ``[H, W]``, then ``M = 1``); outside the map is wall. Cost
    ``O(N * max_range / step * H * W)`` tensor work, once per map (about a second for 400 x 600).
    """
    if grids.ndim == 2:
        grids = grids[None]
    if grids.ndim != 3 or grids.dtype != torch.bool:
        raise ValueError(f"grids must be bool [M, H, W], got {grids.dtype} {tuple(grids.shape)}")
    if not (max_range > 0 and step > 0):
        raise ValueError(f"max_range and step must be > 0, got {max_range}, {step}")
    M, H, W = grids.shape
    p = int(math.ceil(max_range)) + 2
    padded = torch.nn.functional.pad(grids, (p, p, p, p), value=True)
    Wp = W + 2 * p
    # 0 on a wall, inf on a free cell, flattened: a cell offset (dx, dy) is the flat offset dy Wp + dx,
    # so every shifted map is a contiguous slice (the padding keeps the map's cells from wrapping),
    # and min over the ray's cells of (wall0 + t) is the first hit
    wall0 = torch.zeros(padded.shape, dtype=torch.float32, device=grids.device).masked_fill_(~padded, math.inf)
    wall0 = wall0.reshape(M, -1)
    lo, hi = p * Wp, (p + H) * Wp  # the map's rows, every column of the padded grid
    out = torch.empty(M, num_sensors, H, W, dtype=torch.float32, device=grids.device)
    dist, buf = (torch.empty(M, hi - lo, dtype=torch.float32, device=grids.device) for _ in range(2))
    for i, a in enumerate(sensor_angles(num_sensors).tolist()):  # table build, not the step
        dist.fill_(float(max_range))
        for dx, dy, t in zip(*ray_offsets(a, max_range, step)):
            off = dy * Wp + dx
            torch.minimum(dist, torch.add(wall0[:, lo + off : hi + off], t, out=buf), out=dist)
        out[:, i] = dist.view(M, H, Wp)[:, :, p : p + W]
    return out


def read_ranges(tables: torch.Tensor, map_id: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
    """Gather readings for robots at integer cells: ``tables [M, N, H, W]``, ``map_id`` int64
    ``[B]``, ``xy`` int64 ``[B, 2]`` (x, y inside the map) -> float32 ``[B, N]``. No checks."""
    M, N, H, W = tables.shape
    base = (map_id * N)[:, None] + torch.arange(N, device=xy.device)[None, :]  # [B, N]
    flat = (base * H + xy[:, 1:2]) * W + xy[:, 0:1]
    return tables.reshape(-1)[flat]


def ray_march_reference(grid: torch.Tensor, x: int, y: int, angle: float, max_range: float, step: float = 0.5) -> float:
    """Brute-force oracle for one ray on a bool ``[H, W]`` map: march ``t = 0, step, ...`` (loop)."""
    H, W = grid.shape
    c, s = _unit(angle)
    t = 0.0
    k = 0
    while t <= max_range + 1e-9:
        cx, cy = math.floor(x + 0.5 + t * c), math.floor(y + 0.5 + t * s)
        if cx < 0 or cy < 0 or cx >= W or cy >= H or bool(grid[cy, cx]):
            return t
        k += 1
        t = k * step
    return float(max_range)


# ----------------------------------------------------------------------------- segment rays
def ray_segment_distance(
    origin: torch.Tensor, direction: torch.Tensor, segments: torch.Tensor, max_range: float = math.inf
) -> torch.Tensor:
    """Distance along each ray to the nearest wall segment (closed-form intersection).

    ``origin`` ``[B, R, 2]``, ``direction`` unit vectors ``[B, R, 2]``, ``segments`` ``[S, 2, 2]``
    (two end points each) -> ``[B, R]``, ``max_range`` where no segment is hit (or inf).
    """
    px, py = origin[..., 0:1], origin[..., 1:2]  # [B, R, 1]; components kept apart (faster)
    dx, dy = direction[..., 0:1], direction[..., 1:2]
    ax, ay = segments[:, 0, 0], segments[:, 0, 1]  # [S]
    ex, ey = segments[:, 1, 0] - ax, segments[:, 1, 1] - ay
    denom = dx * ey - dy * ex  # cross(d, e)   [B, R, S]
    apx, apy = ax - px, ay - py
    t = (apx * ey - apy * ex) / denom
    u = (apx * dy - apy * dx) / denom
    hit = (denom.abs() > 1e-12) & (t >= 0) & (u >= 0) & (u <= 1)
    t = torch.where(hit, t, math.inf).amin(-1)
    return t.clamp_max(max_range)


def point_segment_distance(points: torch.Tensor, segments: torch.Tensor) -> torch.Tensor:
    """Euclidean distance from points ``[..., 2]`` to the nearest segment of ``[S, 2, 2]`` -> ``[...]``."""
    ax, ay = segments[:, 0, 0], segments[:, 0, 1]
    ex, ey = segments[:, 1, 0] - ax, segments[:, 1, 1] - ay
    inv = 1.0 / (ex * ex + ey * ey).clamp_min(1e-12)
    apx, apy = points[..., 0:1] - ax, points[..., 1:2] - ay  # [..., S]
    u = ((apx * ex + apy * ey) * inv).clamp(0, 1)
    qx, qy = apx - u * ex, apy - u * ey
    return (qx * qx + qy * qy).amin(-1).sqrt()


# ----------------------------------------------------------------------------- sensor models
@dataclass(frozen=True)
class RangeSensorModel:
    """A range sensor: readings ``clip(d + N(0, (sigma_abs + sigma_rel d)^2), min_range, max_range)``.

    * ``d < min_range`` (blind zone): the reading saturates at ``min_range`` (plus noise, clipped).
    * ``d > max_range`` (no echo / beyond detection): the reading is ``max_range``.
    * With probability ``dropout`` a reading is missed (specular reflection, absorbed beam) and
      reads ``max_range`` whatever ``d``.
    Defaults (:data:`ULTRASONIC`, :data:`INFRARED`) follow MT-R's ranges (Sec. V-B, items 10-11);
    the noise figures are typical datasheet values (sonar ~1 % of range, IR ~2 %), the paper gives none.
    """

    min_range: float
    max_range: float
    sigma_abs: float
    sigma_rel: float
    dropout: float

    def __post_init__(self):
        if not (0 <= self.min_range < self.max_range):
            raise ValueError(f"need 0 <= min_range < max_range, got {self.min_range}, {self.max_range}")
        if self.sigma_abs < 0 or self.sigma_rel < 0:
            raise ValueError(f"noise levels must be >= 0, got sigma_abs={self.sigma_abs}, sigma_rel={self.sigma_rel}")
        if not (0 <= self.dropout <= 1):
            raise ValueError(f"dropout must lie in [0, 1], got {self.dropout}")

    def sigma(self, d: torch.Tensor) -> torch.Tensor:
        return self.sigma_abs + self.sigma_rel * d

    def scaled(self, factor: float) -> "RangeSensorModel":
        """The same sensor with its noise x ``factor``: ``sigma_abs``, ``sigma_rel`` and ``dropout``
        (capped at 1) multiplied; 0 is a noiseless sensor (the noise rows x0 / x1 / x4 of the studies)."""
        if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not (math.isfinite(factor) and factor >= 0):
            raise ValueError(f"noise factor must be a finite number >= 0, got {factor!r}")
        return dataclasses.replace(self, sigma_abs=self.sigma_abs * factor, sigma_rel=self.sigma_rel * factor,
                                   dropout=min(1.0, self.dropout * factor))

    def __call__(self, d: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Noisy readings for true distances ``d`` (any shape, float) -> same shape."""
        noise = torch.randn(d.shape, generator=generator, device=d.device, dtype=d.dtype)
        u = torch.rand(d.shape, generator=generator, device=d.device, dtype=d.dtype)
        dc = d.clamp_min(self.min_range)
        r = (dc + self.sigma(dc) * noise).clamp(self.min_range, self.max_range)
        missed = (d > self.max_range) | (u < self.dropout)
        return torch.where(missed, torch.full_like(r, self.max_range), r)


ULTRASONIC = RangeSensorModel(min_range=0.2, max_range=7.0, sigma_abs=0.01, sigma_rel=0.01, dropout=0.05)
INFRARED = RangeSensorModel(min_range=0.08, max_range=0.8, sigma_abs=0.005, sigma_rel=0.02, dropout=0.02)


def fuse_pair(ultrasonic: torch.Tensor, infrared: torch.Tensor, us: RangeSensorModel = ULTRASONIC, ir: RangeSensorModel = INFRARED) -> torch.Tensor:
    """Fuse an ultrasonic and an infrared reading (same shape) into one range.

    Rule: the infrared reading when it sees something (``< ir.max_range``; it is the more precise
    sensor near the robot and covers the sonar's 0.2 m blind zone), otherwise the ultrasonic one.
    A missed infrared echo therefore falls back to the sonar, and a missed sonar echo beyond the
    infrared range reads ``us.max_range`` (nothing seen).
    """
    return torch.where(infrared < ir.max_range, infrared, ultrasonic)
