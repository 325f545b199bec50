"""The validation boundary of the tabular learner: everything a backend indexes, checked once per run.

Every backend (readable, fused, compiled, native C) trusts the tensors it is given: the batched
ones index with them (a negative index silently wraps, one past the end raises or reads garbage on
some devices), the C kernel reads memory at them. So :class:`~qirl_torch.learner.TabularLearner`
checks them here, in Python, before any backend runs, and raises the same exception on every
backend, with the bad value named:

* at construction: the MDP (:func:`qirl_envs.tabular.validate_mdp`: successor indices, finite
  probabilities and rewards, rows that sum to 1), the algorithm's own action set (QLearning's mask,
  TDControl's model) and that every state a learner can reach from a start state under it
  (through transitions that do not terminate) is terminal or has a valid action (:func:`check_reachable_actions`), sizes within the kernel's int64
  (:func:`check_count`);
* at every :meth:`~qirl_torch.learner.TabularLearner.run` (the tables and the state are public,
  replaceable attributes): the hyperparameters, the tables' keys, dtypes, shapes, devices,
  contiguity and values (finite; amplitudes exactly zero on masked actions, rows normalised), and
  the learner state (indices in range, counters within their bounds) (:func:`check_learner`);
* before a checkpoint changes anything: the same checks on the loaded copies.

The checks cost one pass over the tables and a few host syncs per run, never per step. The C
kernel defends itself as well (an out-of-range index there is an error code, not a read), so a gap
here cannot become memory corruption; docs/validation.md lists what is checked where.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from qirl_envs.tabular import validate_mdp

from ._checks import NORM_TOLERANCE

#: Upper bound of every size and counter (``num_episodes``, ``max_episode_steps``, ``max_steps``,
#: the step counter): far inside the C kernel's int64, so sums of two never overflow.
MAX_COUNT = 2**62


@dataclass(frozen=True)
class TensorSpec:
    """What a table or state entry must be: dtype, shape and device (the layout a backend assumes)."""

    dtype: torch.dtype
    shape: tuple
    device: torch.device

    @classmethod
    def of(cls, t: torch.Tensor) -> "TensorSpec":
        return cls(t.dtype, tuple(t.shape), t.device)


def specs(group: dict) -> dict:
    """``{key: TensorSpec}`` of a dict of tensors."""
    return {key: TensorSpec.of(t) for key, t in group.items()}


def check_count(value, name: str, minimum: int = 1) -> int:
    """A Python int in ``[minimum, MAX_COUNT]`` (no bool, no float)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise TypeError(f"{name} must be an int, got {type(value).__name__} {value!r}")
    if not minimum <= value <= MAX_COUNT:
        raise ValueError(f"{name} must lie in [{minimum}, 2**62], got {value}")
    return value


def action_set(algorithm, mdp) -> torch.Tensor:
    """The actions ``algorithm`` may choose, bool ``[S, A]``: its own ``action_mask`` (QLearning,
    JudgedQiRL), TDControl's model's, else (QiRL, whose amplitudes start uniform over A(s)) the MDP's."""
    from .baselines import TDControl

    if isinstance(algorithm, TDControl):
        return algorithm.mdp.action_mask
    own = getattr(algorithm, "action_mask", None)  # QLearning, JudgedQiRL
    return mdp.action_mask if own is None else own


