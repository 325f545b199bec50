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
(all matched configurations); :class:`~qirl_torch.judged.JudgedQiRL` (the "judged" configurations);
TDControl and QLearning (epsilon-greedy or Boltzmann). Tables of the
default dtypes (complex64 amplitudes, float32 values and Q) on the CPU, at most 64 actions and
outcomes. Anything else runs on the other backends.

The C file is compiled once per source version and CPU with the system C compiler (``cc``, as
Inductor needs one; flags in :func:`_flags`) into ``$QIRL_NATIVE_CACHE`` (default
``~/.cache/qirl_torch``); about a second. The cache must be private: a folder or library file
that another user owns or may write to is refused, never loaded (docs/native-cache.md). The
kernel checks every index it reads and reports faults per learner (``ValueError``).
"""

from __future__ import annotations

import ctypes
import errno
import hashlib
import math
import os
import platform
import secrets
import shutil
import stat
import subprocess
import threading
import time
import warnings
from concurrent.futures import ThreadPoolExecutor

import torch

from .._checks import check_index, check_iterations, check_phases, check_same_device
from ..baselines import QLearning, TDControl
from .. import rng
from .fused import is_matched
from .fused import supports as fast_supports
from ..phase_matching import DEFAULT_MAX_ITERATIONS, SignedTargetSchedule
from ..judged import JudgedQiRL
from ..qirl import QiRL
from ..schedules import GroverCap, MaxClamp, PaperSchedule, TruncatedSchedule

SOURCE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "native_kernel.c")
#: Every file of the library: SOURCE #includes the navigation envs' kernel (qirl_torch/backends/nav.py).
SOURCES = (SOURCE, os.path.join(os.path.dirname(SOURCE), "nav_kernel.c"))
MAX_ACTIONS = 64
MAX_WRAPPERS = 4
#: Learners per task of the thread pool (small enough to balance learners of very different lengths).
CHUNK = 32

_ALG = {"qirl": 0, "matched": 1, "td": 2, "q": 3, "judged": 4}
#: Kernel errors (native_kernel.c's NATIVE_ERRORS) found during a step, where the learner's state is named.
_STEP_ERRORS = ("ERR_NO_ACTION", "ERR_ACTION", "ERR_ACTION_MASKED", "ERR_NO_OUTCOME", "ERR_NEXT_STATE", "ERR_ZERO_ROW")
_i64, _f64, _ptr = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p


class _Job(ctypes.Structure):
    """Mirror of ``Job`` in native_kernel.c (same order, same types); checked field by field against
    the C struct when the library loads (:func:`_check_layout`)."""

    _fields_ = ([(n, _i64) for n in ("S", "A", "K", "E", "max_episode_steps")]
                + [(n, _ptr) for n in ("next_state", "probs", "reward", "action_mask", "terminated", "goal")]
                + [(n, _i64) for n in ("algorithm", "selection", "schedule", "n_wrappers")]
                + [("wrapper_kind", _i64 * MAX_WRAPPERS), ("wrapper_arg", _i64 * MAX_WRAPPERS)]
                + [(n, _i64) for n in ("phases_pi", "target_kind", "shrink", "max_iterations", "has_stop")]
                + [(n, _f64) for n in ("kappa_up", "kappa_down", "stop_tolerance")]
                + [(n, _ptr) for n in ("eta", "gamma", "k", "phi1", "phi2", "epsilon", "temperature", "start_state",
                                       "key_action", "key_transition", "key_explore", "key_explore_action",
                                       "amp", "values", "q", "obs", "episode", "episode_steps", "converged_episode",
                                       "episode_return", "episode_max_dv", "finished", "rec_steps", "rec_returns",
                                       "rec_success")]
                + [("counter0", _i64), ("max_steps", _i64), ("steps_taken", _ptr), ("status", _ptr),
                   ("status_value", _ptr)])


_lib = None
_lib_error: str | None = None
_lock = threading.Lock()
#: Files of builds in progress in the cache folder; a killed build's file is removed after STALE_BUILD_SECONDS.
BUILD_PREFIX = ".qirl_native_build-"
STALE_BUILD_SECONDS = 600
#: Linux: the library is loaded from the checked, open file (/proc/self/fd/N), not by its path again.
_PROC_FD = os.path.isdir("/proc/self/fd")
_loaded_fds: list[int] = []  # kept open: the loader knows each library by its name /proc/self/fd/N


class _Unavailable(Exception):
    """The native backend cannot be used here; ``warn``: say so with a RuntimeWarning (not for a missing compiler)."""

    def __init__(self, reason: str, warn: bool = True):
        super().__init__(reason)
        self.warn = warn


class _BadLibrary(Exception):
    """A library file that does not load or is not this kernel (it is removed and rebuilt once)."""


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


def cache_file() -> tuple[str, str]:
    """(cache folder, library file name) for this source, flags and CPU: ``$QIRL_NATIVE_CACHE``
    (default ``~/.cache/qirl_torch``) and ``qirl_native_<digest>.so`` (docs/native-cache.md)."""
    text = b""
    for path in SOURCES:
        with open(path, "rb") as fh:
            text += fh.read()
    digest = hashlib.sha256(text + " ".join(_flags()).encode() + _cpu_fingerprint()).hexdigest()[:16]
    cache = os.environ.get("QIRL_NATIVE_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "qirl_torch")
    return os.path.abspath(cache), f"qirl_native_{digest}.so"


def _private_issue(st: os.stat_result) -> str | None:
    """Why a folder or file of the cache is not trusted: someone else owns it or may write to it."""
    if st.st_uid != os.geteuid():
        return f"is owned by uid {st.st_uid}, not by this user (uid {os.geteuid()})"
    if st.st_mode & 0o022:
        return f"is writable by its group or by everyone (mode {stat.S_IMODE(st.st_mode):04o})"
    return None


def _open_cache_dir(cache: str) -> int:
    """Create ``cache`` and missing parents with mode 0700, open it and check the open folder:
    owned by this user, not group/world-writable. Returns the folder's descriptor."""
    missing, path = [], cache
    while not os.path.lexists(path):
        missing.append(path)
        path = os.path.dirname(path)
    for path in reversed(missing):
        try:
            os.mkdir(path, 0o700)
            os.chmod(path, 0o700)  # mkdir applies the umask
        except FileExistsError:  # made by a concurrent process: the folder itself is checked below
            pass
    fd = os.open(cache, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    issue = _private_issue(os.fstat(fd))
    if issue is not None:
        os.close(fd)
        raise _Unavailable(f"the kernel cache folder {cache!r} {issue}, so it is not trusted; make it private "
                           f"(chmod 700, owned by you) or set QIRL_NATIVE_CACHE to a private folder")
    return fd


def _open_cached(dirfd: int, cache: str, name: str) -> int | None:
    """The descriptor of the library file ``name`` in the open cache folder, checked (a regular
    file, not a symlink, owned by this user, not group/world-writable); None when there is none."""
    path = os.path.join(cache, name)
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, dir_fd=dirfd)
    except FileNotFoundError:
        return None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise _Unavailable(f"the cached kernel {path!r} is a symbolic link, so it is not loaded; remove it") from None
        raise _Unavailable(f"the cached kernel {path!r} cannot be opened: {exc}") from None
    st = os.fstat(fd)
    issue = "is not a regular file" if not stat.S_ISREG(st.st_mode) else _private_issue(st)
    if issue is not None:
        os.close(fd)
        raise _Unavailable(f"the cached kernel {path!r} {issue}, so it is not loaded; remove it")
    return fd


