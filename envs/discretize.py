"""Range readings (+ optional goal bearing) -> one tabular state index, for tabular QiRL (Sec. V).

The paper does not say how 16 continuous ranges become a state of its table. Our choice:

1. **Sectors.** The ``N`` sensors are grouped into ``S`` sectors of equal width centred on the
   angles ``2 pi j / S`` (sector 0 straight along +x / ahead); sector ``j`` reads the *minimum*
   range of the sensors within half a sector width of its centre (inclusive, so with 16 sensors and
   8 sectors sector ``j`` takes sensors ``2j-1, 2j, 2j+1``; neighbours share the sensor on their
   boundary). ``sectors=None`` keeps one sector per sensor (the corridor's six pairs).
2. **Range bins.** Each sector reading ``r`` gets bin ``k = #{edges <= r}`` in ``0..K-1`` with
   ``K = len(edges) + 1`` (``torch.bucketize(..., right=True)``).
3. **Bearing bins** (optional, ``bearing_sectors = G > 0``): the goal bearing ``b`` (from the
   observation's ``cos b, sin b`` columns) gets bin ``floor((b + pi / G) / (2 pi / G)) mod G``;
   bin 0 is centred on "goal straight ahead".
4. **Distance bins** (optional, ``distance_edges``, ``D = len(distance_edges) + 1`` bins): the goal
   distance ``d`` (the observation's column after ``sin b``) gets bin ``#{edges <= d}``, as the
   ranges do. Without it the states of the open field (every sector free) cover most of a map, and
   progress towards the goal changes no state (docs/results-navigation.md).
5. **Last move** (optional, ``move_column``, ``num_moves = A``): the observation column holding the
   robot's previous move (``GridParams(last_move=True)``: 0..A-1, -1 after a reset) gets bin
   ``m = move + 1`` in ``0..A`` (rounded; NaN and values outside [-1, A-1] are clamped into
   0..A). ``M = A + 1`` bins; without it ``M = 1``.
6. **Nearest flag** (optional, ``nearest_column``): the observation column holding
   ``GridParams(nearest_flag=True)``'s flag (1 where the robot is nearer the goal than at every
   earlier step of its episode, from its odometry; 0 else) gets bin ``n = 1`` for a value >= 0.5,
   else 0 (NaN: 0). ``F = 2`` bins; without it ``F = 1``.
7. **Index** (mixed radix, sector 0 least significant):
   ``s = sum_j k_j K^j + K^S (g + max(G, 1) (d + D (m + M n)))``; ``num_states = K^S * max(G, 1) * D * M * F``.

Defaults: 8 sectors x 3 bins = 6561 states (x 8 bearings = 52 488 for navigation), no distance bins; see
``docs/envs.md`` for the edges we use per env and why.
"""

from __future__ import annotations

import math

import torch
from torchrl.data import Categorical
from torchrl.envs.transforms import Transform


def _bin_edges(values, what: str) -> torch.Tensor:
    """Bin edges as float32 ``[n]``; ValueError (``what`` + the rule + the values) unless non-empty,
    finite and strictly increasing."""
    edges = torch.as_tensor(values, dtype=torch.float32).reshape(-1)
    if edges.numel() < 1 or not bool(torch.isfinite(edges).all()) or bool((edges.diff() <= 0).any()):
        raise ValueError(f"{what} a non-empty, finite, strictly increasing sequence, got {edges.tolist()}")
    return edges


def _column(observation: torch.Tensor, column: int, what: str) -> torch.Tensor:
    """``observation[..., column]``; ValueError naming ``what`` where the column is missing."""
    if observation.shape[-1] <= column:
        raise ValueError(f"{what} column {column} is outside an observation of shape {tuple(observation.shape)}")
    return observation[..., column]


