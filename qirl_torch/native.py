"""The ``"native"`` backend of :class:`~qirl_torch.learner.TabularLearner`: whole learners in C.

The batched backends step all B learners in lockstep, one tensor operation over the batch at a
time. On a CPU that costs a dispatch per operation per step and, in a study whose learners need
very different numbers of steps, keeps every batch slot busy until the slowest learner is done
(the Fig. 4 study: 95 % idle slots, docs/benchmarks.md). The learners are independent, so this
backend runs them learner-major instead: ``native_kernel.c`` takes learner b and runs its own
steps until it has finished (or ``max_steps``), with its tables in the L1 cache, then the next;
chunks of learners go to a thread pool (``ctypes`` releases the GIL), one thread per torch thread.

The arithmetic is the readable path's (see the C file's header), so it agrees with
``backend="readable"`` to float rounding per step (tests/test_native.py checks tables to 1e-6
and records exactly on short runs), like ``"compiled"``; ``"fused"`` stays the bit-exact fast
path. Like every backend, learner b's result does not depend on the batch it runs in.

Supported (:func:`supports`): QiRL with :class:`~qirl_torch.schedules.PaperSchedule` or
:class:`~qirl_torch.schedules.TruncatedSchedule`, wrapped in any of :class:`GroverCap` and
:class:`MaxClamp`, any per-learner phases; ``configs.MatchedQiRL`` with the fused step's schedules
(all named configurations); TDControl and QLearning (epsilon-greedy or Boltzmann). Tables of the
default dtypes (complex64 amplitudes, float32 values and Q) on the CPU, at most 64 actions and
outcomes. Anything else runs on the other backends.

The C file is compiled once per source version and CPU with the system C compiler (``cc``, as
Inductor needs one; flags in :func:`_flags`) into ``$QIRL_NATIVE_CACHE`` (default
``~/.cache/qirl_torch``); about a second.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import platform
import shutil
import subprocess
import tempfile
import threading
from concurrent.futures import ThreadPoolExecutor

import torch

from .baselines import QLearning, TDControl
from . import rng
from .fast import is_matched
from .fast import supports as fast_supports
from .phase_matching import DEFAULT_MAX_ITERATIONS, SignedTargetSchedule
from .qirl import QiRL
from .schedules import GroverCap, MaxClamp, PaperSchedule, TruncatedSchedule

SOURCE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "native_kernel.c")
MAX_ACTIONS = 64
MAX_WRAPPERS = 4
#: Learners per task of the thread pool (small enough to balance learners of very different lengths).
CHUNK = 32

_ALG = {"qirl": 0, "matched": 1, "td": 2, "q": 3}
_i64, _f64, _ptr = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p


class _Job(ctypes.Structure):
    """Mirror of ``Job`` in native_kernel.c (same order, same types)."""

    _fields_ = ([(n, _i64) for n in ("S", "A", "K", "E", "max_episode_steps")]
                + [(n, _ptr) for n in ("next_state", "probs", "reward", "action_mask", "terminal", "goal")]
                + [(n, _i64) for n in ("algorithm", "selection", "schedule", "n_wrappers")]
                + [("wrapper_kind", _i64 * MAX_WRAPPERS), ("wrapper_arg", _i64 * MAX_WRAPPERS)]
                + [(n, _i64) for n in ("phases_pi", "target_kind", "shrink", "max_iterations", "has_stop")]
                + [(n, _f64) for n in ("kappa_up", "kappa_down", "stop_tolerance")]
                + [(n, _ptr) for n in ("eta", "gamma", "k", "phi1", "phi2", "epsilon", "temperature", "start_state",
                                       "key_action", "key_transition", "key_explore", "key_explore_action",
                                       "amp", "values", "q", "obs", "episode", "episode_steps", "converged_episode",
                                       "episode_return", "episode_max_dv", "finished", "rec_steps", "rec_returns",
                                       "rec_success")]
                + [("counter0", _i64), ("max_steps", _i64), ("steps_taken", _ptr)])


_lib = None
_lib_error: str | None = None
_lock = threading.Lock()


def _compiler() -> str | None:
    return next((c for c in (os.environ.get("CC"), "cc", "gcc", "clang") if c and shutil.which(c)), None)


def _cpu_fingerprint() -> bytes:
    """The CPU model and feature flags (Linux), so a cache shared by different machines never hands
    one a library built with another's ``-march=native``."""
    try:
        with open("/proc/cpuinfo", "rb") as fh:
            lines = [ln for ln in fh.read().splitlines() if ln.startswith((b"model name", b"flags"))]
        return b"\n".join(sorted(set(lines)))
    except OSError:
        return platform.machine().encode()