def check_algorithm(algorithm, mdp) -> None:
    """The algorithm's action set (and TDControl's model) fits the MDP: same shape and device,
    only actions the MDP allows (an action outside A(s) has no outcome distribution)."""
    from .baselines import TDControl

    if isinstance(algorithm, TDControl):
        validate_mdp(algorithm.mdp)
        if tuple(algorithm.mdp.next_state.shape[:2]) != (mdp.num_states, mdp.num_actions):
            raise ValueError(f"TDControl's model has {tuple(algorithm.mdp.next_state.shape[:2])} (states, actions), "
                             f"the MDP {(mdp.num_states, mdp.num_actions)}")
    mask = action_set(algorithm, mdp)
    name = f"{type(algorithm).__name__}.action_mask"
    if not isinstance(mask, torch.Tensor) or mask.dtype != torch.bool:
        raise TypeError(f"{name} must be a bool tensor, got {getattr(mask, 'dtype', type(mask).__name__)}")
    if tuple(mask.shape) != tuple(mdp.action_mask.shape):
        raise ValueError(f"{name} must have shape {tuple(mdp.action_mask.shape)}, got {tuple(mask.shape)}")
    if mask.device != mdp.device:
        raise ValueError(f"{name} is on {mask.device} but the MDP is on {mdp.device}")
    extra = mask & ~mdp.action_mask
    if extra.any():
        s, a = (int(i) for i in extra.nonzero()[0])
        raise ValueError(f"{name}[{s}, {a}] is True but the MDP has no action {a} in state {s} (mdp.action_mask is False)")


def reachable_states(mdp, starts: torch.Tensor, mask: torch.Tensor) -> np.ndarray:
    """The states a learner can be in: ``starts`` and every state entered, from one of those,
    through an action in ``mask`` and an outcome of positive probability **that does not
    terminate** (``mdp.transition_terminated()``; after a terminating one the learner is reset to
    its start). Nothing steps from a terminal state. Bool numpy ``[S]``. In the state form these
    are the non-terminal states reachable without stepping out of terminal ones."""
    S = mdp.num_states
    valid = (mask.unsqueeze(-1) & (mdp.probs > 0) & ~mdp.transition_terminated()).cpu()
    src = valid.nonzero()[:, 0].numpy()
    dst = mdp.next_state.cpu()[valid].numpy()
    order = np.argsort(src, kind="stable")
    dst = dst[order]
    ptr = np.searchsorted(src[order], np.arange(S + 1))
    terminal = mdp.terminal.cpu().numpy()
    reached = np.zeros(S, dtype=bool)
    stack = np.unique(starts.cpu().numpy()).tolist()
    reached[stack] = True
    while stack:
        s = stack.pop()
        if terminal[s]:
            continue
        nxt = dst[ptr[s]:ptr[s + 1]]
        new = np.unique(nxt[~reached[nxt]])
        reached[new] = True
        stack.extend(new.tolist())
    return reached


def check_reachable_actions(mdp, starts: torch.Tensor, mask: torch.Tensor, who: str) -> None:
    """Every non-terminal state a learner can be in (:func:`reachable_states`) has an action in ``mask``."""
    stuck = reachable_states(mdp, starts, mask) & ~mdp.terminal.cpu().numpy() & ~mask.any(-1).cpu().numpy()
    if stuck.any():
        s = int(np.flatnonzero(stuck)[0])
        raise ValueError(f"state {s} is reachable from a start state (by transitions that do not terminate) and not "
                         f"terminal, but {who} has no action there (its action_mask[{s}] is all False); make it "
                         "terminal or allow an action")


def check_hparams(hp, mdp) -> None:
    """Hyperparameters still valid (their tensors are mutable) and start states in range, not terminal."""
    hp.__post_init__()
    start = hp.start_state
    if start.device != mdp.device:
        raise ValueError(f"hparams.start_state is on {start.device} but the MDP is on {mdp.device}")
    if start.numel():
        bad = (start < 0) | (start >= mdp.num_states)
        if bad.any():
            b = int(bad.nonzero()[0])
            raise ValueError(f"start_state must lie in [0, {mdp.num_states}), got {int(start[b])} (learner {b})")
        on_terminal = mdp.terminal[start]
        if on_terminal.any():
            b = int(on_terminal.nonzero()[0])
            raise ValueError(f"start_state {int(start[b])} (learner {b}) is a terminal state")


