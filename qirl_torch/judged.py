"""QiRL whose amplitudes choose and whose Q-values judge: reinforcement evidence that does not
depend on the reward offset.

The paper's evidence F(r, V(s')) = r + V(s') changes with a constant added to every reward: with
rewards all <= 0 (CliffWalking, the corridor) it never amplifies; with large positive ones it
drives the first action that pays to probability 1 and never tries the others again
(docs/results-standard-tasks.md). Here the evidence is a ranking instead of a magnitude:

1. measure |qa(s)> (eq. 7): action a with probability |alpha_a|^2 (the collapse, unchanged);
2. take it, observe s', r;
3. (i) an off-policy TD update of a Q table (Watkins' Q-learning, the off-policy form of eq. 13):
       Q(s, a) <- Q(s, a) + eta (r + gamma max_{a' in A(s')} Q(s', a') - Q(s, a)), 0 at termination;
   (ii) amplitude amplification of the *greedy set* G(s) = argmax_{A(s)} Q(s, .) (the good subspace
       of eqs. 8-10 spanned by a set of actions, Lemma 1) by one phase-matched step, from its
       probability g_G to
           g_G' = g_G + kappa (T - g_G),   T = (1 - epsilon) + epsilon |G(s)| / |A(s)|,
       shrinking it (amplifying the complement) when g_G > T. Within G and within its complement
       the relative amplitudes are kept, as Q(U, chi, phi1, phi2) keeps them.

So the amplitudes start uniform (full exploration) and approach, state by state and at rate
``kappa`` per visit, a policy that gives the greedy set 1 - epsilon (1 - |G|/|A(s)|) as the
epsilon-greedy policy of the Q table does; epsilon (``hp.epsilon``, per learner) is a persistent
exploration floor: the actions outside the greedy set keep probability epsilon (1 - |G|/|A(s)|)
together, so a wrong early commitment is undone once Q ranks another action first. (Together, not
each: inside the complement the relative amplitudes are what earlier updates left, so an action
demoted from the greedy set can hold most of it; every valid action keeps a positive probability.)
Adding a constant to every reward, or scaling them, changes no ranking and no target.

The greedy policy is the most probable action (as for every QiRL configuration). It follows argmax Q
with a lag: when Q's ranking at a state changes, the probability moves a fraction kappa of the way
per visit, so the new greedy action becomes the most probable only after a few visits (4 at kappa =
0.2 where the old greedy action held 0.99; tests/test_judged.py). On the grid world's random pairs the
two read-outs differ in about 4 % of the states after training and reach the goal equally often
(docs/results-navigation.md).

Tables: ``amplitudes`` complex ``[B, S, A]``, ``q`` real ``[B, S, A]`` (``values`` is not used).
Backends: this readable code (the oracle) and the native C kernel (``reinforce_judged`` in
``backends/native_kernel.c``, tested against it); the fused step does not know it, so on a GPU or
with complex128 tables it runs readable.
"""

from __future__ import annotations

import torch

from .amplitudes import probabilities
from .baselines import _greedy_set, q_learning_update_, selection_probabilities
from .hyperparameters import Hyperparameters
from .phase_matching import DEFAULT_MAX_ITERATIONS, _match_to
from .qirl import QiRL


TARGETS = ("set", "action", "boltzmann")