def _remove_stale_builds(dirfd: int) -> None:
    """Remove this user's build files older than STALE_BUILD_SECONDS (left by a killed build)."""
    now = time.time()
    with os.scandir(dirfd) as entries:
        names = [e.name for e in entries if e.name.startswith(BUILD_PREFIX)]
    for name in names:
        try:
            st = os.stat(name, dir_fd=dirfd, follow_symlinks=False)
            if st.st_uid == os.geteuid() and not stat.S_ISDIR(st.st_mode) and now - st.st_mtime > STALE_BUILD_SECONDS:
                os.unlink(name, dir_fd=dirfd)
        except OSError:
            pass


def _build(dirfd: int, cache: str, name: str) -> None:
    """Compile the kernel into a new file ``BUILD_PREFIX...`` of the cache folder (umask 077),
    check it, make it 0700, fsync it and rename it to ``name`` (atomic; concurrent builders each
    write their own file); the build file is removed on any failure."""
    cc = _compiler()
    if cc is None:
        raise _Unavailable("no C compiler (cc, gcc or clang) found for the native backend", warn=False)
    tmp = f"{BUILD_PREFIX}{os.getpid()}-{secrets.token_hex(6)}.so"
    cmd = [cc, *_flags(), SOURCE, "-o", os.path.join(cache, tmp), "-lm"]
    try:
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600, dir_fd=dirfd))
    except OSError as exc:  # e.g. a read-only cache folder
        raise _Unavailable(f"building the native backend in {cache!r} failed: {exc}; set QIRL_NATIVE_CACHE") from None
    try:
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, umask=0o077)
        except OSError as exc:
            raise _Unavailable(f"building the native backend failed ({' '.join(cmd)}): {exc}") from None
        if done.returncode != 0:
            raise _Unavailable(f"building the native backend failed ({' '.join(cmd)}):\n{done.stderr}")
        fd = _open_cached(dirfd, cache, tmp)
        if fd is None:
            raise _Unavailable(f"building the native backend failed: {cmd[-2]!r} vanished")
        try:
            os.fchmod(fd, 0o700)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, name, src_dir_fd=dirfd, dst_dir_fd=dirfd)
        tmp = None
        try:
            os.fsync(dirfd)
        except OSError:
            pass
    except OSError as exc:
        raise _Unavailable(f"building the native backend in {cache!r} failed: {exc}; set QIRL_NATIVE_CACHE") from None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp, dir_fd=dirfd)
            except OSError:
                pass