def _check_layout(group: dict, template: dict, where: str) -> None:
    """Same keys as ``template`` (``{key: TensorSpec}``); each entry a contiguous tensor of its spec."""
    if not isinstance(group, dict):
        raise TypeError(f"{where} must be a dict of tensors, got {type(group).__name__}")
    if set(group) != set(template):
        raise ValueError(f"{where} has entries {sorted(group)}, expected {sorted(template)}")
    for key, want in template.items():
        got = group[key]
        name = f"{where}[{key!r}]"
        if not isinstance(got, torch.Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(got).__name__}")
        if got.dtype != want.dtype:
            raise TypeError(f"{name} has dtype {got.dtype}, expected {want.dtype}")
        if tuple(got.shape) != tuple(want.shape):
            raise ValueError(f"{name} has shape {tuple(got.shape)}, expected {tuple(want.shape)}")
        if got.device != want.device:
            raise ValueError(f"{name} is on {got.device}, expected {want.device}")
        if not got.is_contiguous():
            raise ValueError(f"{name} must be contiguous (call .contiguous())")


def _first(mask: torch.Tensor) -> tuple:
    return tuple(int(i) for i in mask.nonzero()[0])


def _all_finite(x: torch.Tensor) -> bool:
    """One pass and one host sync (complex: both parts)."""
    return bool(torch.isfinite(torch.view_as_real(x) if x.is_complex() else x).all())


def _check_finite(x: torch.Tensor, name: str) -> None:
    if x.is_floating_point() or x.is_complex():
        if _all_finite(x):
            return
        bad = ~torch.isfinite(x)
        idx = _first(bad)
        raise ValueError(f"{name} contains a non-finite value {x[idx].item()} at index {idx}")


def check_tables(tables: dict, template: dict, mask: torch.Tensor, where: str = "tables", values: bool = True) -> None:
    """Tables as the algorithm made them (``template``: ``specs`` of its ``init_tables``) and, with
    ``values``, finite, amplitudes exactly zero on actions outside ``mask`` ``[S, A]`` and
    normalised on rows with an action (one pass over the tables)."""
    _check_layout(tables, template, where)
    if not values:
        return
    for key, t in tables.items():
        _check_finite(t, f"{where}[{key!r}]")
    amp = tables.get("amplitudes")
    if amp is not None and amp.is_complex():
        check_amplitude_values(amp, mask, f"{where}['amplitudes']")


def check_amplitude_values(amp: torch.Tensor, mask: torch.Tensor, name: str = "amplitudes") -> None:
    """Complex amplitudes ``[..., S, A]``: finite, exactly zero outside ``mask`` ``[S, A]``, rows
    with a valid action normalised within :data:`qirl_torch._checks.NORM_TOLERANCE`. A few passes
    over the real view and three host syncs; the messages are built only on failure."""
    power = torch.view_as_real(amp).square().sum(-1)  # |alpha|^2, real [..., S, A]
    if not bool(torch.isfinite(power).all()):
        _check_finite(amp, name)  # raises, naming the entry (unless a finite entry overflowed the square)
    if bool(power.masked_fill(mask, 0).any()):
        idx = _first((power > 0) & ~mask)
        raise ValueError(f"{name} must be 0 on actions outside A(s); index {idx} has |alpha|^2 = {power[idx].item():.6g}")
    tol = NORM_TOLERANCE[amp.dtype]
    err = (power.sum(-1) - 1).abs().masked_fill(~mask.any(-1), 0)
    if err.numel() and not bool(err.max() <= tol):
        norms = power.sum(-1, dtype=torch.float64)
        err = torch.where(mask.any(-1), (norms - 1).abs(), 0.0).nan_to_num(float("inf"))
        idx = tuple(int(i) for i in torch.unravel_index(err.argmax(), err.shape))
        raise ValueError(f"{name} rows must be normalised (sum |alpha|^2 = 1 within {tol}); row {idx} "
                         f"has sum |alpha|^2 = {norms[idx].item():.8g}")


def _check_interval(x: torch.Tensor, name: str, lo, hi) -> None:
    """Integers (or floats) of ``x`` in ``[lo, hi]``; NaN fails."""
    if not x.numel():
        return
    bad = ~((x >= lo) & (x <= hi))
    if bad.any():
        idx = _first(bad)
        raise ValueError(f"{name} must lie in [{lo}, {hi}], got {x[idx].item()} at index {idx}")


