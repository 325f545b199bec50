"""The fast env-learning path: tabular learners on the navigation envs, env and learner fused in C.

:class:`NavRunner` runs what :class:`qirl_torch.env_runner.EnvRunner` runs on a
``qirl_envs.GridNavEnv`` (tasks ``"wander"`` and ``"navigation"``) or ``qirl_envs.CorridorEnv``
with a ``qirl_envs.RangeDiscretizer``, and gives the same records and tables: one lockstep step is
one call of the C kernel (``qirl_torch/backends/nav_kernel.c``) that, per learner, acts, moves
its robots (the env's dynamics written out per robot), discretises their observations and updates
the table; the env's randomness is drawn in Python from the env's own ``torch.Generator`` in the
order the torch env draws it. ``EnvRunner`` stays the readable oracle: with the same seeds the
actions are the same and the tables agree to float rounding (tests/test_fast_env_path.py); where
the env uses float32 transcendentals (the corridor's motion and rays, the goal bearing) the C
library rounds differently in the last bit, so a state can differ where a value lies within an ulp
of a bin edge (rare, then the trajectories part).

**Many robots per table.** ``robots_per_learner = R``: the env's ``B`` robots are ``L = B / R``
learners of ``R`` robots each, robot ``l R + r`` feeding learner ``l``'s one table (``hparams`` has
``L`` learners). Semantics of one step: every robot chooses its action from the table as it is at
the start of the step; then the R transitions update the table one after another in robot order
(robot 0 first), each reading the table as the previous update left it, as a single learner
applying them in that order would. Each robot draws its own random numbers: robot 0 the learner's
streams (``rng.stream_key(seed, stream)``, so R = 1 is ``EnvRunner``), robot r > 0
:func:`robot_keys`. A learner's episodes are the episodes of its robots in the order they end
(robot order within a step); ``num_episodes`` E counts them all and the learner stops learning
after the step in which the E-th ends (episodes beyond E ending in that same step are not
recorded). Records ``[L, E]``, as ``EnvRunner``'s.

Success is :func:`qirl_torch.env_runner.reward_is_positive` (a termination with a positive
reward: the goal, the target room). Supported learners: what the native backend runs except
TDControl (it needs a model): QiRL (paper schedules), every ``configs.make_qirl`` configuration,
``QLearning`` (epsilon-greedy, Boltzmann); complex64 amplitudes, float32 values and Q. CPU only
(the kernel is C); ``EnvRunner`` runs on any device. The TorchRL env object supplies the core,
its parameters and its generator; its own TorchRL state is not updated by the runner.
"""

from __future__ import annotations

import functools
import hashlib

import torch

from qirl_envs.corridor import Corridor
from qirl_envs.discretize import RangeDiscretizer
from qirl_envs.grid_world import GridWorld

from . import rng
from .backends import nav as _nav
from .backends import native
from .baselines import QLearning, TDControl
from .checkpoint_io import (CheckpointError, algorithm_fingerprint, read_checkpoint, require, require_same_hparams,
                            tensor_copies, write_checkpoint)
from .env_runner import RunnerResult
from .hyperparameters import Hyperparameters
from .judged import JudgedQiRL
from .n_step import check_n_step, empty_pending
from .validation import _check_finite, _check_interval, _check_layout, check_count, check_finite_result, check_tables, specs

#: version of :meth:`NavRunner.state_dict`'s layout
CHECKPOINT_VERSION = 1

_MASK32 = 0xFFFFFFFF


#: the hyperparameters the kernel reads from per-learner tensors [L] (float64)
_HP_JOB_FIELDS = ("eta", "gamma", "k", "phi1", "phi2", "epsilon", "temperature")


def robot_keys(keys: torch.Tensor, robots: int) -> torch.Tensor:
    """Per-robot stream keys, int64 ``[L * R]`` from the learners' keys ``[L]`` (robot ``l R + r``):
    robot 0 keeps its learner's key, robot ``r > 0`` gets ``mix32(key ^ mix32(r * 0x9E3779B9))``
    (:func:`qirl_torch.rng.mix32`), an independent stream per robot."""
    r = torch.arange(robots, dtype=torch.int64, device=keys.device)
    salt = rng.mix32((r * 0x9E3779B9) & _MASK32)  # [R]
    mixed = rng.mix32(keys[:, None] ^ salt[None, :])
    return torch.where(r[None, :] == 0, keys[:, None], mixed).reshape(-1)


def _core_of(env):
    core = getattr(env, "core", None)
    if not isinstance(core, (GridWorld, Corridor)) or not isinstance(getattr(env, "generator", None), torch.Generator):
        raise TypeError(f"env must be a qirl_envs.GridNavEnv or CorridorEnv, got {type(env).__name__}")
    return core


