"""ctypes binding of the navigation kernel (``nav_kernel.c``, compiled into the native library).

:class:`NavKernel` points a ``Job`` (the learners, as :mod:`qirl_torch.backends.native` builds
it) and a ``NavJob`` (the env, the discretiser, the robots and the records) at the tensors of a
:class:`qirl_torch.nav_runner.NavRunner`, and calls ``qirl_nav_step`` / ``qirl_nav_reset`` on
chunks of learners / robots on the native backend's thread pool (``ctypes`` releases the GIL).
The tensors are used in place; the runner owns them and checks them (nav_runner.py).
"""

from __future__ import annotations

import ctypes
import math
import threading

import torch

from . import native
from .native import _Job, _f64, _i64, _ptr

#: env kinds of nav_kernel.c
GRID, CORRIDOR = 0, 1
#: the kernel's fixed-size buffers
MAX_SENSORS, MAX_PATH, MAX_SUBSTEPS, MAX_N_STEP = 64, 64, 64, 256


class _NavJob(ctypes.Structure):
    """Mirror of ``NavJob`` in nav_kernel.c, checked field by field at first use."""

    _fields_ = ([(n, _i64) for n in ("B", "R", "E", "env", "n_ranges", "n_sectors")] + [("members", _ptr)]
                + [("n_edges", _i64), ("edges", _ptr), ("radix", _ptr), ("bearing_sectors", _i64),
                   ("range_states", _i64), ("n_dist_edges", _i64), ("dist_edges", _ptr), ("move_bins", _i64),
                   ("nearest_bins", _i64), ("max_steps", _i64)]
                + [(n, _f64) for n in ("step_reward", "goal_reward", "collision_reward", "survive_reward", "shaping",
                                       "shaping_gamma")]
                + [(n, _i64) for n in ("task", "M", "H", "W", "n_path", "n_free")]
                + [(n, _ptr) for n in ("cspace", "range_table", "paths", "free_cells", "free_counts")]
                + [(n, _f64) for n in ("goal_radius_sq", "min_goal_distance")]
                + [(n, _ptr) for n in ("fixed_start", "fixed_goal")]
                + [(n, _ptr) for n in ("xy", "goal", "map_id", "best_d2", "nearest")]
                + [("n_seg", _i64), ("seg", _ptr), ("commands", _ptr), ("P", _i64), ("sensor_angles", _ptr),
                   ("n_sub", _i64)]
                + [(n, _f64) for n in ("dt", "robot_radius", "wheel_base", "odometry_noise")]
                + [(n, _ptr) for n in ("target", "goal_xy", "start_pose", "start_jitter")]
                + [("ultrasonic", _f64 * 5), ("infrared", _f64 * 5)]
                + [(n, _ptr) for n in ("pose", "odom", "t", "reset_u64", "reset_u32", "noise", "odom_noise",
                                       "state", "next_state", "action", "reward", "terminated", "truncated", "episode_steps",
                                       "episode_return", "episode", "finished", "rec_steps", "rec_returns",
                                       "rec_success", "rec_terminated")]
                + [("n_step", _i64)] + [(n, _ptr) for n in ("pending_state", "pending_action", "pending_reward",
                                                              "pending_count")]
                + [("counter", _i64), ("status", _ptr), ("status_value", _ptr)])


_checked = None
_check_lock = threading.Lock()


def library():
    """The native library with the navigation entry points declared and ``NavJob`` checked
    (``RuntimeError`` when the kernel cannot be built or its layout does not match)."""
    global _checked
    lib = native.library()
    with _check_lock:
        if _checked is not lib:
            try:
                native._check_layout(lib, _NavJob, "qirl_nav_job", "nav_kernel.c's NavJob",
                                     "qirl_torch.backends.nav._NavJob")
            except native._BadLibrary as exc:
                raise RuntimeError(str(exc)) from None
            lib.qirl_nav_step.argtypes = [ctypes.POINTER(_Job), ctypes.POINTER(_NavJob), _i64, _i64]
            lib.qirl_nav_step.restype = _i64
            lib.qirl_nav_reset.argtypes = [ctypes.POINTER(_NavJob), _i64, _i64]
            lib.qirl_nav_reset.restype = None
            _checked = lib
    return lib


def _chunks(n: int) -> int:
    """Items per task: an equal share per torch thread (the per-step work is balanced)."""
    return max(1, math.ceil(n / max(1, torch.get_num_threads())))


class NavKernel:
    """The two structs of a :class:`~qirl_torch.nav_runner.NavRunner` and the calls on them.

    ``tensors``: name -> tensor for every pointer field of ``NavJob`` the env kind reads (each
    contiguous, on the CPU, of the dtype the kernel reads: the runner builds them so); ``scalars``:
    name -> number for its other fields; ``job_tensors``: the learners' ``Job`` pointers
    (tables, hyperparameters [L], stream keys [B], action mask [S, A])."""

    def __init__(self, algorithm, hp, job_sizes: dict, job_tensors: dict, scalars: dict, tensors: dict):
        self.lib = library()
        self._keep = []
        job = _Job()
        for name, value in job_sizes.items():
            setattr(job, name, value)
        native.set_algorithm(job, algorithm, hp)
        for name, t in job_tensors.items():
            setattr(job, name, self._ptr(t))
        nav = _NavJob()
        for name, value in scalars.items():
            if isinstance(value, (tuple, list)):
                getattr(nav, name)[:] = value
            else:
                setattr(nav, name, value)
        for name, t in tensors.items():
            setattr(nav, name, self._ptr(t))
        self.job, self.nav = job, nav
        self.B = scalars["B"]
        self.L = self.B // scalars["R"]
        self._job_ref, self._nav_ref = ctypes.byref(job), ctypes.byref(nav)

    def _ptr(self, t: torch.Tensor) -> int:
        if t is None:
            return None
        if t.device.type != "cpu" or not t.is_contiguous():
            raise ValueError("the navigation kernel reads contiguous CPU tensors")
        self._keep.append(t)
        return t.data_ptr()

    def step(self, counter: int) -> int:
        """One lockstep step of every learner; the number of robots whose episode ended, or -1
        when a learner failed (its status says why)."""
        self.nav.counter = counter
        lib, job, nav = self.lib, self._job_ref, self._nav_ref
        out = native._parallel(lambda lo, hi: lib.qirl_nav_step(job, nav, lo, hi), self.L, _chunks(self.L))
        return -1 if any(n < 0 for n in out) else sum(out)

    def reset(self) -> None:
        """Reset the robots whose episode ended in the last step."""
        lib, nav = self.lib, self._nav_ref
        native._parallel(lambda lo, hi: lib.qirl_nav_reset(nav, lo, hi), self.B, _chunks(self.B))