def _check_layout(lib, struct=None, prefix: str = "qirl_native_job", c_name: str = "native_kernel.c's Job",
                  mirror: str = "qirl_torch.backends.native._Job") -> None:
    """Every field of a C struct (name, order, offset, size) and its total size against its ctypes
    mirror ``mirror``: ``Job`` against ``_Job`` by default (the entry points ``<prefix>_field_names``,
    ``_offsets``, ``_field_sizes`` and ``_size`` describe the C side)."""
    struct = _Job if struct is None else struct
    short = mirror.rsplit(".", 1)[-1]
    entry = lambda name: getattr(lib, f"{prefix}_{name}")  # noqa: E731
    for name in ("offsets", "field_sizes"):
        entry(name).argtypes, entry(name).restype = [_ptr, _i64], _i64
    entry("field_names").restype, entry("size").restype = ctypes.c_char_p, _i64
    names = entry("field_names")().decode().split(",")
    n = len(names)
    offsets, sizes = (_i64 * n)(), (_i64 * n)()
    counts = entry("offsets")(offsets, n), entry("field_sizes")(sizes, n)
    c_fields = list(zip(names, offsets, sizes))
    py_fields = [(f, getattr(struct, f).offset, getattr(struct, f).size) for f, _ in struct._fields_]
    problem = None
    if counts != (n, n):
        problem = f"C reports {counts} field offsets/sizes for {n} names"
    for i in range(max(len(c_fields), len(py_fields))):
        c = c_fields[i] if i < len(c_fields) else None
        py = py_fields[i] if i < len(py_fields) else None
        if problem is None and c != py:
            show = lambda f: "nothing" if f is None else f"{f[0]!r} at offset {f[1]} ({f[2]} bytes)"  # noqa: E731
            problem = f"field {i} is {show(c)} in C but {show(py)} in {short}"
    if problem is None and entry("size")() != ctypes.sizeof(struct):
        problem = f"sizeof({c_name.split()[-1]}) is {entry('size')()} in C but {ctypes.sizeof(struct)} in {short}"
    if problem is not None:
        raise _BadLibrary(f"{c_name} does not match {mirror}: {problem}")