class RangeDiscretizer:
    """Sector/bin discretiser (see the module docstring).

    Args:
        num_ranges: ``N``, the number of range columns at the start of the observation.
        sectors: ``S >= 1`` (each must contain a sensor), or None for one sector per sensor.
        edges: increasing bin edges (same unit as the ranges).
        bearing_sectors: ``G``; 0 ignores the goal.
        bearing_columns: observation columns of ``cos b`` and ``sin b`` (default ``N, N + 1``).
        sensor_angles: angles (radians) of the sensors, default ``2 pi i / N``.
        distance_edges: increasing bin edges of the goal distance (the env's unit), or None (no
            distance bins, ``D = 1``).
        distance_column: observation column of the goal distance (default the column after
            ``sin b``: ``bearing_columns[1] + 1``).
        move_column: observation column of the previous move (``GridWorld.move_column``), or None
            (no move bins).
        num_moves: ``A``, the number of moves (default 8, the grid's).
        nearest_column: observation column of the nearest flag (``GridWorld.nearest_column``), or
            None (no flag bins).
    """

    def __init__(
        self,
        num_ranges: int = 16,
        sectors: int | None = 8,
        edges=(10.0, 30.0),
        bearing_sectors: int = 0,
        bearing_columns: tuple[int, int] | None = None,
        sensor_angles=None,
        distance_edges=None,
        distance_column: int | None = None,
        move_column: int | None = None,
        num_moves: int = 8,
        nearest_column: int | None = None,
    ):
        if not isinstance(num_ranges, int) or num_ranges < 1:
            raise ValueError(f"num_ranges must be a positive int, got {num_ranges!r}")
        edges = _bin_edges(edges, "edges must be")
        if distance_edges is not None:
            distance_edges = _bin_edges(distance_edges, "distance_edges must be None or")
        if not isinstance(bearing_sectors, int) or bearing_sectors < 0:
            raise ValueError(f"bearing_sectors must be an int >= 0, got {bearing_sectors!r}")
        if sensor_angles is None:
            angles = torch.arange(num_ranges, dtype=torch.float64) * (2 * math.pi / num_ranges)
        else:
            angles = torch.as_tensor(sensor_angles, dtype=torch.float64).reshape(-1)
            if angles.numel() != num_ranges:
                raise ValueError(f"sensor_angles must have {num_ranges} entries, got {angles.numel()}")
        if sectors is None:
            members = torch.eye(num_ranges, dtype=torch.bool)
        else:
            if not isinstance(sectors, int) or sectors < 1:
                raise ValueError(f"sectors must be a positive int or None, got {sectors!r}")
            centres = torch.arange(sectors, dtype=torch.float64) * (2 * math.pi / sectors)
            diff = torch.remainder(angles[None, :] - centres[:, None] + math.pi, 2 * math.pi) - math.pi
            members = diff.abs() <= math.pi / sectors + 1e-9
            empty = (~members.any(1)).nonzero().flatten().tolist()
            if empty:
                raise ValueError(f"sectors {empty} contain no sensor; use fewer sectors than {sectors}")
        self.num_ranges = num_ranges
        self.members = members  # [S, N]
        self.num_sectors = members.shape[0]
        self.edges = edges
        self.num_bins = edges.numel() + 1
        self.bearing_sectors = bearing_sectors
        self.bearing_columns = (num_ranges, num_ranges + 1) if bearing_columns is None else tuple(bearing_columns)
        self.distance_edges = distance_edges
        self.distance_bins = 1 if distance_edges is None else distance_edges.numel() + 1
        if distance_column is None:
            distance_column = self.bearing_columns[1] + 1
        if isinstance(distance_column, bool) or not isinstance(distance_column, int) or distance_column < 0:
            raise ValueError(f"distance_column must be an int >= 0, got {distance_column!r}")
        self.distance_column = distance_column
        if move_column is not None and (isinstance(move_column, bool) or not isinstance(move_column, int)
                                        or move_column < 0):
            raise ValueError(f"move_column must be None or an int >= 0, got {move_column!r}")
        if isinstance(num_moves, bool) or not isinstance(num_moves, int) or num_moves < 1:
            raise ValueError(f"num_moves must be a positive int, got {num_moves!r}")
        self.move_column, self.num_moves = move_column, num_moves
        self.move_bins = 1 if move_column is None else num_moves + 1
        if nearest_column is not None and (isinstance(nearest_column, bool) or not isinstance(nearest_column, int)
                                           or nearest_column < 0):
            raise ValueError(f"nearest_column must be None or an int >= 0, got {nearest_column!r}")
        self.nearest_column = nearest_column
        self.nearest_bins = 1 if nearest_column is None else 2
        self.range_states = self.num_bins**self.num_sectors
        self.num_states = (self.range_states * max(bearing_sectors, 1) * self.distance_bins * self.move_bins
                           * self.nearest_bins)
        if self.num_states > 2**62:
            raise ValueError(f"{self.num_states} states do not fit an int64 index; use fewer sectors or bins")
        self._radix = self.num_bins ** torch.arange(self.num_sectors, dtype=torch.int64)

    # ------------------------------------------------------------------ pieces
    def sector_ranges(self, ranges: torch.Tensor) -> torch.Tensor:
        """Minimum range per sector: ``[B, N] -> [B, S]``."""
        m = self.members.to(ranges.device)
        return ranges[..., None, :].masked_fill(~m, math.inf).amin(-1)

    def range_bins(self, ranges: torch.Tensor) -> torch.Tensor:
        """Bin of each sector, int64 ``[B, S]``."""
        return torch.bucketize(self.sector_ranges(ranges).contiguous(), self.edges.to(ranges.device), right=True)

    def bearing_bin(self, cos_b: torch.Tensor, sin_b: torch.Tensor) -> torch.Tensor:
        """Bearing bin, int64 ``[B]``, bin 0 centred on bearing 0."""
        G = self.bearing_sectors
        b = torch.atan2(sin_b, cos_b).to(torch.float64)
        return torch.floor((b + math.pi / G) / (2 * math.pi / G)).to(torch.int64).remainder(G)

    def distance_bin(self, distance: torch.Tensor) -> torch.Tensor:
        """Distance bin, int64 ``[B]``: ``#{distance_edges <= d}`` (NaN: the last bin, as the ranges)."""
        return torch.bucketize(distance.contiguous(), self.distance_edges.to(distance.device), right=True)

    def move_bin(self, move: torch.Tensor) -> torch.Tensor:
        """Move bin, int64 ``[B]``: ``round(move) + 1`` clamped into ``0..num_moves`` (NaN: 0)."""
        m = torch.nan_to_num(move.to(torch.float64), nan=-1.0).round().clamp(-1, self.num_moves - 1)
        return m.to(torch.int64) + 1

    def nearest_bin(self, flag: torch.Tensor) -> torch.Tensor:
        """Nearest-flag bin, int64 ``[B]``: 1 where ``flag >= 0.5``, else 0 (NaN: 0)."""
        return (flag >= 0.5).to(torch.int64)

    def encode_bins(self, bins: torch.Tensor, bearing: torch.Tensor | None = None,
                    distance: torch.Tensor | None = None, move: torch.Tensor | None = None,
                    nearest: torch.Tensor | None = None) -> torch.Tensor:
        """``bins`` int64 ``[B, S]`` (+ bearing bin ``[B]``, + distance bin ``[B]``, + move bin
        ``[B]``, + nearest bin ``[B]``) -> state index int64 ``[B]``."""
        s = (bins * self._radix.to(bins.device)).sum(-1)
        if self.bearing_sectors:
            s = s + self.range_states * bearing
        if self.distance_edges is not None:
            s = s + self.range_states * max(self.bearing_sectors, 1) * distance
        if self.move_column is not None:
            s = s + self.range_states * max(self.bearing_sectors, 1) * self.distance_bins * move
        if self.nearest_column is not None:
            s = s + self.range_states * max(self.bearing_sectors, 1) * self.distance_bins * self.move_bins * nearest
        return s

    def decode(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """State index int64 ``[B]`` -> ``(bins int64 [B, S], bearing bin int64 [B] or None)``."""
        self._check_index(index)
        bins = (index[..., None] // self._radix.to(index.device)) % self.num_bins
        bearing = (index // self.range_states) % max(self.bearing_sectors, 1) if self.bearing_sectors else None
        return bins, bearing

    def decode_distance(self, index: torch.Tensor) -> torch.Tensor:
        """State index int64 ``[B]`` -> distance bin int64 ``[B]`` (0 without distance bins)."""
        self._check_index(index)
        return (index // (self.range_states * max(self.bearing_sectors, 1))) % self.distance_bins

    def decode_move(self, index: torch.Tensor) -> torch.Tensor:
        """State index int64 ``[B]`` -> move bin int64 ``[B]`` (previous move + 1; 0 without move bins)."""
        self._check_index(index)
        return (index // (self.range_states * max(self.bearing_sectors, 1) * self.distance_bins)) % self.move_bins

    def decode_nearest(self, index: torch.Tensor) -> torch.Tensor:
        """State index int64 ``[B]`` -> nearest bin int64 ``[B]`` (0 without the flag)."""
        self._check_index(index)
        return index // (self.range_states * max(self.bearing_sectors, 1) * self.distance_bins * self.move_bins)

    def _check_index(self, index) -> None:
        if not isinstance(index, torch.Tensor) or index.dtype != torch.int64:
            raise TypeError(f"index must be an int64 tensor, got {getattr(index, 'dtype', type(index).__name__)}")
        if index.numel() and (int(index.min()) < 0 or int(index.max()) >= self.num_states):
            raise ValueError(f"index values must lie in [0, {self.num_states}), got min {int(index.min())}, max {int(index.max())}")

    # ------------------------------------------------------------------ whole observation
    def __call__(self, observation: torch.Tensor) -> torch.Tensor:
        """Observation float ``[B, D]`` (ranges in the first ``N`` columns) -> int64 ``[B]``."""
        if observation.shape[-1] < self.num_ranges:
            raise ValueError(f"observation must have >= {self.num_ranges} columns, got shape {tuple(observation.shape)}")
        bins = self.range_bins(observation[..., : self.num_ranges])
        bearing = None
        if self.bearing_sectors:
            c, s = self.bearing_columns
            if observation.shape[-1] <= max(c, s):
                raise ValueError(f"bearing columns {self.bearing_columns} are outside an observation of shape {tuple(observation.shape)}")
            bearing = self.bearing_bin(observation[..., c], observation[..., s])
        distance = None
        if self.distance_edges is not None:
            distance = self.distance_bin(_column(observation, self.distance_column, "distance"))
        move = None
        if self.move_column is not None:
            move = self.move_bin(_column(observation, self.move_column, "move"))
        nearest = None
        if self.nearest_column is not None:
            nearest = self.nearest_bin(_column(observation, self.nearest_column, "nearest"))
        return self.encode_bins(bins, bearing, distance, move, nearest)

    encode = __call__


class DiscretizeObservation(Transform):
    """TorchRL transform writing ``out_key`` (int64 ``[B]``, ``Categorical(num_states)``) from the
    observation through a :class:`RangeDiscretizer`; the observation itself is kept, so the same
    env feeds tabular and neural policies."""

    def __init__(self, discretizer: RangeDiscretizer, in_key="observation", out_key="state"):
        super().__init__(in_keys=[in_key], out_keys=[out_key])
        self.discretizer = discretizer

    def _apply_transform(self, obs: torch.Tensor) -> torch.Tensor:
        return self.discretizer(obs)

    def _reset(self, tensordict, tensordict_reset):
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec):
        ref = observation_spec[self.in_keys[0]]
        observation_spec[self.out_keys[0]] = Categorical(
            self.discretizer.num_states, shape=ref.shape[:-1], dtype=torch.int64, device=ref.device
        )
        return observation_spec