class NavRunner:
    """``EnvRunner`` for the navigation envs, in C (see the module docstring).

    Args:
        env: a ``GridNavEnv`` or ``CorridorEnv`` with ``batch_size [B]``, on the CPU.
        algorithm: ``make_qirl(name)``, ``QiRL(...)`` or ``QLearning(mask)``.
        hparams: :class:`Hyperparameters` of ``L = B / robots_per_learner`` learners.
        num_episodes: E >= 1 episodes per learner.
        discretizer: a ``RangeDiscretizer`` reading the env's ranges (its ``num_ranges`` = the
            env's range columns; with ``bearing_sectors`` > 0, the goal bearing columns).
        robots_per_learner: R >= 1, dividing B.
        action_mask: bool ``[S, A]``; default every action everywhere.
        n_step: n >= 1: each transition is updated with its n-step return (:mod:`qirl_torch.n_step`,
            per robot); n > 1 needs a learner with a Q table (``QLearning``, ``JudgedQiRL``). The
            pending transitions are in ``state`` (``pending_state``, ``pending_action`` ``[B, n]``,
            ``pending_reward``, ``pending_count`` ``[B]``) and in checkpoints.

    Attributes: ``tables`` (the algorithm's, ``[L, S, A]`` / ``[L, S]``, written in place by the
    kernel), ``state`` (per robot ``[B]``: ``state``, ``next_state``, ``action``, ``reward``,
    ``terminated``, ``truncated``, ``episode_steps``, ``episode_return``; per learner ``[L]``:
    ``episode``, ``finished``; records ``[L, E]``), ``env_state`` (the robots' poses, ``[B, ...]``),
    ``counter`` (lockstep steps run).
    """

    def __init__(self, env, algorithm, hparams: Hyperparameters, num_episodes: int,
                 discretizer: RangeDiscretizer, robots_per_learner: int = 1, action_mask: torch.Tensor | None = None,
                 n_step: int = 1):
        core = _core_of(env)
        if not isinstance(hparams, Hyperparameters):
            raise TypeError(f"hparams must be Hyperparameters, got {type(hparams).__name__}")
        check_count(num_episodes, "num_episodes")
        check_count(robots_per_learner, "robots_per_learner")
        if core.device.type != "cpu":
            raise ValueError(f"NavRunner runs on the CPU (a C kernel); the env is on {core.device}: use EnvRunner there")
        if len(env.batch_size) != 1:
            raise ValueError(f"env.batch_size must be [B], got {list(env.batch_size)}")
        B, R = int(env.batch_size[0]), robots_per_learner
        if B % R:
            raise ValueError(f"robots_per_learner {R} does not divide the env's {B} robots")
        L = B // R
        if hparams.batch_size != L:
            raise ValueError(f"hparams has {hparams.batch_size} learners but {B} robots / {R} per learner make {L}")
        if type(algorithm) is TDControl or not native.supports(algorithm):
            raise ValueError(f"NavRunner does not run {algorithm!r} (supported: QiRL with the paper's schedules, the "
                             "make_qirl configurations, QLearning; complex64 tables); use EnvRunner")
        self.env, self.core, self.algorithm, self.discretizer = env, core, algorithm, discretizer
        self.grid = isinstance(core, GridWorld)
        self._check_discretizer(discretizer)
        S, A = discretizer.num_states, core.num_actions
        if action_mask is None:
            action_mask = torch.ones(S, A, dtype=torch.bool)
        if not isinstance(action_mask, torch.Tensor) or action_mask.dtype != torch.bool or tuple(action_mask.shape) != (S, A):
            raise ValueError(f"action_mask must be bool [{S}, {A}], got {getattr(action_mask, 'dtype', type(action_mask).__name__)} "
                             f"{tuple(getattr(action_mask, 'shape', ()))}")
        if not bool(action_mask.any(1).all()):
            raise ValueError(f"action_mask has states without an action, e.g. {int((~action_mask.any(1)).nonzero()[0])}")
        self.action_mask = action_mask.cpu()
        if isinstance(algorithm, (QLearning, JudgedQiRL)) and algorithm.action_mask is not None:
            am = algorithm.action_mask
            if (not isinstance(am, torch.Tensor) or am.dtype != torch.bool or tuple(am.shape) != (S, A)
                    or not bool(am.cpu().any(1).all())):
                raise ValueError(f"the algorithm's action_mask must be bool [{S}, {A}] with an action in every state, "
                                 f"got {getattr(am, 'dtype', type(am).__name__)} {tuple(getattr(am, 'shape', ()))}")
        self.hp = hparams.to("cpu")
        self.batch_size, self.num_learners, self.robots_per_learner = B, L, R
        self.num_states, self.num_actions, self.num_episodes = S, A, num_episodes
        self.tables = algorithm.init_tables(self.action_mask, L, torch.float32)
        select_mask = algorithm.action_mask if isinstance(algorithm, (QLearning, JudgedQiRL)) else self.action_mask
        self._select_mask = select_mask.cpu().to(torch.uint8).contiguous()
        self._table_specs = specs(self.tables)
        self._table_ptrs = {name: (t.data_ptr(), t.shape, t.dtype) for name, t in self.tables.items()}
        self._checked_versions = {name: t._version for name, t in self.tables.items()}  # fresh: valid
        i64, f32, u8 = torch.int64, torch.float32, torch.uint8
        self.keys = {s: robot_keys(rng.stream_key(self.hp.seed, s), R).contiguous() for s in
                     (rng.STREAM_ACTION, rng.STREAM_TRANSITION, rng.STREAM_EXPLORE, rng.STREAM_EXPLORE_ACTION)}
        E = num_episodes
        z = lambda *shape, dtype=i64: torch.zeros(*shape, dtype=dtype)  # noqa: E731
        self.state = {
            "state": z(B), "next_state": z(B), "action": z(B), "reward": z(B, dtype=f32), "terminated": z(B, dtype=u8),
            "truncated": z(B, dtype=u8), "episode_steps": z(B), "episode_return": z(B, dtype=f32),
            "episode": z(L), "finished": z(L, dtype=u8), "steps": z(L, E), "returns": z(L, E, dtype=f32),
            "success": z(L, E, dtype=u8), "rec_terminated": z(L, E, dtype=u8), "status": z(L), "status_value": z(L),
        }
        self.n_step = check_n_step(n_step, self.tables, algorithm)
        if n_step > 1:
            self.state.update({f"pending_{k}": v for k, v in empty_pending(B, n_step).items()})
        self.counter = 0
        self._started = False
        self._failed = None
        self._build_kernel()

    # ------------------------------------------------------------------ checks
    def _check_discretizer(self, d) -> None:
        if not isinstance(d, RangeDiscretizer):
            raise TypeError(f"discretizer must be a qirl_envs.RangeDiscretizer, got {type(d).__name__}")
        core = self.core
        n = core.params.num_sensors if self.grid else core.num_pairs
        if d.num_ranges != n:
            raise ValueError(f"the discretizer reads {d.num_ranges} ranges but the env has {n} range columns")
        if n > _nav.MAX_SENSORS:
            raise ValueError(f"the fast path reads at most {_nav.MAX_SENSORS} ranges, the env has {n}")
        if d.bearing_sectors:
            if self.grid and core.params.task != "navigation":
                raise ValueError("bearing_sectors > 0 needs the goal bearing: the grid's 'navigation' task, not "
                                 f"{core.params.task!r}")
            cols = (n, n + 1) if self.grid else (core.obs_dim - 3, core.obs_dim - 2)
            if tuple(d.bearing_columns) != cols:
                raise ValueError(f"the discretizer reads the bearing from columns {tuple(d.bearing_columns)}, the env "
                                 f"writes cos b, sin b to columns {cols}")
        if d.distance_edges is not None:
            if self.grid and core.params.task != "navigation":
                raise ValueError("distance_edges need the goal distance: the grid's 'navigation' task, not "
                                 f"{core.params.task!r}")
            col = n + 2 if self.grid else core.obs_dim - 1
            if d.distance_column != col:
                raise ValueError(f"the discretizer reads the goal distance from column {d.distance_column}, the env "
                                 f"writes it to column {col}")

        if d.move_column is not None:
            if not self.grid or not core.params.last_move:
                raise ValueError("move_column needs the previous move in the observation: a grid env with "
                                 "GridParams(last_move=True)")
            if d.move_column != core.move_column or d.num_moves != core.num_actions:
                raise ValueError(f"the discretizer reads {d.num_moves} moves from column {d.move_column}, the env "
                                 f"writes {core.num_actions} moves to column {core.move_column}")
        if d.nearest_column is not None:
            if not self.grid or not core.params.nearest_flag:
                raise ValueError("nearest_column needs the nearest flag in the observation: a grid env with "
                                 "GridParams(nearest_flag=True)")
            if d.nearest_column != core.nearest_column:
                raise ValueError(f"the discretizer reads the nearest flag from column {d.nearest_column}, the env "
                                 f"writes it to column {core.nearest_column}")

    def _fixed_cell(self, cell, name):
        """The env's fixed start / goal cell (GridParams.start, .goal), a private int64 [2] copy the
        kernel reads, checked inside the map once more; None where it is sampled."""
        if cell is None:
            return None
        cell = cell.detach().cpu().to(torch.int64).clone()
        W, H = self.core.width, self.core.height
        if tuple(cell.shape) != (2,) or not (0 <= int(cell[0]) < W and 0 <= int(cell[1]) < H):
            raise ValueError(f"the env's fixed {name} {cell.tolist()} is not a cell of the {W} x {H} map")
        return cell

    def _build_kernel(self) -> None:
        core, d, hp, B, R = self.core, self.discretizer, self.hp, self.batch_size, self.robots_per_learner
        S, A = self.num_states, self.num_actions
        f32, f64, i64, u8 = torch.float32, torch.float64, torch.int64, torch.uint8
        c = lambda t, dtype: t.detach().cpu().to(dtype).contiguous()  # noqa: E731
        p = core.params
        scalars = dict(B=B, R=R, E=self.num_episodes, env=_nav.GRID if self.grid else _nav.CORRIDOR,
                       n_ranges=d.num_ranges, n_sectors=d.num_sectors, n_edges=d.edges.numel(),
                       bearing_sectors=d.bearing_sectors, range_states=d.range_states, max_steps=p.max_steps,
                       n_dist_edges=0 if d.distance_edges is None else d.distance_edges.numel(),
                       move_bins=d.move_bins, nearest_bins=d.nearest_bins,
                       step_reward=float(p.step_reward), goal_reward=float(p.goal_reward),
                       collision_reward=float(p.collision_reward),
                       shaping=float(p.shaping), shaping_gamma=float(p.shaping_gamma))
        tensors = dict(members=c(d.members, u8), edges=c(d.edges, f32), radix=c(d._radix, i64),
                       dist_edges=None if d.distance_edges is None else c(d.distance_edges, f32))
        if self.grid:
            scalars.update(task=0 if p.task == "navigation" else 1, M=core.num_maps, H=core.height, W=core.width,
                           n_path=core.paths.shape[1], n_free=core.free_cells.shape[1],
                           survive_reward=float(p.survive_reward), goal_radius_sq=float(p.goal_radius) ** 2,
                           min_goal_distance=float(p.min_goal_distance))
            if core.paths.shape[1] > _nav.MAX_PATH:
                raise ValueError(f"the fast path sweeps at most {_nav.MAX_PATH} cells per move, step_size gives "
                                 f"{core.paths.shape[1]}")
            tensors.update(cspace=c(core.cspace, u8), range_table=c(core.tables.permute(0, 2, 3, 1), f32), paths=c(core.paths, i64),
                           free_cells=c(core.free_cells, i64), free_counts=c(core.free_counts, i64),
                           fixed_start=self._fixed_cell(core.start, "start"), fixed_goal=self._fixed_cell(core.goal, "goal"))
            self.env_state = {"xy": torch.zeros(B, 2, dtype=i64), "goal": torch.zeros(B, 2, dtype=i64),
                              "map_id": torch.zeros(B, dtype=i64), "t": torch.zeros(B, dtype=i64)}
            if p.nearest_flag:  # the env tracks it whether the discretiser reads it or not
                self.env_state.update(best_d2=torch.zeros(B, dtype=i64), nearest=torch.zeros(B, dtype=u8))
            self._reset_u = torch.zeros(B, 17, dtype=f64)
            tensors.update(reset_u64=self._reset_u)
        else:
            if p.collision_substeps > _nav.MAX_SUBSTEPS:
                raise ValueError(f"the fast path checks at most {_nav.MAX_SUBSTEPS} collision substeps, got "
                                 f"{p.collision_substeps}")
            segs = core.segments  # float32 [n, 2, 2], the torch core's own values
            ax, ay = segs[:, 0, 0], segs[:, 0, 1]
            ex, ey = segs[:, 1, 0] - ax, segs[:, 1, 1] - ay
            inv = 1.0 / (ex * ex + ey * ey).clamp_min(1e-12)  # as sensors.point_segment_distance
            r = p.robot_radius
            x0, y0, x1, y1 = core.target_rect.unbind()
            P = core.num_pairs
            model = lambda m: (m.min_range, m.max_range, m.sigma_abs, m.sigma_rel, m.dropout)  # noqa: E731
            scalars.update(n_seg=segs.shape[0], P=P, n_sub=p.collision_substeps, dt=float(p.dt),
                           robot_radius=float(r), wheel_base=float(p.wheel_base), odometry_noise=float(p.odometry_noise),
                           ultrasonic=model(p.ultrasonic), infrared=model(p.infrared))
            tensors.update(seg=c(torch.stack([ax, ay, ex, ey, inv], -1), f32), commands=c(core.commands, f32),
                           sensor_angles=c(core.sensor_angles, f32),
                           target=c(torch.stack([x0 + r, x1 - r, y0 + r, y1 - r]), f32), goal_xy=c(core.goal_xy, f32),
                           start_pose=c(torch.tensor(core.plan.start, dtype=f32), f32),
                           start_jitter=c(torch.tensor(p.start_jitter, dtype=f32), f32))
            self.env_state = {"pose": torch.zeros(B, 3, dtype=f32), "odom": torch.zeros(B, 3, dtype=f32),
                              "t": torch.zeros(B, dtype=i64)}
            self._reset_u = torch.zeros(B, 3, dtype=f32)
            self._noise = torch.zeros(4, B, P, dtype=f32)
            self._odom_noise = torch.zeros(B, 2, dtype=f32) if p.odometry_noise > 0 else None
            tensors.update(reset_u32=self._reset_u, noise=self._noise, odom_noise=self._odom_noise)
        tensors.update(self.env_state)
        st = self.state
        tensors.update(state=st["state"], next_state=st["next_state"], action=st["action"], reward=st["reward"], terminated=st["terminated"],
                       truncated=st["truncated"], episode_steps=st["episode_steps"], episode_return=st["episode_return"],
                       episode=st["episode"], finished=st["finished"], rec_steps=st["steps"], rec_returns=st["returns"],
                       rec_success=st["success"], rec_terminated=st["rec_terminated"], status=st["status"],
                       status_value=st["status_value"], pending_state=st.get("pending_state"),
                       pending_action=st.get("pending_action"), pending_reward=st.get("pending_reward"),
                       pending_count=st.get("pending_count"))
        scalars.update(n_step=self.n_step)
        # the kernel's own copies (set_hyperparameters writes into them; a caller's tensors stay theirs)
        self._hp_job = {name: c(getattr(hp, name), f64).clone() for name in _HP_JOB_FIELDS}
        job_tensors = dict(self._hp_job)
        job_tensors.update(key_action=self.keys[rng.STREAM_ACTION], key_transition=self.keys[rng.STREAM_TRANSITION],
                           key_explore=self.keys[rng.STREAM_EXPLORE],
                           key_explore_action=self.keys[rng.STREAM_EXPLORE_ACTION], action_mask=self._select_mask)
        tb = self.tables
        if "amplitudes" in tb:
            job_tensors["amp"] = torch.view_as_real(tb["amplitudes"])
        for name in ("values", "q"):
            if name in tb:
                job_tensors[name] = tb[name]
        sizes = dict(S=S, A=A, K=1, E=self.num_episodes, max_episode_steps=1)
        self._kernel = _nav.NavKernel(self.algorithm, hp, sizes, job_tensors, scalars, tensors)

    def set_hyperparameters(self, hparams: Hyperparameters) -> None:
        """Give the learners new hyperparameters between steps: a step-size schedule (eta 0.1, then
        0.01) or an exploration decay. ``eta``, ``gamma``, ``k``, ``epsilon`` and ``temperature`` may
        change, per learner; ``seed`` (it keys the random streams) and the phases ``phi1``, ``phi2``
        (the kernel picks its phase path when it is built) may not: ``ValueError`` naming the field.
        The next step reads the new values. A checkpoint saves them, so a resume needs a runner
        that has been given the same ones (set them before :meth:`load_state_dict`)."""
        if not isinstance(hparams, Hyperparameters):
            raise TypeError(f"hparams must be Hyperparameters, got {type(hparams).__name__}")
        if hparams.batch_size != self.num_learners:
            raise ValueError(f"hparams has {hparams.batch_size} learners, this runner {self.num_learners}")
        hp = hparams.to("cpu")
        for name in ("seed", "phi1", "phi2"):
            if not torch.equal(getattr(hp, name).to(getattr(self.hp, name).dtype), getattr(self.hp, name)):
                raise ValueError(f"set_hyperparameters cannot change {name!r} (from {getattr(self.hp, name).tolist()} "
                                 f"to {getattr(hp, name).tolist()}); build a new runner for that")
        for name, t in self._hp_job.items():
            t.copy_(getattr(hp, name).to(t.dtype))
        self.hp = hp

    # ------------------------------------------------------------------ stepping
    def _draw_noise(self, reset: bool) -> None:
        """The corridor's sensor (and odometry) noise of one step or reset, in Corridor's order."""
        g = self.env.generator
        if not reset and self._odom_noise is not None:
            torch.randn(self._odom_noise.shape, generator=g, out=self._odom_noise)
        for i in range(4):  # ultrasonic normal, uniform; infrared normal, uniform
            (torch.randn if i % 2 == 0 else torch.rand)(self._noise.shape[1:], generator=g, out=self._noise[i])

    def _start(self) -> None:
        """The env's full reset (in torch, the core's own function, the env's generator) -> robot states."""
        B = self.batch_size
        state, obs = self.core.reset(B, self.env.generator)
        for name, t in self.env_state.items():
            t.copy_(getattr(state, name))
        self.state["state"].copy_(self.discretizer(obs))
        if self.grid:  # what the kernel indexes with: map ids and cells (the env's own checks, once more)
            M, W, H = self.core.num_maps, self.core.width, self.core.height
            m = self.env_state["map_id"]
            if bool(((m < 0) | (m >= M)).any()):
                raise ValueError(f"the env's map_id values must lie in [0, {M}), got {m.tolist()}")
            for name in ("xy", "goal"):
                xy = self.env_state[name]
                out = (xy[:, 0] < 0) | (xy[:, 0] >= W) | (xy[:, 1] < 0) | (xy[:, 1] >= H)
                if bool(out.any()):
                    raise ValueError(f"the env's {name} {xy[out][0].tolist()} is outside the {W} x {H} map")
        self._started = True

    def _step(self, keep: dict | None = None) -> None:
        """One lockstep step; ``keep["next"]`` gets the next states before the resets."""
        if self._failed is not None:
            raise RuntimeError(f"this NavRunner stopped on an error and cannot go on: {self._failed}")
        if self.counter >= 2**32:
            raise ValueError(f"the step counter {self.counter} has reached 2^32 (rng.uniform's counter range)")
        if not self._started:
            self._start()
        if not self.grid:
            self._draw_noise(reset=False)
        n_done = self._kernel.step(self.counter)
        if n_done < 0:
            self._raise_failure()
        if n_done:
            if keep is not None:
                keep["next"] = self.state["state"].clone()
            g = self.env.generator
            if self.grid:
                torch.rand(self._reset_u.shape, generator=g, dtype=torch.float64, out=self._reset_u)
            else:
                torch.rand(self._reset_u.shape, generator=g, out=self._reset_u)
                self._draw_noise(reset=True)
            self._kernel.reset()
        self.counter += 1

    def _raise_failure(self) -> None:
        status = self.state["status"]
        failed = status.nonzero().flatten()
        b = int(failed[0])
        name, text = native._error(self._kernel.lib, int(status[b]))
        more = f"; {len(failed) - 1} more learners failed" if len(failed) > 1 else ""
        self._failed = f"the navigation kernel stopped learner {b}: {text} ({name}: value {int(self.state['status_value'][b])}){more}"
        raise ValueError(self._failed)

    def step(self) -> dict:
        """One lockstep step (as :meth:`EnvRunner.step`); returns ``state``, ``action``, ``reward``,
        ``terminated``, ``truncated``, ``next_state`` (before resets) ``[B]`` and ``active`` ``[L]``."""
        st = self.state
        active = st["finished"] == 0
        if not self._started:
            self._start()
        before, keep = st["state"].clone(), {}
        self._step(keep)
        return {"state": before, "action": st["action"].clone(), "reward": st["reward"].clone(),
                "terminated": st["terminated"].bool(), "truncated": st["truncated"].bool(),
                "next_state": keep.get("next", st["state"].clone()), "active": active}

    def _check_tables(self) -> None:
        """The tables the kernel writes: the very tensors it points at (same storage, contiguous) and,
        unless unchanged by torch since the last check (version counters; the kernel's own writes
        do not count), finite and normalised."""
        for name, t in self.tables.items():
            if self._table_ptrs.get(name) != (t.data_ptr(), t.shape, t.dtype) or not t.is_contiguous():
                raise ValueError(f"table {name!r} was replaced or reshaped; the kernel writes the runner's own "
                                 "tables in place (modify them in place, e.g. with copy_)")
        versions = {name: t._version for name, t in self.tables.items()}
        if versions != self._checked_versions:
            check_tables(self.tables, self._table_specs, self.action_mask, "NavRunner.tables")
            self._checked_versions = versions

    def run(self, max_steps: int | None = None, check_every: int = 64, checkpoint_path: str | None = None,
            checkpoint_every: int = 100_000) -> RunnerResult:
        """Step until every learner has finished its episodes (or ``max_steps`` more steps); the
        stopping check runs every ``check_every`` steps, as :meth:`EnvRunner.run`.

        With ``checkpoint_path``, :meth:`save_checkpoint` writes the whole runner there every
        ``checkpoint_every`` steps and at the end; a runner built the same way that
        :meth:`load_checkpoint`-s it goes on exactly as this one would have."""
        check_count(check_every, "check_every")
        check_count(checkpoint_every, "checkpoint_every")
        if max_steps is not None:
            check_count(max_steps, "max_steps", 0)
        self._check_tables()
        start = self.counter
        finished = self.state["finished"]
        while max_steps is None or self.counter - start < max_steps:
            if (self.counter - start) % check_every == 0 and bool(finished.all()):
                break
            self._step()
            if checkpoint_path is not None and (self.counter - start) % checkpoint_every == 0:
                self.save_checkpoint(checkpoint_path)
        if checkpoint_path is not None:
            self.save_checkpoint(checkpoint_path)
        return self.result()

    def result(self) -> RunnerResult:
        """Records ``[L, E]`` and tables, as :meth:`EnvRunner.result`."""
        st = self.state
        return RunnerResult(steps=st["steps"], returns=st["returns"], success=st["success"].bool(),
                            terminated=st["rec_terminated"].bool(), tables=self.tables,
                            episodes_done=st["episode"].clamp_max(self.num_episodes), total_steps=self.counter)

    def greedy_actions(self) -> torch.Tensor:
        """Each learner's greedy (QiRL: most probable) action in every state, int64 ``[L, S]``."""
        return self.algorithm.greedy_actions(self.tables, self.hp)

    # ------------------------------------------------------------------ checkpoints
    @functools.cached_property
    def _world_digest(self) -> str:
        """SHA-1 of the maps (grid) or the floor plan (corridor): fixed after construction, so hashed once."""
        digest = hashlib.sha1()
        for t in (self.core.grids,) if self.grid else (self.core.segments, self.core.target_rect):
            digest.update(t.detach().cpu().contiguous().numpy().tobytes())
        return digest.hexdigest()

    def _setup(self) -> dict:
        """What a checkpoint must have been written with: the algorithm (its repr: configuration
        and options), the env kind, parameters and maps (a digest), the discretiser, the sizes (ints and strings, so ``weights_only`` loads it)."""
        d = self.discretizer
        disc = (f"sectors={d.members.int().tolist()} edges={d.edges.tolist()} bearing_sectors={d.bearing_sectors} "
                f"bearing_columns={list(d.bearing_columns)} distance_edges="
                f"{None if d.distance_edges is None else d.distance_edges.tolist()} distance_column={d.distance_column} "
                f"move_column={d.move_column} num_moves={d.num_moves}"
                + ("" if d.nearest_column is None else f" nearest_column={d.nearest_column}"))
        extra = {} if self.n_step == 1 else {"n_step": self.n_step}  # one-step checkpoints as before
        return {"algorithm": algorithm_fingerprint(self.algorithm), "env": type(self.core).__name__,
                "params": repr(self.core.params),
                "world": self._world_digest,
                "discretizer": disc, "batch_size": self.batch_size, "robots_per_learner": self.robots_per_learner,
                "num_states": self.num_states, "num_actions": self.num_actions, "num_episodes": self.num_episodes, **extra}

    def state_dict(self) -> dict:
        """Everything an exact resume needs: tables, the robots' and learners' state and records
        (``state``), the robots' poses (``env_state``), the step counter and the env generator's
        state (the corridor's noise and every reset are drawn from it). Plain tensors, ints and
        strings: ``torch.load(weights_only=True)`` reads it."""
        return {"version": CHECKPOINT_VERSION, "kind": "NavRunner", "algorithm": self.algorithm.name,
                "setup": self._setup(), "counter": self.counter, "started": self._started,
                "tables": dict(self.tables), "state": dict(self.state), "env_state": dict(self.env_state),
                "generator": self.env.generator.get_state(), "hparams": self.hp.state_dict()}

    def load_state_dict(self, sd: dict) -> None:
        """Restore a :meth:`state_dict` of a runner built the same way (same env, parameters,
        discretiser, algorithm, hyperparameters, sizes); the env's generator is set to the saved
        state. All or nothing: everything the kernel indexes with or reads (states, actions, map
        ids, cells, poses, counters, tables) is checked on copies before anything is assigned.
        Raises :class:`~qirl_torch.checkpoint_io.CheckpointError` (a ``ValueError``) for another
        kind or set-up, ``ValueError``/``TypeError`` naming the bad entry and value otherwise."""
        what = "checkpoint"
        if not isinstance(sd, dict):
            raise CheckpointError(f"a NavRunner checkpoint must be a dict, got {type(sd).__name__}")
        if sd.get("version") != CHECKPOINT_VERSION or sd.get("kind") != "NavRunner":
            raise CheckpointError(f"checkpoint version {sd.get('version')!r}, kind {sd.get('kind')!r} is not a "
                                  f"NavRunner checkpoint of version {CHECKPOINT_VERSION}")
        if require(sd, "algorithm", str, what) != self.algorithm.name:
            raise CheckpointError(f"checkpoint is for algorithm {sd['algorithm']!r}, this runner runs {self.algorithm.name!r}")
        setup, mine = require(sd, "setup", dict, what), self._setup()
        for key, value in mine.items():
            if setup.get(key) != value:
                raise CheckpointError(f"checkpoint setup {key!r} is {setup.get(key)!r}, this runner's is {value!r}")
        for key in setup.keys() - mine.keys():  # e.g. n_step, which a one-step runner's setup does not name
            raise CheckpointError(f"checkpoint setup {key!r} is {setup[key]!r}, this runner has none")
        require_same_hparams(sd, self.hp, what, "runner")
        counter = require(sd, "counter", int, what)
        if not 0 <= counter < 2**32:
            raise ValueError(f"{what}['counter'] must lie in [0, 2^32), got {counter}")
        started = require(sd, "started", bool, what)
        gen_state = require(sd, "generator", torch.Tensor, what)
        try:  # a throwaway generator tells whether the state is one
            torch.Generator(device=self.env.generator.device).set_state(gen_state.clone())
        except (RuntimeError, TypeError, ValueError) as exc:
            raise ValueError(f"{what}['generator'] is not a torch.Generator state ({exc})") from None
        copies = {group: tensor_copies(sd, group, "cpu", what) for group in ("tables", "state", "env_state")}
        check_tables(copies["tables"], self._table_specs, self.action_mask, f"{what}.tables")
        check_finite_result(copies["tables"], f"{what}.tables")
        self._check_state(copies["state"], f"{what}.state")
        self._check_env_state(copies["env_state"], f"{what}.env_state", started)
        for group, target in (("tables", self.tables), ("state", self.state), ("env_state", self.env_state)):
            for key, value in copies[group].items():
                target[key].copy_(value)  # in place: the kernel points at these tensors
        self.env.generator.set_state(gen_state.clone())
        self.counter, self._started, self._failed = counter, started, None

    def _check_state(self, st: dict, where: str) -> None:
        _check_layout(st, specs(self.state), where)
        S, A, E, R = self.num_states, self.num_actions, self.num_episodes, self.robots_per_learner
        limit = self.core.params.max_steps
        bounds = [("state", S - 1), ("next_state", S - 1), ("action", A - 1), ("episode_steps", limit),
                  ("episode", E + R - 1), ("steps", limit)]
        if self.n_step > 1:  # what the kernel indexes with: the pending transitions' states, actions, counts
            bounds += [("pending_state", S - 1), ("pending_action", A - 1), ("pending_count", self.n_step - 1)]
        for key, hi in bounds:
            _check_interval(st[key], f"{where}[{key!r}]", 0, hi)
        for key in ("terminated", "truncated", "finished", "success", "rec_terminated"):
            _check_interval(st[key], f"{where}[{key!r}]", 0, 1)
        for key in ("reward", "episode_return", "returns") + (("pending_reward",) if self.n_step > 1 else ()):
            _check_finite(st[key], f"{where}[{key!r}]")
        _check_interval(st["status"], f"{where}['status'] (a runner that stopped on an error)", 0, 0)
        wrong = (st["finished"] == 1) != (st["episode"] >= E)
        if bool(wrong.any()):
            l = int(wrong.nonzero()[0])
            raise ValueError(f"{where}['finished'] of learner {l} is {int(st['finished'][l])} with "
                             f"{int(st['episode'][l])} of {E} episodes done")

    def _check_env_state(self, es: dict, where: str, started: bool) -> None:
        """The robots' poses, which the kernel indexes with (before the first step, only the
        layout: the first step resets every robot)."""
        _check_layout(es, specs(self.env_state), where)
        if not started:
            return
        _check_interval(es["t"], f"{where}['t']", 0, self.core.params.max_steps)
        if self.grid:
            _check_interval(es["map_id"], f"{where}['map_id']", 0, self.core.num_maps - 1)
            B, m = self.batch_size, es["map_id"]
            self.core._check_cells(es["xy"], f"{where}['xy']", B, m, free=True)
            self.core._check_cells(es["goal"], f"{where}['goal']", B, m, free=False)
            if "best_d2" in es:  # read in comparisons only; checked all the same
                _check_interval(es["best_d2"], f"{where}['best_d2']", 0, self.core.width ** 2 + self.core.height ** 2)
                _check_interval(es["nearest"], f"{where}['nearest']", 0, 1)
        else:
            for key in ("pose", "odom"):
                _check_finite(es[key], f"{where}[{key!r}]")

    def save_checkpoint(self, path: str) -> None:
        """Write :meth:`state_dict` to ``path`` atomically and durably
        (:func:`qirl_torch.checkpoint_io.write_checkpoint`)."""
        write_checkpoint(self.state_dict(), path)

    def load_checkpoint(self, path: str) -> None:
        """Resume from :meth:`save_checkpoint`'s file (``weights_only=True``; see :meth:`load_state_dict`)."""
        self.load_state_dict(read_checkpoint(path, map_location="cpu", kind="NavRunner"))


__all__ = ["NavRunner", "robot_keys"]
