"""Per-learner hyperparameters: every value that a study may sweep is a tensor of shape ``[B]``.

A learning-rate sweep, a start-state study or many seeds is then one batched run: learner b uses
``eta[b]``, ``gamma[b]``, ``start_state[b]``, ``seed[b]`` and so on (the purejaxrl pattern).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, fields

import torch

from ._checks import check_finite, check_phase, check_range


@dataclass(frozen=True)
class Hyperparameters:
    """Hyperparameters of B learners, each a tensor ``[B]``.

    Attributes:
        eta: learning rate, in (0, 1] (eq. 13).
        gamma: discount factor, in [0, 1].
        k: schedule coefficient of L = F(r, V) (0.01 in the paper, Sec. III-B), >= 0.
        phi1, phi2: phases of Q in [0, pi] (eqs. 8-10); pi, pi is Grover's operator.
        epsilon: exploration rate of epsilon-greedy baselines, in [0, 1].
        temperature: Boltzmann temperature of softmax baselines, > 0.
        start_state: int64 start state of each learner's episodes.
        seed: int64 seed of each learner's random streams (qirl_torch.rng).
    """

    eta: torch.Tensor
    gamma: torch.Tensor
    k: torch.Tensor
    phi1: torch.Tensor
    phi2: torch.Tensor
    epsilon: torch.Tensor
    temperature: torch.Tensor
    start_state: torch.Tensor
    seed: torch.Tensor

    DEFAULTS = dict(eta=0.01, gamma=0.99, k=0.01, phi1=math.pi, phi2=math.pi, epsilon=0.1, temperature=1.0,
                    start_state=0, seed=0)

    def __post_init__(self):
        batch = None
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, torch.Tensor) or value.ndim != 1:
                raise ValueError(f"{f.name} must be a 1-D tensor [B], got {getattr(value, 'shape', value)!r}")
            if batch is None:
                batch = value.shape[0]
            elif value.shape[0] != batch:
                raise ValueError(f"{f.name} has {value.shape[0]} entries but eta has {batch}")
            if value.device != self.eta.device:
                raise ValueError(f"{f.name} is on {value.device} but eta is on {self.eta.device}")
            check_finite(value, f.name)
        for name in ("start_state", "seed"):
            if getattr(self, name).dtype != torch.int64:
                raise TypeError(f"{name} must be int64, got {getattr(self, name).dtype}")
        check_range(self.eta, "eta", 0.0, 1.0, lo_open=True)
        check_range(self.gamma, "gamma", 0.0, 1.0)
        check_range(self.k, "k", 0.0, math.inf)
        check_phase(self.phi1, "phi1")
        check_phase(self.phi2, "phi2")
        check_range(self.epsilon, "epsilon", 0.0, 1.0)
        check_range(self.temperature, "temperature", 0.0, math.inf, lo_open=True)

    @property
    def batch_size(self) -> int:
        return self.eta.shape[0]

    @classmethod
    def create(cls, batch_size: int | None = None, device=None, dtype=torch.float64, **values) -> "Hyperparameters":
        """Build from scalars or sequences; scalars are broadcast to ``batch_size`` learners.

        ``Hyperparameters.create(4, eta=[0.01, 0.02, 0.05, 0.1], seed=[0, 1, 2, 3])``.
        """
        unknown = set(values) - set(cls.DEFAULTS)
        if unknown:
            raise ValueError(f"unknown hyperparameter(s) {sorted(unknown)}; known: {sorted(cls.DEFAULTS)}")
        merged = {**cls.DEFAULTS, **values}
        tensors = {}
        for name, value in merged.items():
            kind = torch.int64 if name in ("start_state", "seed") else dtype
            t = torch.as_tensor(value, dtype=kind, device=device)
            if kind == torch.int64 and not isinstance(value, torch.Tensor):
                if torch.as_tensor(value, dtype=torch.float64).ne(t.to(torch.float64)).any():
                    raise ValueError(f"{name} must be integer-valued, got {value!r}")
            tensors[name] = t.reshape(-1) if t.ndim else t
        if batch_size is None:
            sizes = {t.shape[0] for t in tensors.values() if t.ndim}
            if len(sizes) > 1:
                raise ValueError(f"sequence hyperparameters have different lengths {sorted(sizes)}")
            batch_size = sizes.pop() if sizes else 1
        for name, t in tensors.items():
            if t.ndim == 0:
                tensors[name] = t.expand(batch_size).clone()
            elif t.shape[0] != batch_size:
                raise ValueError(f"{name} has {t.shape[0]} entries, expected {batch_size}")
        return cls(**tensors)

    @classmethod
    def grid(cls, device=None, dtype=torch.float64, **axes) -> "Hyperparameters":
        """The Cartesian product of the given value lists (last axis fastest); others at defaults.

        ``Hyperparameters.grid(eta=[0.01, 0.05], start_state=[0, 14], seed=range(100))`` gives
        2 * 2 * 100 learners. A single value (``eta=0.05``, a 0-d tensor) is an axis of length 1.
        Use :meth:`grid_index` to reshape results to the grid.
        """
        names = list(axes)

        def values(name, v):
            if isinstance(v, (str, bytes)):
                raise TypeError(f"grid axis {name!r} must be a number or a sequence of numbers, got {v!r}")
            if isinstance(v, torch.Tensor):
                return v.reshape(-1).tolist()
            try:
                return list(v)
            except TypeError:
                return [v]  # a scalar: one value

        lists = [values(n, axes[n]) for n in names]
        if any(len(v) == 0 for v in lists):
            raise ValueError("every grid axis needs at least one value")
        combos = list(itertools.product(*lists))
        columns = {n: [c[i] for c in combos] for i, n in enumerate(names)}
        return cls.create(len(combos), device=device, dtype=dtype, **columns)

    def to(self, device) -> "Hyperparameters":
        return Hyperparameters(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    def select(self, index) -> "Hyperparameters":
        """The learners at ``index`` (a slice, int64 tensor or bool mask) as a new batch."""
        return Hyperparameters(**{f.name: getattr(self, f.name)[index].reshape(-1) for f in fields(self)})

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def _schedule_fraction(part: int, parts: int) -> float:
    """How far part ``part`` of ``parts`` is along the decay: 0 in the first ``parts // 2`` parts,
    then ``(part - h + 1) / (parts - h)`` (h = parts // 2), so 1 in the last part."""
    h = parts // 2
    return 0.0 if part < h else (part - h + 1) / (parts - h)


def step_size_schedule(eta: float, eta_final: float | None, parts: int) -> list[float]:
    """A step-size schedule over ``parts`` equal parts of a run, for ``NavRunner.set_hyperparameters``
    between parts: ``eta`` in the first ``parts // 2`` parts, then geometric down to ``eta_final``
    in the last part (``eta_c = eta (eta_final / eta)^((c - h + 1) / (parts - h))``, h = parts // 2).
    ``eta_final`` None: constant ``eta``. Both must be in (0, 1]."""
    if not isinstance(parts, int) or parts < 1:
        raise ValueError(f"parts must be an int >= 1, got {parts!r}")
    for name, v in (("eta", eta), ("eta_final", eta if eta_final is None else eta_final)):
        if not (isinstance(v, (int, float)) and 0 < v <= 1):
            raise ValueError(f"{name} must be in (0, 1], got {v!r}")
    if eta_final is None:
        return [float(eta)] * parts
    return [float(eta * (eta_final / eta) ** _schedule_fraction(c, parts)) for c in range(parts)]


SCHEDULABLE = ("eta", "epsilon", "temperature")


def scheduled_hyperparameters(hp: Hyperparameters, part: int, parts: int, **finals: float | None) -> Hyperparameters:
    """``hp`` with the fields named in ``finals`` (``eta``, ``epsilon``, ``temperature``) set for part
    ``part`` of ``parts``: each learner's own value in the first ``parts // 2`` parts, then geometric
    down to the final value in the last part, as :func:`step_size_schedule` (per learner:
    ``x_c = x_0 (x_final / x_0)^f_c``). A final of None keeps that field constant. Both ends must be
    > 0 (a geometric schedule never reaches 0); the result is checked as any Hyperparameters.
    Use it between parts of a run: ``runner.set_hyperparameters(scheduled_hyperparameters(hp0, c, parts, eta=0.01))``."""
    if not isinstance(hp, Hyperparameters):
        raise TypeError(f"hp must be Hyperparameters, got {type(hp).__name__}")
    if not isinstance(parts, int) or parts < 1 or not isinstance(part, int) or not 0 <= part < parts:
        raise ValueError(f"part must be an int in [0, parts) and parts an int >= 1, got part={part!r}, parts={parts!r}")
    f, changes = _schedule_fraction(part, parts), {}
    for name, final in finals.items():
        if name not in SCHEDULABLE:
            raise ValueError(f"cannot schedule {name!r}; schedulable: {SCHEDULABLE}")
        if final is None:
            continue
        start = getattr(hp, name)
        if isinstance(final, bool) or not isinstance(final, (int, float)) or not math.isfinite(final) or final <= 0:
            raise ValueError(f"the final {name} must be a finite number > 0, got {final!r}")
        if not bool((start > 0).all()):
            raise ValueError(f"a geometric {name} schedule needs every learner's {name} > 0, got {start.tolist()}")
        changes[name] = start * (final / start) ** f
    return dataclasses.replace(hp, **changes) if changes else hp
