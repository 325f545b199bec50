"""The 600 x 400 range-sensor grid world of the paper's Sec. V-A (Figs. 5-7), batched over robots.

gymnax-style: :class:`GridWorld` holds what fixes shapes (maps, their configuration space and range
tables, built once in the constructor); :meth:`GridWorld.reset` and :meth:`GridWorld.step` are pure
functions of a :class:`GridState` of plain tensors (no Python loop over robots or rays). The TorchRL
and Gymnasium envs (``nav_envs.py``) are thin wrappers over this one implementation.

Robot: a disc of ``robot_radius`` cells centred on a cell; no heading (holonomic). Actions: 8
compass moves of ``step_size`` cells, action ``k`` towards angle ``k * 45`` degrees (0 = +x/east,
2 = +y/north). A move that sweeps the disc over an obstacle (or out of the map) is a collision: the
robot stops at the first blocked cell of its path and the episode terminates. Sensors: 16 rays at
``i * 22.5`` degrees (sensor 0 along +x), read from the robot centre, see ``sensors.py``.

Tasks (``GridParams.task``):
  * ``"navigation"``: reward -1 per step, +100 on reaching the goal disc (``goal_radius``),
    -100 on collision (the paper's values). Observation ``[16 ranges, cos b, sin b, goal dist]``
    with ``b`` the goal bearing (robot frame = world axes, the robot has no heading), float32 [B, 19].
  * ``"wander"`` (obstacle avoidance, Fig. 6): +1 per step survived, -100 on collision, no goal.
    Observation: the 16 ranges, float32 ``[B, 16]``.
With ``GridParams.last_move`` the observation gets one more column: the robot's previous
move (0..7; -1 after a reset), what its own odometry tells it. It lets a memoryless table tell
apart places that read alike but were entered from different sides (``RangeDiscretizer``'s
``move_column``; docs/results-navigation.md, "last move").
With ``GridParams.nearest_flag`` (navigation) one more, last column follows: 1 where the robot is
nearer the goal than at every earlier step of its episode (the start counts as nearest), else 0,
what its odometry and the goal tell it. It is a Bug algorithm's leave condition: a memoryless
table can then drive to the goal while it gains ground and follow a wall while it does not
(``RangeDiscretizer``'s ``nearest_column``; docs/results-navigation.md, "nearest flag").
With ``GridParams.shaping = c > 0`` the navigation reward gets potential-based shaping on the goal
distance ``d`` (cells, robot centre to goal): each step adds ``c (d - gamma_s d')`` with
``gamma_s = shaping_gamma`` (default 1, the distance gained: a loop earns nothing; why not the
learner's gamma: envs/shaping.py). The sign of a terminal reward is kept (checked in ``GridWorld``),
so a success is still a positive termination.
Episodes are truncated (not terminated) after ``max_steps`` steps.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch

from .maps import inflate, resolve_map
from .sensors import range_tables, read_ranges
from .shaping import check_shaping_params, check_terminal_signs, goal_distance, shaped_reward

TASKS = ("navigation", "wander")


@dataclass(frozen=True)
class GridParams:
    """Parameters of the grid world; see ``docs/envs.md`` for the reasons behind each default."""

    task: str = "navigation"
    robot_radius: float = 4.0  # cells; with 5 cm cells a 0.4 m robot (the paper is silent)
    step_size: int = 4  # cells per move
    num_sensors: int = 16  # Sec. V-A
    max_range: float = 60.0  # cells (3 m with 5 cm cells)
    ray_step: float = 0.5  # cells between ray samples
    goal_radius: float = 10.0  # cells
    min_goal_distance: float = 150.0  # cells between a sampled start and goal
    max_steps: int = 1000
    step_reward: float = -1.0  # navigation, Sec. V-A
    goal_reward: float = 100.0
    collision_reward: float = -100.0
    survive_reward: float = 1.0  # wander
    start: tuple[int, int] | None = None  # a fixed start cell (x, y) of every episode; None: sampled
    goal: tuple[int, int] | None = None  # a fixed goal cell (x, y), navigation only; None: sampled
    last_move: bool = False  # the previous move (0..7, -1 after a reset) as an observation column
    nearest_flag: bool = False  # navigation: 1 where nearer the goal than ever before in the episode, a last column
    shaping: float = 0.0  # navigation: potential-based shaping on the goal distance, cells^-1 (0: the paper's rewards)
    shaping_gamma: float = 1.0  # gamma_s of the shaping term; 1: a loop earns nothing (see the module docstring)

    @property
    def goal_dim(self) -> int:
        """Goal columns of the observation: cos b, sin b and distance in the navigation task, none in wander."""
        return 3 if self.task == "navigation" else 0

    @property
    def obs_dim(self) -> int:
        """Observation columns: the ranges, the goal's (``goal_dim``), the last move, the nearest flag."""
        return self.num_sensors + self.goal_dim + int(self.last_move) + int(self.nearest_flag)

    @property
    def move_column(self) -> int | None:
        """Column of the previous move in the observation (None without ``last_move``)."""
        return self.num_sensors + self.goal_dim if self.last_move else None

    @property
    def nearest_column(self) -> int | None:
        """Column of the nearest flag in the observation, the last (None without ``nearest_flag``)."""
        return self.obs_dim - 1 if self.nearest_flag else None

    def __post_init__(self):
        for name in ("start", "goal"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, (tuple, list)) or len(v) != 2
                                  or not all(isinstance(c, int) and not isinstance(c, bool) for c in v)):
                raise ValueError(f"{name} must be None or a cell (x, y) of two ints, got {v!r}")
            if v is not None:
                object.__setattr__(self, name, tuple(v))
        if self.goal is not None and self.task != "navigation":
            raise ValueError(f"a fixed goal needs task 'navigation', got task {self.task!r}")
        for name in ("last_move", "nearest_flag"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.task not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {self.task!r}")
        if self.nearest_flag and self.task != "navigation":
            raise ValueError(f"nearest_flag needs the goal: task 'navigation', not {self.task!r}")
        check_shaping_params(self.shaping, self.shaping_gamma)
        if self.shaping and self.task != "navigation":
            raise ValueError(f"shaping needs the goal distance: task 'navigation', not {self.task!r}")
        for name in ("robot_radius",):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("step_size", "num_sensors", "max_steps"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        for name in ("max_range", "ray_step", "goal_radius"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


@dataclass
class GridState:
    """Per-robot state: ``xy`` int64 [B, 2] (cell x, y), ``goal`` int64 [B, 2], ``map_id`` int64
    [B], ``t`` int64 [B] (steps taken in the episode), ``last_move`` int64 [B] (the previous
    move, -1 after a reset; None is read as -1 everywhere); with ``GridParams.nearest_flag``
    ``best_d2`` int64 [B] (the smallest squared goal distance of the episode so far, the current
    cell's included) and ``nearest`` bool [B] (the current cell is nearer than every earlier
    one), else None."""

    xy: torch.Tensor
    goal: torch.Tensor
    map_id: torch.Tensor
    t: torch.Tensor
    last_move: torch.Tensor | None = None
    best_d2: torch.Tensor | None = None
    nearest: torch.Tensor | None = None

    def moves(self) -> torch.Tensor:
        """``last_move``, with -1 where it is None."""
        return torch.full_like(self.t, -1) if self.last_move is None else self.last_move

    def where(self, mask: torch.Tensor, other: "GridState") -> "GridState":
        """Take ``other``'s entries where ``mask`` (bool [B]) is set, else this state's."""
        out = {}
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if f.name == "last_move":
                a, b = self.moves(), other.moves()
            if a is None and b is None:  # no nearest flag
                out[f.name] = None
                continue
            m = mask.reshape(-1, *([1] * (a.ndim - 1)))
            out[f.name] = torch.where(m, b, a)
        return GridState(**out)

    def clone(self) -> "GridState":
        return GridState(*(None if getattr(self, f.name) is None else getattr(self, f.name).clone()
                           for f in dataclasses.fields(self)))


def move_offsets(step_size: int) -> torch.Tensor:
    """Cell offsets of the 8 moves, int64 ``[8, 2]``: ``round(step_size * (cos, sin)(k * 45 deg))``."""
    a = torch.arange(8, dtype=torch.float64) * (math.pi / 4)
    return torch.stack([torch.cos(a), torch.sin(a)], -1).mul(step_size).round().to(torch.int64)


def path_offsets(moves: torch.Tensor) -> torch.Tensor:
    """Cells swept by each move, int64 ``[A, n, 2]``: ``round(j / n * move)``, ``j = 1..n``, with
    ``n = max(|dx|, |dy|)`` over all moves (the last entry is the move itself)."""
    n = int(moves.abs().max().clamp_min(1))
    j = torch.arange(1, n + 1, dtype=torch.float64)[None, :, None] / n
    return (j * moves[:, None, :].to(torch.float64)).round().to(torch.int64)


class GridWorld:
    """Maps, their configuration space and range tables; pure batched ``reset``/``step``.

    Args:
        maps: a built-in name (``"sparse"``, ``"clustered"``), a file path, a bool tensor ``[H, W]``
            or ``[M, H, W]``, or a list of those (all of one shape). Robot ``b`` uses map
            ``map_id[b]`` (default ``b % M``).
        params: :class:`GridParams`.
        device: where all tensors live (any torch device).
    """

    def __init__(self, maps="sparse", params: GridParams | None = None, device=None):
        self.params = params = GridParams() if params is None else params
        self.device = torch.device("cpu") if device is None else torch.device(device)
        if isinstance(maps, torch.Tensor) and maps.ndim == 3:
            maps = list(maps)
        maps = [resolve_map(m) for m in (maps if isinstance(maps, (list, tuple)) else [maps])]
        if not maps:
            raise ValueError("maps must not be empty")
        shapes = {tuple(m.shape) for m in maps}
        if len(shapes) != 1:
            raise ValueError(f"all maps must have one shape, got {sorted(shapes)}")
        self.grids = torch.stack(maps).to(self.device)  # [M, H, W]
        self.num_maps, self.height, self.width = self.grids.shape
        self.cspace = inflate(self.grids.cpu(), params.robot_radius).to(self.device)  # [M, H, W]
        free_counts = (~self.cspace).flatten(1).sum(1)
        if bool((free_counts == 0).any()):
            bad = int((free_counts == 0).nonzero()[0])
            raise ValueError(f"map {bad} has no cell where a robot of radius {params.robot_radius} fits")
        self.free_counts = free_counts  # [M]
        idx = [(~c).flatten().nonzero().squeeze(1) for c in self.cspace]
        self.free_cells = torch.nn.utils.rnn.pad_sequence(idx, batch_first=True)  # [M, F] flat y*W+x
        # a fixed start / goal (params.start, params.goal): checked on every map once, int64 [2]
        all_maps = torch.arange(self.num_maps, device=self.device)
        self.start = self.goal = None
        for name in ("start", "goal"):
            cell = getattr(params, name)
            if cell is not None:
                xy = torch.tensor([cell] * self.num_maps, dtype=torch.int64, device=self.device)
                setattr(self, name, self._check_cells(xy, f"params.{name}", self.num_maps, all_maps,
                                                      free=name == "start")[0])
        self.tables = range_tables(self.grids, params.num_sensors, params.max_range, params.ray_step)
        self.moves = move_offsets(params.step_size).to(self.device)  # [8, 2]
        self.paths = path_offsets(self.moves).to(self.device)  # [8, n, 2]
        self.num_actions = 8
        self.goal_dim = params.goal_dim
        self.obs_dim = params.obs_dim
        diag = math.hypot(self.width, self.height)
        hi = [params.max_range] * params.num_sensors + ([1.0, 1.0, diag] if self.goal_dim else [])
        lo = [0.0] * params.num_sensors + ([-1.0, -1.0, 0.0] if self.goal_dim else [])
        if params.last_move:
            lo, hi = lo + [-1.0], hi + [float(self.num_actions - 1)]
        if params.nearest_flag:
            lo, hi = lo + [0.0], hi + [1.0]
        if params.shaping:  # a step moves at most sqrt(2) step_size cells; a goal lies within goal_radius
            check_terminal_signs(params.shaping, params.shaping_gamma, params.goal_reward, params.collision_reward,
                                 params.goal_radius, math.sqrt(2) * params.step_size, diag, "this map")
        #: column of the previous move in the observation (None without ``params.last_move``)
        self.move_column = params.move_column
        #: column of the nearest flag in the observation (None without ``params.nearest_flag``)
        self.nearest_column = params.nearest_column
        self.obs_low = torch.tensor(lo, dtype=torch.float32, device=self.device)
        self.obs_high = torch.tensor(hi, dtype=torch.float32, device=self.device)

    # ------------------------------------------------------------------ helpers
    def _sample_free(self, map_id: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Free cells (int64 [..., 2] as x, y) from uniforms ``u`` [...] on maps ``map_id`` [...]."""
        count = self.free_counts[map_id]
        k = (u * count).to(torch.int64).clamp_max(count - 1)
        flat = self.free_cells[map_id, k]
        return torch.stack([flat % self.width, flat // self.width], -1)

    def collides(self, map_id: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        """Whether a robot centred at cells ``xy`` int64 [..., 2] on ``map_id`` [...] touches an
        obstacle or leaves the map, bool [...]."""
        x, y = xy[..., 0], xy[..., 1]
        inside = (x >= 0) & (x < self.width) & (y >= 0) & (y < self.height)
        xc, yc = x.clamp(0, self.width - 1), y.clamp(0, self.height - 1)
        return ~inside | self.cspace[map_id, yc, xc]

    def observe(self, state: GridState) -> torch.Tensor:
        """Observation float32 ``[B, obs_dim]`` (layout in the module docstring)."""
        ranges = read_ranges(self.tables, state.map_id, state.xy)
        cols = [ranges]
        if self.goal_dim:
            d = (state.goal - state.xy).to(torch.float32)
            dist = d.norm(dim=-1, keepdim=True)
            bearing = torch.atan2(d[:, 1:2], d[:, 0:1])
            cols += [torch.cos(bearing), torch.sin(bearing), dist]
        if self.params.last_move:
            cols.append(state.moves().to(torch.float32)[:, None])
        if self.params.nearest_flag:
            cols.append(state.nearest.to(torch.float32)[:, None])
        return cols[0] if len(cols) == 1 else torch.cat(cols, -1)

    # ------------------------------------------------------------------ pure dynamics
    def reset(
        self,
        batch_size: int,
        generator: torch.Generator | None = None,
        state: GridState | None = None,
        mask: torch.Tensor | None = None,
        start: torch.Tensor | None = None,
        goal: torch.Tensor | None = None,
        map_id: torch.Tensor | None = None,
        prev_obs: torch.Tensor | None = None,
    ) -> tuple[GridState, torch.Tensor]:
        """New episodes for the robots in ``mask`` (bool [B]; all when None) -> ``(state, obs)``.

        Starts are uniform over free configuration-space cells; goals are the first of 16 uniform
        free candidates at least ``min_goal_distance`` from the start (else the farthest).
        ``params.start`` / ``params.goal`` fix them for every episode (the uniforms are still drawn,
        so the generator advances as without them); ``start``, ``goal`` int64 [B, 2] and ``map_id``
        int64 [B] override both (checked).

        A partial reset (``state`` and ``mask`` given) samples and writes only the masked robots.
        ``prev_obs`` (float32 ``[B, obs_dim]``, the observation of ``state``) lets it observe only
        them too: the other rows are copied from ``prev_obs`` (observations are a pure function
        of the state, so the result is the same; the TorchRL env passes its last observation).
        """
        B, dev = int(batch_size), self.device
        if map_id is None:
            map_id = state.map_id if state is not None else torch.arange(B, device=dev) % self.num_maps
        else:
            map_id = self._check_index(map_id, "map_id", (B,), self.num_maps)
        u = torch.rand(B, 17, generator=generator, device=dev, dtype=torch.float64)
        # A partial reset samples only the robots being reset (the uniforms of all B are still
        # drawn, so the generator advances exactly as in a full reset and results are unchanged).
        rows = mask.reshape(-1).nonzero().squeeze(1) if state is not None and mask is not None else None
        pick_rows = (lambda x: x) if rows is None else (lambda x: x[rows])  # noqa: E731
        m = pick_rows(map_id)
        if start is not None:
            start = pick_rows(self._check_cells(start, "start", B, map_id))
        elif self.start is not None:  # checked on every map at construction
            start = self.start.expand(m.shape[0], 2).clone()
        else:
            start = self._sample_free(m, pick_rows(u[:, 0]))
        if goal is None and self.goal is not None:
            goal = self.goal.expand(m.shape[0], 2).clone()
        elif goal is None:
            n = m.shape[0]
            cand = self._sample_free(m[:, None].expand(n, 16), pick_rows(u[:, 1:]))  # [n, 16, 2]
            dist = (cand - start[:, None]).to(torch.float64).norm(dim=-1)
            ok = dist >= self.params.min_goal_distance
            pick = torch.where(ok.any(1), ok.to(torch.int64).argmax(1), dist.argmax(1))
            goal = cand[torch.arange(n, device=dev), pick]
        else:
            goal = pick_rows(self._check_cells(goal, "goal", B, map_id, free=False))
        # the nearest flag: the start is the nearest cell of the episode so far
        best = (start - goal).square().sum(-1) if self.params.nearest_flag else None
        if rows is None:
            new = GridState(start, goal, map_id, torch.zeros(B, dtype=torch.int64, device=dev),
                            torch.full((B,), -1, dtype=torch.int64, device=dev), best,
                            None if best is None else torch.ones(B, dtype=torch.bool, device=dev))
        else:
            new = GridState(state.xy.index_put((rows,), start), state.goal.index_put((rows,), goal),
                            state.map_id.index_put((rows,), m), state.t.index_put((rows,), torch.zeros_like(rows)),
                            state.moves().index_put((rows,), torch.full_like(rows, -1)),
                            None if best is None else state.best_d2.index_put((rows,), best),
                            None if best is None else state.nearest.index_put((rows,), torch.ones_like(rows, dtype=torch.bool)))
        if rows is None or prev_obs is None:
            return new, self.observe(new)
        pick = lambda t: None if t is None else t[rows]  # noqa: E731
        sub = GridState(*(pick(getattr(new, f.name)) for f in dataclasses.fields(GridState)))
        return new, prev_obs.index_put((rows,), self.observe(sub))

    def step(self, state: GridState, action: torch.Tensor):
        """One move for every robot (int64 ``action`` [B] in 0..7). No checks (hot path).

        Returns ``(state, obs [B, obs_dim], reward float32 [B], terminated bool [B],
        truncated bool [B])``.
        """
        p = self.params
        path = state.xy[:, None, :] + self.paths[action]  # [B, n, 2]
        blocked = self.collides(state.map_id[:, None], path)  # [B, n]
        collided = blocked.any(1)
        first = torch.where(collided, blocked.to(torch.int64).argmax(1), path.shape[1] - 1)
        end = path[torch.arange(path.shape[0], device=path.device), first]
        end = torch.stack([end[:, 0].clamp(0, self.width - 1), end[:, 1].clamp(0, self.height - 1)], -1)
        t = state.t + 1
        new = GridState(end, state.goal, state.map_id, t, action.to(torch.int64))
        if p.task == "navigation":
            d2 = (end - state.goal).square().sum(-1)
            if p.nearest_flag:  # nearer than every earlier cell of the episode
                new.nearest, new.best_d2 = d2 < state.best_d2, torch.minimum(d2, state.best_d2)
            reached = ~collided & (d2 <= p.goal_radius**2)
            reward = torch.where(collided, p.collision_reward, torch.where(reached, p.goal_reward, p.step_reward))
            if p.shaping:  # F = c (d - gamma_s d'), float32 (the squares are exact: integers < 2^24)
                d_old = goal_distance(*(state.xy - state.goal).unbind(-1))
                reward = shaped_reward(reward, p.shaping, p.shaping_gamma, d_old, d2.to(torch.float32).sqrt())
        else:
            reached = torch.zeros_like(collided)
            reward = torch.where(collided, p.collision_reward, p.survive_reward)
        terminated = collided | reached
        truncated = ~terminated & (t >= p.max_steps)
        return new, self.observe(new), reward.to(torch.float32), terminated, truncated

    # ------------------------------------------------------------------ checks
    def _check_index(self, x, name, shape, upper):
        if not isinstance(x, torch.Tensor) or x.dtype not in (torch.int64, torch.int32):
            raise TypeError(f"{name} must be an int64 tensor, got {getattr(x, 'dtype', type(x).__name__)}")
        if tuple(x.shape) != tuple(shape):
            raise ValueError(f"{name} must have shape {tuple(shape)}, got {tuple(x.shape)}")
        if x.numel() and (int(x.min()) < 0 or int(x.max()) >= upper):
            raise ValueError(f"{name} values must lie in [0, {upper}), got {x.tolist()}")
        return x.to(torch.int64).to(self.device)

    def _check_cells(self, xy, name, B, map_id, free=True):
        if not isinstance(xy, torch.Tensor) or xy.dtype not in (torch.int64, torch.int32):
            raise TypeError(f"{name} must be an int64 tensor [B, 2], got {getattr(xy, 'dtype', type(xy).__name__)}")
        if tuple(xy.shape) != (B, 2):
            raise ValueError(f"{name} must have shape {(B, 2)}, got {tuple(xy.shape)}")
        xy = xy.to(torch.int64).to(self.device)
        out = (xy[:, 0] < 0) | (xy[:, 0] >= self.width) | (xy[:, 1] < 0) | (xy[:, 1] >= self.height)
        if bool(out.any()):
            raise ValueError(f"{name} {xy[out][0].tolist()} is outside the {self.width} x {self.height} map")
        if free:
            bad = self.collides(map_id, xy)
            if bool(bad.any()):
                raise ValueError(f"{name} {xy[bad][0].tolist()} is in collision (obstacle within robot_radius)")
        return xy