def check_learner_state(state: dict, template: dict, *, num_states: int, num_episodes: int, max_episode_steps: int,
                        terminal: torch.Tensor, where: str = "state", records: bool = True) -> None:
    """A :class:`~qirl_torch.learner.TabularLearner`'s ``state`` (or an
    :class:`~qirl_torch.env_runner.EnvRunner`'s, which has no ``obs``): layout as ``template``,
    every index in range and every counter within its bounds; the ``[B, E]`` records too with
    ``records`` (a pass over B x E entries)."""
    _check_layout(state, template, where)
    E = num_episodes
    if "obs" in state:
        obs = state["obs"]
        _check_interval(obs, f"{where}['obs']", 0, num_states - 1)
        if terminal[obs].any():
            b = int(terminal[obs].nonzero()[0])
            raise ValueError(f"{where}['obs'] of learner {b} is the terminal state {int(obs[b])}: nothing steps from it")
    _check_interval(state["episode"], f"{where}['episode']", 0, E)
    _check_interval(state["episode_steps"], f"{where}['episode_steps']", 0, max_episode_steps - 1)
    if records:
        _check_interval(state["steps"], f"{where}['steps']", 0, max_episode_steps)
    if "converged_episode" in state:
        _check_interval(state["converged_episode"], f"{where}['converged_episode']", -1, E - 1)
    if "episode_max_dv" in state:
        _check_interval(state["episode_max_dv"], f"{where}['episode_max_dv']", 0.0, float("inf"))
    for key in ("episode_return", "returns") if records else ("episode_return",):
        nan = torch.isnan(state[key])
        if nan.any():
            raise ValueError(f"{where}[{key!r}] contains nan at index {_first(nan)}")
    _check_interval(state["counter"], f"{where}['counter']", 0, MAX_COUNT)
    unfinished = ~state["finished"] & (state["episode"] >= E)
    if unfinished.any():
        b = int(unfinished.nonzero()[0])
        raise ValueError(f"{where}['finished'] of learner {b} is False although it has done all {E} episodes")


def check_learner(learner, tables: dict | None = None, state: dict | None = None, where: str = "learner",
                  table_values: bool = True) -> None:
    """Everything a backend of ``learner`` reads: its hyperparameters, ``tables`` and ``state``
    (default the learner's own; a loader passes the copies it is about to assign). Without
    ``table_values`` the tables' layout is checked but not their values (the per-step check of the
    readable :meth:`~qirl_torch.learner.TabularLearner.step`: O(B)). The ``[B, E]`` records, which
    no backend indexes with (they are outputs), are checked only in a loader's copies."""
    mdp = learner.mdp
    check_hparams(learner.hp, mdp)
    check_tables(learner.tables if tables is None else tables, learner._table_specs,
                 action_set(learner.algorithm, mdp), f"{where}.tables", values=table_values)
    check_learner_state(learner.state if state is None else state, learner._state_specs,
                        num_states=mdp.num_states, num_episodes=learner.num_episodes,
                        max_episode_steps=learner.max_episode_steps, terminal=mdp.terminal, where=f"{where}.state",
                        records=state is not None)


def check_finite_result(tables: dict, where: str = "tables") -> None:
    """After a run: no table became NaN/inf (e.g. float32 overflow from rewards near 1e38)."""
    for key, t in tables.items():
        if not _all_finite(t):
            idx = _first(~torch.isfinite(t))
            raise FloatingPointError(f"the run made {where}[{key!r}] non-finite ({t[idx].item()} at (learner, ...) {idx}); "
                                     "rescale the rewards")


__all__ = ["MAX_COUNT", "action_set", "check_algorithm", "check_amplitude_values", "check_count", "check_finite_result", "check_hparams",
           "check_learner", "check_learner_state", "check_reachable_actions", "check_tables", "reachable_states", "specs"]