class JudgedQiRL(QiRL):
    """QiRL with Q-ranked, offset-invariant reinforcement (see the module docstring).

    Args:
        kappa: the fraction of the way to the target taken per visit, in (0, 1].
        action_mask: bool ``[S, A]``, A(s): the actions Q is maximised over; default the mask the
            tables are built with (:meth:`init_tables`, which the learners call with the MDP's).
        dtype: complex dtype of the amplitude table.
        target: ``"set"``: the greedy set moves to its epsilon-greedy probability (step 3 (ii));
            ``"action"``: the chosen action a moves a fraction kappa of the way to its own
            epsilon-greedy probability (1 - epsilon) [a in G] / |G| + epsilon / |A(s)| (so in the
            limit every action keeps epsilon / |A(s)|: a per-action floor);
            ``"boltzmann"``: the chosen action a moves a fraction kappa of the way to its Boltzmann
            probability softmax(Q(s, .) / tau)_a over A(s) (tau = ``hp.temperature``), so the
            amplitudes explore where the Q values are close and not where they are far apart,
            as Q-learning with Boltzmann selection does (scale-dependent through tau; offset-invariant).
    """

    name = "qirl_judged"

    def __init__(self, kappa: float = 0.2, action_mask: torch.Tensor | None = None,
                 dtype: torch.dtype = torch.complex64, target: str = "set"):
        super().__init__(schedule=None, dtype=dtype)
        if action_mask is not None and (not isinstance(action_mask, torch.Tensor) or action_mask.dtype != torch.bool
                                        or action_mask.ndim != 2):
            raise TypeError(f"action_mask must be a bool [S, A] tensor, got {getattr(action_mask, 'dtype', type(action_mask))}")
        if isinstance(kappa, bool) or not isinstance(kappa, (int, float)) or not 0 < kappa <= 1:
            raise ValueError(f"kappa must lie in (0, 1], got {kappa!r}")
        if target not in TARGETS:
            raise ValueError(f"target must be one of {TARGETS}, got {target!r}")
        self.action_mask = action_mask
        self.kappa = float(kappa)
        self.target = target

    def __repr__(self) -> str:
        return f"JudgedQiRL(kappa={self.kappa}, target={self.target!r}, dtype={self.dtype})"

    def init_tables(self, action_mask: torch.Tensor, batch_size: int, value_dtype=torch.float32) -> dict:
        """Uniform amplitudes over A(s), Q = 0: ``amplitudes`` ``[B, S, A]``, ``q`` ``[B, S, A]``.
        Binds ``action_mask`` as the algorithm's A(s) when none was given."""
        if self.action_mask is None:
            self.action_mask = action_mask
        elif self.action_mask.shape != action_mask.shape or not torch.equal(self.action_mask.to(action_mask.device), action_mask):
            raise ValueError("JudgedQiRL.action_mask differs from the mask the tables are built with")
        tables = super().init_tables(action_mask, batch_size, value_dtype)
        del tables["values"]
        tables["q"] = torch.zeros(batch_size, *action_mask.shape, dtype=value_dtype, device=action_mask.device)
        return tables

    def update(self, tables, hp: Hyperparameters, obs, action, reward, next_obs, terminated, active=None) -> dict:
        """Step 3 for every learner, in place: the Q update, then the greedy set's amplification.

        ``obs``, ``action``, ``next_obs`` int64 ``[B]``; ``reward`` ``[B]``; ``terminated`` bool
        ``[B]``; ``active`` bool ``[B]`` or None (inactive learners untouched). Returns
        ``{"td_error", "delta_v", "prob", "target"}``, each ``[B]`` (``delta_v``: the Q change)."""
        q, amps, mask = tables["q"], tables["amplitudes"], self.action_mask
        td_error, delta = q_learning_update_(q, mask, hp, obs, action, reward, next_obs, terminated, active)
        rows = torch.arange(obs.shape[0], device=obs.device)

        before = amps[rows, obs]  # [B, A]
        power = probabilities(before)
        prob = power.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        valid = mask[obs]
        greedy = _greedy_set(q[rows, obs].to(torch.float64), valid)
        n_valid = valid.sum(-1).to(torch.float64)
        eps = hp.epsilon.to(torch.float64)
        n_greedy = greedy.sum(-1).to(torch.float64)
        moved = greedy if self.target == "set" else torch.nn.functional.one_hot(action, power.shape[-1]).bool()
        if self.target == "set":
            goal = (1 - eps) + eps * n_greedy / n_valid
        elif self.target == "action":  # the chosen action, to its epsilon-greedy probability
            goal = torch.where(greedy.gather(-1, action.unsqueeze(-1)).squeeze(-1), (1 - eps) / n_greedy, 0.0) + eps / n_valid
        else:  # the chosen action, to its Boltzmann probability
            boltzmann = selection_probabilities(q[rows, obs].to(torch.float64), valid, "boltzmann", hp)
            goal = boltzmann.gather(-1, action.unsqueeze(-1)).squeeze(-1)
        g = torch.where(moved, power, 0).sum(-1).to(torch.float64) / power.sum(-1).to(torch.float64)
        target = (g + self.kappa * (goal - g)).clamp(0, 1)
        after = _match_to(before, moved, target, DEFAULT_MAX_ITERATIONS)
        if active is not None:
            after = torch.where(active.unsqueeze(-1), after, before)
        amps[rows, obs] = after
        return {"td_error": td_error, "delta_v": delta, "prob": prob, "target": target}


__all__ = ["JudgedQiRL"]
