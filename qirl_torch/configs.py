"""Named configurations of the tabular QiRL learner, each with its source.

``make_qirl(name)`` returns the algorithm object; the per-learner hyperparameters that a
configuration needs (phases, k; the default's exploration epsilon) are given by
``config_hyperparameters(name)``, to be merged into :meth:`Hyperparameters.create`/``grid``. The measured comparison behind the default is in
docs/results-robustness.md.

| name | reinforcement | source |
|---|---|---|
| ``"paper"`` | Q(pi, pi)^L, L = ceil(0.01 (r + V(s'))) | Dong et al. 2012, Sec. III-B / Fig. 1 |
| ``"paper+cap"`` | as "paper", L capped at int(pi/(4 theta) - 1/2) | Dong et al. 2008 (QRL), IEEE T-SMC-B 38(5) |
| ``"matched"`` | one phase-matched update to g' = g + kappa (1 - g), kappa = clip(0.01 (r + V(s')), 0, 1) | issue 6 probe; phase matching after Long 2001 |
| ``"matched+shrink"`` | as "matched", and g' = g (1 - kappa), kappa = clip(-0.01 (r + V(s')), 0, 0.5) on negative evidence | Lemma 1's "amplify (or shrink)"; shrinking via the complement subspace |
| ``"matched-soft"`` | as "matched" with kappa capped at 0.5, so no action is driven to probability exactly 1 | ours |
| ``"judged"`` | Q-learning judges, the amplitudes choose: the greedy set of Q(s, .) is amplified (phase matching) a fraction kappa = 0.2 of the way to 1 - epsilon (1 - |G|/|A(s)|); offset- and scale-invariant, epsilon floor | ours (issue 12; :mod:`qirl_torch.judged`) |
| ``"judged-fast"`` | as "judged" with kappa = 0.5 | ours |
| ``"judged-action"`` | Q-learning judges; the chosen action is amplified or shrunk (phase matching) a fraction kappa = 0.2 of the way to its epsilon-greedy probability (1 - epsilon)[a in G]/|G| + epsilon/|A(s)|; offset- and scale-invariant, per-action floor epsilon/|A(s)| | ours (issue 12) |
| ``"judged-action-fast"`` | as "judged-action" with kappa = 0.5 | ours |
| ``"judged-boltzmann"`` | Q-learning judges; the chosen action is amplified or shrunk a fraction kappa = 0.2 of the way to its Boltzmann probability softmax(Q(s, .)/tau)_a (tau = ``hp.temperature``): random where Q values are close, not next to an obstacle; offset-invariant, not scale-invariant | ours (issue 13: goal navigation, docs/results-navigation.md) |
"""

from __future__ import annotations

import math

import torch

from .checkpoint_io import algorithm_fingerprint
from .phase_matching import SignedTargetSchedule, TargetProbabilitySchedule, _match_to, _amplify_set_to, DEFAULT_MAX_ITERATIONS
from .qirl import QiRL
from .schedules import GroverCap, PaperSchedule


class MatchedQiRL(QiRL):
    """QiRL whose reinforcement takes the chosen action to a target probability (phase matching).

    Args:
        target_schedule: callable ``(reward, next_value, prob, k) -> target`` (float64 ``[B]``),
            e.g. :class:`~qirl_torch.phase_matching.TargetProbabilitySchedule`.
        shrink: also lower the chosen action's probability where the target is below it.
        dtype: complex dtype of the table.

    ``update``'s info reports ``iterations`` = 1 where the row changed (one matched update;
    g < 1/4 rows may use extra Grover iterations inside it, see :func:`amplify_to`).
    """

    name = "qirl_matched"

    def __init__(self, target_schedule=None, shrink: bool = False, dtype: torch.dtype = torch.complex64):
        super().__init__(schedule=None, dtype=dtype)
        self.target_schedule = target_schedule if target_schedule is not None else TargetProbabilitySchedule()
        self.shrink = shrink

    def __repr__(self) -> str:
        return f"MatchedQiRL(target_schedule={self.target_schedule!r}, shrink={self.shrink}, dtype={self.dtype})"

    def reinforce(self, rows, action, reward, next_value, prob, hp):
        # float32 probabilities can exceed 1 by an ulp; a target above 1 would be out of range.
        prob = prob.to(torch.float64).clamp(0, 1)
        target = self.target_schedule(reward, next_value, prob, hp.k).to(torch.float64).clamp(0, 1)
        chosen = torch.nn.functional.one_hot(action, rows.shape[-1]).bool()
        if self.shrink:
            out = _match_to(rows, chosen, target, DEFAULT_MAX_ITERATIONS)
        else:
            out = _amplify_set_to(rows, chosen, target, DEFAULT_MAX_ITERATIONS)
        return out, (out != rows).any(-1).to(torch.int64)