def _load(fd: int, path: str):
    """dlopen the checked, open library file (Linux: through /proc/self/fd, so the file loaded is
    the file checked), declare its entry points and check its Job layout; closes ``fd`` unless the
    loader now knows a library by its /proc name."""
    try:
        lib = ctypes.CDLL(f"/proc/self/fd/{fd}" if _PROC_FD else path)
    except OSError as exc:
        os.close(fd)
        raise _BadLibrary(f"it does not load ({exc})") from None
    if _PROC_FD:
        _loaded_fds.append(fd)
    else:
        os.close(fd)
    try:
        lib.qirl_native_run.argtypes = [ctypes.POINTER(_Job), _i64, _i64]
        lib.qirl_native_run.restype = _i64
        lib.qirl_native_amplify.argtypes = [_ptr, _ptr, _ptr, _ptr, _i64, _i64, _ptr, _ptr, _i64, _i64, _ptr]
        lib.qirl_native_amplify.restype = _i64
        for f in (lib.qirl_native_error_message, lib.qirl_native_error_name):
            f.argtypes, f.restype = [_i64], ctypes.c_char_p
        lib.qirl_native_job_size.restype = _i64
        lib.qirl_native_job_field_names.restype = ctypes.c_char_p
        for f in (lib.qirl_native_job_offsets, lib.qirl_native_job_field_sizes):
            f.argtypes, f.restype = [_ptr, _i64], _i64
    except AttributeError as exc:
        raise _BadLibrary(f"it is not this kernel ({exc})") from None
    _check_layout(lib)
    return lib


def _find_or_build():
    """Load the cached kernel, building it when there is none; a cached file that does not load or
    is not this kernel is removed and rebuilt once. Raises _Unavailable with the reason."""
    if os.name != "posix":
        raise _Unavailable("the native backend needs a POSIX system", warn=False)
    cache, name = cache_file()
    path = os.path.join(cache, name)
    try:
        dirfd = _open_cache_dir(cache)
    except OSError as exc:  # e.g. an unwritable parent: set QIRL_NATIVE_CACHE
        raise _Unavailable(f"the kernel cache folder {cache!r} cannot be created or opened: {exc}; "
                           "set QIRL_NATIVE_CACHE") from None
    try:
        _remove_stale_builds(dirfd)
        problems = []
        for _attempt in range(2):
            built = False
            fd = _open_cached(dirfd, cache, name)
            if fd is None:
                _build(dirfd, cache, name)
                built = True
                fd = _open_cached(dirfd, cache, name)
                if fd is None:
                    raise _Unavailable(f"the freshly built kernel {path!r} vanished")
            try:
                return _load(fd, path)
            except _BadLibrary as exc:
                problems.append(("the freshly built" if built else "the cached") + f" file: {exc}")
                try:
                    os.unlink(name, dir_fd=dirfd)
                except FileNotFoundError:
                    pass
                if built:
                    break
        raise _Unavailable(f"the native kernel {path!r} is unusable ({'; then '.join(problems)})")
    finally:
        os.close(dirfd)


def library():
    """The compiled kernel (``ctypes.CDLL``), built on first use into the private cache
    (docs/native-cache.md). Raises ``RuntimeError`` with the reason when it cannot be built or
    loaded; a refused cache or an unusable library also gives a RuntimeWarning (once)."""
    global _lib, _lib_error
    with _lock:
        if _lib is not None:
            return _lib
        if _lib_error is not None:
            raise RuntimeError(_lib_error)
        try:
            _lib = _find_or_build()
        except _Unavailable as exc:
            _lib_error = str(exc)
            if exc.warn:
                warnings.warn(f"the native backend is unavailable: {_lib_error}", RuntimeWarning, stacklevel=2)
            raise RuntimeError(_lib_error) from None
        return _lib


def available() -> bool:
    """Whether the kernel can be built and loaded here (:func:`unavailable_reason` says why not)."""
    try:
        library()
        return True
    except RuntimeError:
        return False