def _flags() -> list[str]:
    """-ffp-contract=off: no fused multiply-adds (the readable path rounds every product);
    -fopenmp-simd: the ``#pragma omp simd`` loops of the blocked amplify, no OpenMP runtime;
    -march=native on Linux x86-64 (the cache key includes the CPU, see :func:`_cpu_fingerprint`)."""
    flags = ["-O3", "-fPIC", "-shared", "-ffp-contract=off", "-fno-math-errno", "-fopenmp-simd"]
    if platform.system() == "Linux" and platform.machine() in ("x86_64", "AMD64"):
        flags.append("-march=native")
    return flags


def library():
    """The compiled kernel (``ctypes.CDLL``), building it on first use; raises ``RuntimeError``
    with the compiler's message when it cannot be built."""
    global _lib, _lib_error
    with _lock:
        if _lib is not None:
            return _lib
        if _lib_error is not None:
            raise RuntimeError(_lib_error)
        flags = _flags()
        with open(SOURCE, "rb") as fh:
            digest = hashlib.sha256(fh.read() + " ".join(flags).encode() + _cpu_fingerprint()).hexdigest()[:16]
        cache = os.environ.get("QIRL_NATIVE_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "qirl_torch"))
        path = os.path.join(cache, f"qirl_native_{digest}.so")
        if not os.path.exists(path):
            cc = _compiler()
            if cc is None:
                _lib_error = "no C compiler (cc, gcc or clang) found for the native backend"
                raise RuntimeError(_lib_error)
            cmd = [cc, *flags, SOURCE, "-o", "<tmp>", "-lm"]
            try:
                os.makedirs(cache, exist_ok=True)
                fd, tmp = tempfile.mkstemp(suffix=".so", dir=cache)
                os.close(fd)
                cmd[-2] = tmp
                done = subprocess.run(cmd, capture_output=True, text=True)
                if done.returncode != 0:
                    os.unlink(tmp)
                    _lib_error = f"building the native backend failed ({' '.join(cmd)}):\n{done.stderr}"
                    raise RuntimeError(_lib_error)
                os.replace(tmp, path)  # atomic: concurrent builders each write their own file
            except OSError as exc:  # e.g. a read-only cache folder: set QIRL_NATIVE_CACHE
                _lib_error = f"building the native backend in {cache!r} failed: {exc}"
                raise RuntimeError(_lib_error) from exc
        lib = ctypes.CDLL(path)
        lib.qirl_native_run.argtypes = [ctypes.POINTER(_Job), _i64, _i64]
        lib.qirl_native_run.restype = None
        lib.qirl_native_job_size.restype = _i64
        lib.qirl_native_amplify.argtypes = [_ptr, _ptr, _ptr, _ptr, _i64, _i64, _ptr, _ptr, _i64, _i64]
        lib.qirl_native_amplify.restype = None
        if lib.qirl_native_job_size() != ctypes.sizeof(_Job):
            _lib_error = "native_kernel.c's Job does not match qirl_torch.native._Job"
            raise RuntimeError(_lib_error)
        _lib = lib
        return lib


def available() -> bool:
    """Whether the kernel can be built and loaded here."""
    try:
        library()
        return True
    except RuntimeError:
        return False


def _schedule_code(schedule) -> tuple[int, list] | None:
    """(base kind, wrappers innermost first as (kind, arg)) or None when not supported."""
    wrappers = []
    while type(schedule) in (GroverCap, MaxClamp):
        wrappers.append((0, 0) if type(schedule) is GroverCap else (1, schedule.max_iterations))
        schedule = schedule.inner
    if type(schedule) not in (PaperSchedule, TruncatedSchedule) or len(wrappers) > MAX_WRAPPERS:
        return None
    return (0 if type(schedule) is PaperSchedule else 1), wrappers[::-1]


def supports(algorithm) -> bool:
    """Whether the native kernel knows ``algorithm``: what the fused step knows
    (:func:`qirl_torch.fast.supports`), QiRL with complex64 tables, and for the paper's rule a
    schedule built from the Paper/Truncated schedules, GroverCap and MaxClamp."""
    if not fast_supports(algorithm):
        return False
    if isinstance(algorithm, QiRL):  # MatchedQiRL included
        return algorithm.dtype == torch.complex64 and (is_matched(algorithm) or _schedule_code(algorithm.schedule) is not None)
    return True


def supports_learner(learner) -> bool:
    """:func:`supports` for the algorithm, and the learner's tensors are ones the kernel reads:
    CPU, default dtypes, at most 64 actions and outcomes."""
    mdp = learner.mdp
    if not supports(learner.algorithm) or mdp.device.type != "cpu":
        return False
    if mdp.num_actions > MAX_ACTIONS or mdp.num_outcomes > MAX_ACTIONS:
        return False
    if mdp.probs.dtype != torch.float32 or mdp.reward.dtype != torch.float32:
        return False
    alg = learner.algorithm
    if isinstance(alg, TDControl) and alg.mdp is not mdp:  # its lookahead model must be the env itself
        fields = ("next_state", "probs", "reward", "action_mask", "terminal")
        if not all(torch.equal(getattr(alg.mdp, f).cpu(), getattr(mdp, f)) for f in fields):
            return False
    if isinstance(alg, QLearning) and alg.action_mask.shape != mdp.action_mask.shape:
        return False
    return all(t.dtype in (torch.float32, torch.complex64) for t in learner.tables.values())


def _c(t: torch.Tensor, dtype) -> torch.Tensor:
    return t.to(dtype).contiguous()


class NativeRunner:
    """Runs a :class:`~qirl_torch.learner.TabularLearner`'s learners with the C kernel.

    ``NativeRunner(learner)``; ``runner.run(max_steps)`` advances every unfinished learner by up to
    ``max_steps`` of its own steps (None: until it has finished), in place, and returns the number
    of steps the busiest learner took (the lockstep loop's length)."""

    def __init__(self, learner):
        if not supports_learner(learner):
            raise TypeError(f"the native backend does not support this learner ({learner.algorithm!r})")
        self.learner = learner
        self.lib = library()
        alg, mdp, hp = learner.algorithm, learner.mdp, learner.hp
        self._keep = []  # tensors the job points into
        job = _Job()
        job.S, job.A, job.K = mdp.num_states, mdp.num_actions, mdp.num_outcomes
        job.E, job.max_episode_steps = learner.num_episodes, learner.max_episode_steps
        # the baselines select over their own action sets (QLearning's mask, TDControl's model)
        select_mask = alg.action_mask if isinstance(alg, QLearning) else mdp.action_mask
        for name, t, dtype in (("next_state", mdp.next_state, torch.int64), ("probs", mdp.probs, torch.float32),
                               ("reward", mdp.reward, torch.float32), ("action_mask", select_mask, torch.uint8),
                               ("terminal", mdp.terminal, torch.uint8), ("goal", learner.goal_states, torch.uint8)):
            setattr(job, name, self._ptr(_c(t, dtype)))
        if is_matched(alg):
            job.algorithm = _ALG["matched"]
            ts = alg.target_schedule
            signed = isinstance(ts, SignedTargetSchedule)
            job.target_kind = int(signed)
            job.kappa_up = (ts.up if signed else ts).kappa_max
            job.kappa_down = ts.down.kappa_max if signed else 0.0
            job.shrink, job.max_iterations = int(alg.shrink), DEFAULT_MAX_ITERATIONS
        elif isinstance(alg, QiRL):
            job.algorithm = _ALG["qirl"]
            base, wrappers = _schedule_code(alg.schedule)
            job.schedule, job.n_wrappers = base, len(wrappers)
            for i, (kind, arg) in enumerate(wrappers):
                job.wrapper_kind[i], job.wrapper_arg[i] = kind, arg
            job.phases_pi = int(bool(((hp.phi1 == math.pi) & (hp.phi2 == math.pi)).all()))
        else:
            job.algorithm = _ALG["td" if isinstance(alg, TDControl) else "q"]
            job.selection = 0 if alg.selection == "epsilon_greedy" else 1
        job.has_stop = int(learner.stop_tolerance is not None)
        job.stop_tolerance = float(learner.stop_tolerance or 0.0)
        for name in ("eta", "gamma", "k", "phi1", "phi2", "epsilon", "temperature"):
            setattr(job, name, self._ptr(_c(getattr(hp, name), torch.float64)))
        job.start_state = self._ptr(_c(hp.start_state, torch.int64))
        for name, stream in (("key_action", rng.STREAM_ACTION), ("key_transition", rng.STREAM_TRANSITION),
                             ("key_explore", rng.STREAM_EXPLORE), ("key_explore_action", rng.STREAM_EXPLORE_ACTION)):
            setattr(job, name, self._ptr(_c(learner.keys[stream], torch.int64)))
        self.job = job
        self._fixed = list(self._keep)

    def _ptr(self, t: torch.Tensor) -> int:
        self._keep.append(t)
        return t.data_ptr()

    def _bind_state(self) -> None:
        """Point the job at the learner's current tables and state (they may have been replaced,
        e.g. by ``load_state_dict``); all are used in place, so they must be contiguous."""
        lr, job = self.learner, self.job
        self._keep = list(self._fixed)
        tables, st = lr.tables, lr.state
        for name in ("amplitudes", "values", "q"):
            t = tables.get(name)
            if t is not None and not t.is_contiguous():
                raise ValueError(f"table {name!r} must be contiguous for the native backend")
        job.amp = self._ptr(torch.view_as_real(tables["amplitudes"])) if "amplitudes" in tables else None
        job.values = self._ptr(tables["values"]) if "values" in tables else None
        job.q = self._ptr(tables["q"]) if "q" in tables else None
        for name, key in (("obs", "obs"), ("episode", "episode"), ("episode_steps", "episode_steps"),
                          ("converged_episode", "converged_episode"), ("episode_return", "episode_return"),
                          ("episode_max_dv", "episode_max_dv"), ("finished", "finished"), ("rec_steps", "steps"),
                          ("rec_returns", "returns"), ("rec_success", "success")):
            t = st[key]
            if not t.is_contiguous():
                raise ValueError(f"learner state {key!r} must be contiguous for the native backend")
            setattr(job, name, self._ptr(t))

    def run(self, max_steps: int | None = None) -> int:
        lr = self.learner
        B = lr.hp.batch_size
        self._bind_state()
        taken = torch.zeros(B, dtype=torch.int64)
        job = self.job
        job.counter0 = int(lr.state["counter"])
        job.max_steps = -1 if max_steps is None else int(max_steps)
        job.steps_taken = taken.data_ptr()
        ref = ctypes.byref(job)
        _parallel(lambda lo, hi: self.lib.qirl_native_run(ref, lo, hi), B, CHUNK)
        return int(taken.max()) if B else 0


_pool: ThreadPoolExecutor | None = None


def _executor(threads: int) -> ThreadPoolExecutor:
    """One pool for the process, rebuilt when torch's thread count changes."""
    global _pool
    with _lock:
        if _pool is None or _pool._max_workers != threads:
            if _pool is not None:
                _pool.shutdown(wait=True)
            _pool = ThreadPoolExecutor(threads, thread_name_prefix="qirl-native")
        return _pool


def _parallel(fn, n: int, chunk: int) -> None:
    """fn(lo, hi) over [0, n) in chunks, on one thread per torch thread (ctypes releases the GIL)."""
    chunks = [(lo, min(lo + chunk, n)) for lo in range(0, n, chunk)]
    threads = max(1, min(torch.get_num_threads(), len(chunks)))
    if threads == 1:
        fn(0, n)
        return
    list(_executor(torch.get_num_threads()).map(lambda c: fn(*c), chunks))


def amplify(amplitudes: torch.Tensor, action: torch.Tensor, iterations, phi1=math.pi, phi2=math.pi) -> torch.Tensor:
    """:func:`qirl_torch.amplify` in C for complex64 rows on the CPU, without its input checks.

    ``amplitudes`` complex64 ``[..., A]`` (A <= 64), ``action`` int ``[...]``, ``iterations`` int or
    integer tensor broadcastable to ``[...]``, phases floats or tensors broadcastable to ``[...]``.
    Returns new rows ``[..., A]``. At phi1 = phi2 = pi (Python floats) the Grover factors come from
    the recurrence of eq. (11) for L <= 16 and the closed form of eq. (12) above (native_kernel.c),
    otherwise from the general 2x2 algebra; agrees with ``amplify`` to float32 rounding."""
    if amplitudes.dtype != torch.complex64 or amplitudes.device.type != "cpu" or amplitudes.shape[-1] > MAX_ACTIONS:
        raise ValueError(f"native.amplify needs complex64 CPU rows with at most {MAX_ACTIONS} actions, "
                         f"got {amplitudes.dtype} on {amplitudes.device} with {amplitudes.shape[-1]} actions")
    lib = library()
    batch, A = amplitudes.shape[:-1], amplitudes.shape[-1]
    rows = torch.view_as_real(amplitudes.contiguous())
    out = torch.empty_like(rows)
    act = action.to(torch.int64).expand(batch).contiguous()
    L = torch.as_tensor(iterations, dtype=torch.int64).expand(batch).contiguous()
    pi = isinstance(phi1, float) and isinstance(phi2, float) and phi1 == math.pi and phi2 == math.pi
    p1, p2 = (torch.zeros(1, dtype=torch.float64) if pi else torch.as_tensor(p, dtype=torch.float64).expand(batch).contiguous()
              for p in (phi1, phi2))  # unused at pi
    args = [rows.data_ptr(), out.data_ptr(), act.data_ptr(), L.data_ptr(), A, int(pi), p1.data_ptr(), p2.data_ptr()]
    _parallel(lambda lo, hi: lib.qirl_native_amplify(*args, lo, hi), act.numel(), 1 << 14)
    return torch.view_as_complex(out)


__all__ = ["NativeRunner", "amplify", "available", "library", "supports", "supports_learner"]