CONFIGURATIONS = ("paper", "paper+cap", "matched", "matched+shrink", "matched-soft", "judged", "judged-fast",
                  "judged-action", "judged-action-fast", "judged-boltzmann")

#: The library's default configuration: the best QiRL configuration on the standard tasks and the
#: chain family (docs/results-standard-tasks.md, docs/results-robustness.md); "matched+shrink"
#: until issue 12 (it never amplifies when every reward is negative).
DEFAULT_CONFIGURATION = "judged-action"

#: The default configuration's epsilon (its exploration floor; ``Hyperparameters``' own default is
#: 0.1): with 0.3, "judged-action" meets issue 12's robustness target on the chain family, where
#: with 0.1 it does not (docs/results-robustness.md, "epsilon"). Given explicitly, another epsilon wins.
DEFAULT_EPSILON = {"judged-action": 0.3}


def make_qirl(name: str = DEFAULT_CONFIGURATION, dtype: torch.dtype = torch.complex64) -> QiRL:
    """The algorithm object of a named configuration (see the module table)."""
    if name == "paper":
        return QiRL(PaperSchedule(), dtype=dtype)
    if name == "paper+cap":
        return QiRL(GroverCap(PaperSchedule()), dtype=dtype)
    if name == "matched":
        return MatchedQiRL(TargetProbabilitySchedule(kappa_max=1.0), dtype=dtype)
    if name == "matched-soft":
        return MatchedQiRL(TargetProbabilitySchedule(kappa_max=0.5), dtype=dtype)
    if name == "matched+shrink":
        return MatchedQiRL(SignedTargetSchedule(kappa_max=1.0, shrink_kappa_max=0.5), shrink=True, dtype=dtype)
    if name.startswith("judged") and name in CONFIGURATIONS:
        from .judged import JudgedQiRL

        return JudgedQiRL(kappa=0.5 if name.endswith("-fast") else 0.2, dtype=dtype,
                          target="action" if name.startswith("judged-action") else
                          "boltzmann" if name == "judged-boltzmann" else "set")
    raise ValueError(f"unknown QiRL configuration {name!r}; known: {CONFIGURATIONS}")


def config_hyperparameters(name: str = DEFAULT_CONFIGURATION) -> dict:
    """Per-learner hyperparameters a configuration fixes: k = 0.01 for all, phases pi for the paper's.

    (The matched configurations choose their phases per update; phi1/phi2 are unused there.
    Their schedules read the per-learner ``hp.k`` as the coefficient of the evidence r + V(s').
    The judged configurations read ``hp.epsilon`` as their exploration floor and ignore k;
    "judged-boltzmann" reads ``hp.temperature`` instead. The default "judged-action" also fixes
    ``epsilon`` (:data:`DEFAULT_EPSILON`); merge explicit values last, e.g.
    ``Hyperparameters.create(B, **{**config_hyperparameters(name), "eta": 0.1})``.)
    """
    if name not in CONFIGURATIONS:
        raise ValueError(f"unknown QiRL configuration {name!r}; known: {CONFIGURATIONS}")
    out = dict(k=0.01, phi1=math.pi, phi2=math.pi)
    if name in DEFAULT_EPSILON:
        out["epsilon"] = DEFAULT_EPSILON[name]
    return out


def configuration_of(algorithm) -> str | None:
    """The configuration name whose :func:`make_qirl` builds ``algorithm`` (same class and options,
    compared by repr, at the algorithm's dtype), or None for anything else (baselines, own classes)."""
    text = algorithm_fingerprint(algorithm)
    if text is None or not isinstance(algorithm, QiRL):
        return None
    dtype = getattr(algorithm, "dtype", torch.complex64)
    return next((name for name in CONFIGURATIONS if repr(make_qirl(name, dtype=dtype)) == text), None)


def default_exploration(algorithm) -> dict:
    """``{"epsilon": ...}`` where ``algorithm`` is a configuration with its own epsilon
    (:data:`DEFAULT_EPSILON`), else ``{}``: what modules built without hyperparameters pass to
    ``Hyperparameters.create``, so the default configuration explores as it was measured."""
    name = configuration_of(algorithm)
    return {"epsilon": DEFAULT_EPSILON[name]} if name in DEFAULT_EPSILON else {}