def unavailable_reason() -> str | None:
    """None when the kernel loads, else why not (no compiler, a refused cache, a failed build)."""
    return None if available() else _lib_error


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
    (:func:`qirl_torch.backends.fused.supports`), QiRL with complex64 tables, and for the paper's rule a
    schedule built from the Paper/Truncated schedules, GroverCap and MaxClamp; JudgedQiRL with
    complex64 tables."""
    if type(algorithm) is JudgedQiRL:
        return algorithm.dtype == torch.complex64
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
        if not torch.equal(_transition_terminated(alg.mdp).cpu(), _transition_terminated(mdp)):
            return False
    if isinstance(alg, (QLearning, JudgedQiRL)) and (alg.action_mask is None or alg.action_mask.shape != mdp.action_mask.shape):
        return False
    return all(t.dtype in (torch.float32, torch.complex64) for t in learner.tables.values())


def _transition_terminated(mdp) -> torch.Tensor:
    """``mdp.transition_terminated()`` (bool ``[S, A, K]``) without indexing out of range: in the
    state form a successor outside ``[0, S)`` (a table changed after validation) reads a clamped
    entry, never used, since the kernel refuses that successor before it reads the flag."""
    if mdp.terminated is not None:
        return mdp.terminated
    return mdp.terminal[mdp.next_state.clamp(0, mdp.num_states - 1)]


def _error(lib, code: int) -> tuple[str, str]:
    """(name, text) of a kernel error code."""
    return lib.qirl_native_error_name(code).decode() or f"error {code}", lib.qirl_native_error_message(code).decode()


def _c(t: torch.Tensor, dtype) -> torch.Tensor:
    return t.to(dtype).contiguous()


def _check_buffer(t, name: str, dtype, shape: tuple) -> torch.Tensor:
    """A tensor the kernel reads or writes in place: its dtype, shape (the kernel trusts the sizes
    of its buffers), the CPU and contiguity."""
    if not isinstance(t, torch.Tensor) or t.dtype != dtype or tuple(t.shape) != shape or t.device.type != "cpu":
        got = f"{t.dtype} {tuple(t.shape)} on {t.device}" if isinstance(t, torch.Tensor) else type(t).__name__
        raise ValueError(f"{name} must be {dtype} {shape} on the CPU for the native backend, got {got}")
    if not t.is_contiguous():
        raise ValueError(f"{name} must be contiguous for the native backend")
    return t


def set_algorithm(job: _Job, alg, hp) -> None:
    """The algorithm fields of ``job`` for a :func:`supports`-ed algorithm ``alg`` and its
    hyperparameters ``hp`` (phases: whether all are pi); shared with the navigation path (nav.py)."""
    if isinstance(alg, JudgedQiRL):
        job.algorithm = _ALG["judged"]
        job.kappa_up, job.max_iterations = alg.kappa, DEFAULT_MAX_ITERATIONS
        job.target_kind = {"set": 0, "action": 1, "boltzmann": 2}[alg.target]
    elif is_matched(alg):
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
        select_mask = alg.action_mask if isinstance(alg, (QLearning, JudgedQiRL)) else mdp.action_mask
        S, A, K = mdp.num_states, mdp.num_actions, mdp.num_outcomes
        for name, t, dtype, shape in (
                ("next_state", mdp.next_state, torch.int64, (S, A, K)), ("probs", mdp.probs, torch.float32, (S, A, K)),
                ("reward", mdp.reward, torch.float32, (S, A, K)), ("action_mask", select_mask, torch.uint8, (S, A)),
                ("terminated", _transition_terminated(mdp), torch.uint8, (S, A, K)),
                ("goal", learner.goal_states, torch.uint8, (S,))):
            setattr(job, name, self._ptr(_check_buffer(_c(t, dtype), f"mdp.{name}", dtype, shape)))
        set_algorithm(job, alg, hp)
        job.has_stop = int(learner.stop_tolerance is not None)
        job.stop_tolerance = float(learner.stop_tolerance or 0.0)
        B = hp.batch_size
        for name in ("eta", "gamma", "k", "phi1", "phi2", "epsilon", "temperature"):
            setattr(job, name, self._ptr(_check_buffer(_c(getattr(hp, name), torch.float64), f"hp.{name}",
                                                       torch.float64, (B,))))
        job.start_state = self._ptr(_check_buffer(_c(hp.start_state, torch.int64), "hp.start_state", torch.int64, (B,)))
        for name, stream in (("key_action", rng.STREAM_ACTION), ("key_transition", rng.STREAM_TRANSITION),
                             ("key_explore", rng.STREAM_EXPLORE), ("key_explore_action", rng.STREAM_EXPLORE_ACTION)):
            setattr(job, name, self._ptr(_check_buffer(_c(learner.keys[stream], torch.int64), f"the {name} keys",
                                                       torch.int64, (B,))))
        self.job = job
        self._fixed = list(self._keep)

    def _ptr(self, t: torch.Tensor) -> int:
        self._keep.append(t)
        return t.data_ptr()

    def _bind_state(self) -> None:
        """Point the job at the learner's current tables and state (they may have been replaced,
        e.g. by ``load_state_dict``); all are used in place, so each must have the dtype and shape
        the kernel assumes and be contiguous (``ValueError`` otherwise)."""
        lr, job = self.learner, self.job
        self._keep = list(self._fixed)
        tables, st = lr.tables, lr.state
        B, E, S, A = lr.hp.batch_size, lr.num_episodes, lr.mdp.num_states, lr.mdp.num_actions
        needs = {_ALG["qirl"]: ("amplitudes", "values"), _ALG["matched"]: ("amplitudes", "values"),
                 _ALG["td"]: ("values",), _ALG["q"]: ("q",), _ALG["judged"]: ("amplitudes", "q")}[job.algorithm]
        layout = {"amplitudes": (torch.complex64, (B, S, A)), "values": (torch.float32, (B, S)),
                  "q": (torch.float32, (B, S, A))}
        for name in ("amplitudes", "values", "q"):
            if name in needs and name not in tables:
                raise ValueError(f"the native backend needs the table {name!r}")
            t = _check_buffer(tables[name], f"table {name!r}", *layout[name]) if name in needs else None
            setattr(job, {"amplitudes": "amp"}.get(name, name),
                    None if t is None else self._ptr(torch.view_as_real(t) if name == "amplitudes" else t))
        for name, key, dtype, shape in (
                ("obs", "obs", torch.int64, (B,)), ("episode", "episode", torch.int64, (B,)),
                ("episode_steps", "episode_steps", torch.int64, (B,)),
                ("converged_episode", "converged_episode", torch.int64, (B,)),
                ("episode_return", "episode_return", torch.float32, (B,)),
                ("episode_max_dv", "episode_max_dv", torch.float32, (B,)), ("finished", "finished", torch.bool, (B,)),
                ("rec_steps", "steps", torch.int64, (B, E)), ("rec_returns", "returns", torch.float32, (B, E)),
                ("rec_success", "success", torch.bool, (B, E))):
            setattr(job, name, self._ptr(_check_buffer(st[key], f"learner state {key!r}", dtype, shape)))

    def run(self, max_steps: int | None = None) -> int:
        """Raises ``ValueError`` naming the learner, the kind of fault and the value when the kernel
        refuses a learner (an index out of range, no action or outcome of positive probability, an
        amplitude row of zero norm: native_kernel.c's NATIVE_ERRORS); that learner stopped before
        the failing step, with its state as it was, while the others ran."""
        lr = self.learner
        B = lr.hp.batch_size
        self._bind_state()
        taken, status, value = (torch.zeros(B, dtype=torch.int64) for _ in range(3))
        job = self.job
        job.counter0 = int(lr.state["counter"])
        job.max_steps = -1 if max_steps is None else int(max_steps)
        job.steps_taken, job.status, job.status_value = taken.data_ptr(), status.data_ptr(), value.data_ptr()
        ref = ctypes.byref(job)
        if sum(_parallel(lambda lo, hi: self.lib.qirl_native_run(ref, lo, hi), B, CHUNK)):
            failed = status.nonzero().flatten()
            b = int(failed[0])
            code, bad = int(status[b]), int(value[b])
            name, text = _error(self.lib, code)
            more = f"; {len(failed) - 1} more learners failed" if len(failed) > 1 else ""
            where = f" in state {int(lr.state['obs'][b])}" if name in _STEP_ERRORS else ""
            raise ValueError(f"the native kernel stopped learner {b}: {text} ({name}: value {bad}{where}){more}")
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


def _after_fork_in_child() -> None:
    """A forked child has none of the pool's threads, and the lock may have been held by another
    thread at the fork: start both afresh (the loaded library stays valid)."""
    global _pool, _lock
    _pool = None
    _lock = threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def _parallel(fn, n: int, chunk: int) -> list:
    """fn(lo, hi) over [0, n) in chunks, on one thread per torch thread (ctypes releases the GIL);
    returns the results."""
    chunks = [(lo, min(lo + chunk, n)) for lo in range(0, n, chunk)]
    threads = max(1, min(torch.get_num_threads(), len(chunks)))
    if threads == 1:
        return [fn(0, n)]
    return list(_executor(torch.get_num_threads()).map(lambda c: fn(*c), chunks))


def _broadcasts_to(shape, batch: tuple) -> bool:
    try:
        return torch.broadcast_shapes(shape, batch) == batch
    except RuntimeError:
        return False


def amplify(amplitudes: torch.Tensor, action: torch.Tensor, iterations, phi1=math.pi, phi2=math.pi) -> torch.Tensor:
    """:func:`qirl_torch.amplify` in C for complex64 rows on the CPU.

    ``amplitudes`` complex64 ``[..., A]`` (1 <= A <= 64), ``action`` integer ``[...]`` (or
    broadcastable) in [0, A), ``iterations`` L >= 0, int or integer tensor broadcastable to ``[...]``,
    phases in [0, pi], floats or tensors broadcastable to ``[...]``; ``ValueError``/``TypeError``
    naming the bad value otherwise (rows are not checked for unit norm; a row of zero or non-finite
    norm is a ``ValueError``). Returns new rows ``[..., A]``. At phi1 = phi2 = pi (Python floats)
    the Grover factors come from the recurrence of eq. (11) for L <= 16 and the closed form of
    eq. (12) above (native_kernel.c), otherwise from the general 2x2 algebra; agrees with
    ``amplify`` to float32 rounding."""
    if (not isinstance(amplitudes, torch.Tensor) or amplitudes.dtype != torch.complex64
            or amplitudes.device.type != "cpu" or amplitudes.ndim < 1 or not 1 <= amplitudes.shape[-1] <= MAX_ACTIONS):
        got = (f"{amplitudes.dtype} on {amplitudes.device} of shape {tuple(amplitudes.shape)}"
               if isinstance(amplitudes, torch.Tensor) else type(amplitudes).__name__)
        raise ValueError(f"native.amplify needs complex64 CPU rows [..., A] with 1 <= A <= {MAX_ACTIONS}, got {got}")
    batch, A = tuple(amplitudes.shape[:-1]), amplitudes.shape[-1]
    check_index(action, "action", A)
    check_same_device("action", action, "amplitudes", amplitudes)
    check_iterations(iterations, batch, amplitudes)
    check_phases(phi1, phi2, batch, amplitudes)
    for name, t in (("action", action), ("iterations", iterations), ("phi1", phi1), ("phi2", phi2)):
        if isinstance(t, torch.Tensor) and not _broadcasts_to(t.shape, batch):
            raise ValueError(f"{name} of shape {tuple(t.shape)} does not broadcast to {batch}")
    lib = library()
    rows = torch.view_as_real(amplitudes.contiguous())
    out = torch.empty_like(rows)
    act = action.to(torch.int64).expand(batch).contiguous()
    L = torch.as_tensor(iterations, dtype=torch.int64).expand(batch).contiguous()
    pi = isinstance(phi1, float) and isinstance(phi2, float) and phi1 == math.pi and phi2 == math.pi
    p1, p2 = (torch.zeros(1, dtype=torch.float64) if pi else torch.as_tensor(p, dtype=torch.float64).expand(batch).contiguous()
              for p in (phi1, phi2))  # unused at pi
    args = [rows.data_ptr(), out.data_ptr(), act.data_ptr(), L.data_ptr(), A, int(pi), p1.data_ptr(), p2.data_ptr()]

    def chunk(lo, hi):
        info = (_i64 * 2)()
        return lib.qirl_native_amplify(*args, lo, hi, info), info[0], info[1]

    for code, row, bad in _parallel(chunk, act.numel(), 1 << 14):
        if code:
            name, text = _error(lib, code)
            index = tuple(int(i) for i in torch.unravel_index(torch.tensor(row), batch)) if batch else ()
            raise ValueError(f"native.amplify: row {index}: {text} ({name}" + (f": value {bad})" if name != "ERR_ZERO_ROW" else ")"))
    return torch.view_as_complex(out)


def apply_transitions(algorithm, tables: dict, hp, action_mask: torch.Tensor, obs: torch.Tensor, action: torch.Tensor,
                      reward: torch.Tensor, next_obs: torch.Tensor, terminated: torch.Tensor) -> dict:
    """The transitions ``[n]`` applied in order to one learner's tables, in place, in C
    (``qirl_native_apply``): each reads the tables as the previous one left them, as n calls of
    ``algorithm.update`` on one-transition batches do (to float rounding). ``tables``: the
    algorithm's tables with one learner (``[1, S, A]`` complex64 amplitudes, ``[1, S]`` float32
    values, ``[1, S, A]`` float32 Q; contiguous CPU tensors), ``hp`` of batch 1, ``action_mask``
    bool ``[S, A]`` (A(s) of QiRL; the baselines use their own); ``obs``, ``action``, ``next_obs``
    int64, ``reward`` float, ``terminated`` bool, all ``[n]``. Returns ``{"td_error", "prob",
    "iterations"}`` ``[n]`` (those the algorithm's update reports). ``ValueError`` naming the
    transition and the value for an index out of range or a masked action; the transitions before
    it were applied."""
    if type(algorithm) is TDControl or not supports(algorithm):
        raise ValueError(f"apply_transitions does not run {algorithm!r}")
    if hp.batch_size != 1:
        raise ValueError(f"apply_transitions updates one learner's tables, hp has {hp.batch_size}")
    lib = library()
    if not getattr(lib, "_apply_declared", False):
        lib.qirl_native_apply.argtypes = [ctypes.POINTER(_Job), _i64, _i64] + [_ptr] * 9
        lib.qirl_native_apply.restype = _i64
        lib._apply_declared = True
    S, A = action_mask.shape
    layout = {"amplitudes": (torch.complex64, (1, S, A)), "values": (torch.float32, (1, S)),
              "q": (torch.float32, (1, S, A))}
    keep, job = [], _Job()
    ptr = lambda t: (keep.append(t), t.data_ptr())[1]  # noqa: E731
    job.S, job.A, job.K, job.E, job.max_episode_steps = S, A, 1, 1, 1
    set_algorithm(job, algorithm, hp)
    for name in ("amplitudes", "values", "q"):
        if name in tables:
            t = _check_buffer(tables[name], f"table {name!r}", *layout[name])
            setattr(job, {"amplitudes": "amp"}.get(name, name), ptr(torch.view_as_real(t) if name == "amplitudes" else t))
    select_mask = algorithm.action_mask if isinstance(algorithm, (QLearning, JudgedQiRL)) else action_mask
    job.action_mask = ptr(_check_buffer(_c(select_mask.cpu(), torch.uint8), "action_mask", torch.uint8, (S, A)))
    for name in ("eta", "gamma", "k", "phi1", "phi2", "epsilon", "temperature"):
        setattr(job, name, ptr(_c(getattr(hp, name).cpu(), torch.float64)))
    n = obs.numel()
    args = [ptr(_c(x.reshape(-1).cpu(), dtype)) for x, dtype in ((obs, torch.int64), (action, torch.int64),
                                                                  (reward, torch.float32), (next_obs, torch.int64),
                                                                  (terminated, torch.uint8))]
    td, prob, iters, info = torch.zeros(n), torch.zeros(n), torch.zeros(n, dtype=torch.int64), (_i64 * 2)()
    code = lib.qirl_native_apply(ctypes.byref(job), 0, n, *args, td.data_ptr(), prob.data_ptr(), iters.data_ptr(), info)
    if code:
        name, text = _error(lib, code)
        raise ValueError(f"apply_transitions: transition {info[0]}: {text} ({name}: value {info[1]})")
    out = {"td_error": td}
    if "amplitudes" in tables:
        out["prob"] = prob
        if job.algorithm in (_ALG["qirl"], _ALG["matched"]):
            out["iterations"] = iters
    return out


__all__ = ["NativeRunner", "amplify", "apply_transitions", "available", "cache_file", "library", "supports", "supports_learner",
           "unavailable_reason"]
