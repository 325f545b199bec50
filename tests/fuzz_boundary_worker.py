"""Fuzzing the validation boundary of TabularLearner; run in a subprocess by tests/test_fuzz_boundary.py.

Each hypothesis example builds one input, valid or malformed in one way (an MDP field, the
algorithm's action set, a hyperparameter, a size, a replaced table or state entry, a checkpoint
value, a damaged checkpoint file), and runs it on every backend. Required of every example:

* the process never dies (the parent sees a signal as a failure and reads the case from the
  progress file this worker writes before each run);
* every backend ends the same way: all run, or all raise the same exception class;
* an error's message names the bad field (and the bad value where the case sets one);
* a run that finishes has finite tables and records in range.

``python tests/fuzz_boundary_worker.py EXAMPLES PROGRESS_FILE [SEED]`` (SEED default 0: the same
examples every run); prints one summary line.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import tempfile
import warnings

import torch
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from conftest import random_mdp, small_chain  # noqa: E402
from qirl_torch import Hyperparameters, QLearning, TabularLearner, TDControl, native  # noqa: E402
from qirl_torch.configs import make_qirl  # noqa: E402

EXAMPLES, PROGRESS = int(sys.argv[1]), sys.argv[2]
SEED = int(sys.argv[3]) if len(sys.argv) > 3 else 0
BACKENDS = ("readable", "fused") + (("native",) if native.available() else ())
ERRORS = (ValueError, TypeError, FloatingPointError, FileNotFoundError)
BIG = [-(2**40), -(10**8), -3, -1, 2**31, 2**40, 2**62, 2**63 - 1]
NONFINITE = [float("nan"), float("inf"), -float("inf")]
counts = {"examples": 0, "ok": 0, "refused": 0}


def progress(text: str) -> None:
    with open(PROGRESS, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def replace_entry(mdp, field, index, value):
    t = getattr(mdp, field).clone()
    t[index] = value
    return dataclasses.replace(mdp, **{field: t})


def algorithm(name, mdp, qmask=None):
    if name == "td":
        return TDControl(mdp)
    if name == "td-boltzmann":
        return TDControl(mdp, "boltzmann")
    if name == "q":
        return QLearning(mdp.action_mask if qmask is None else qmask)
    if name == "q-boltzmann":
        return QLearning(mdp.action_mask if qmask is None else qmask, "boltzmann")
    return make_qirl(name)


@st.composite
def cases(draw):
    """(description, build(backend) -> learner and how to run it, expected names in the message)."""
    S = draw(st.integers(3, 7))
    A = draw(st.integers(1, 4))
    K = draw(st.integers(1, 3))
    mdp = random_mdp(S, A, K, seed=draw(st.integers(0, 50))) if draw(st.booleans()) else small_chain(S)
    S, A, K = mdp.num_states, mdp.num_actions, mdp.num_outcomes
    alg = draw(st.sampled_from(["paper", "paper+cap", "matched", "matched+shrink", "judged", "td", "td-boltzmann", "q",
                                "q-boltzmann"]))
    B = draw(st.sampled_from([1, 3, 40]))
    hp_kw = dict(eta=draw(st.sampled_from([0.05, 0.5, 1.0])), k=draw(st.sampled_from([0.0, 0.01, 1.0])),
                 gamma=draw(st.sampled_from([0.0, 0.9, 1.0])), epsilon=0.2)
    sizes = dict(num_episodes=draw(st.integers(1, 4)), max_episode_steps=draw(st.integers(1, 25)))
    run_kw = {}
    qmask = None
    kind = draw(st.sampled_from(["valid", "mdp", "action_set", "hparams", "hparams_mutated", "sizes", "tables",
                                 "state", "checkpoint", "checkpoint_file"]))
    # error: True (must be refused), False (valid), None (either); names: what a refusal must name
    verdict = {"error": False, "names": []}
    mutate = None  # learner -> None, applied after construction (tables, state, checkpoints)
    s, a, o = draw(st.integers(0, S - 1)), draw(st.integers(0, A - 1)), draw(st.integers(0, K - 1))

    if kind == "mdp":
        field = draw(st.sampled_from(["next_state", "probs", "reward", "action_mask", "terminal", "terminated", "dtype"]))
        if field == "next_state":
            value = draw(st.sampled_from(BIG + [S, S + 1]))
            mdp = replace_entry(mdp, "next_state", (s, a, o), value)
            verdict.update(error=True, names=["next_state", str(value)])
        elif field == "probs":
            value = draw(st.sampled_from(NONFINITE + [-0.5, 0.0, 2.0, 1e-9]))
            mdp = replace_entry(mdp, "probs", (s, a, o), value)
            verdict.update(error=True if value != value or value < 0 or value == float("inf") else None, names=["probs"])
        elif field == "reward":
            value = draw(st.sampled_from(NONFINITE + [1e30, -1e30]))
            mdp = replace_entry(mdp, "reward", (s, a, o), value)
            finite = value == value and abs(value) != float("inf")
            verdict.update(error=None if finite else True, names=[] if finite else ["reward", str(value)])
        elif field == "action_mask":
            terminal = bool(mdp.terminal[s])
            mdp = replace_entry(mdp, "action_mask", s, torch.zeros(A, dtype=torch.bool))
            verdict.update(error=not terminal, names=[f"state {s}"])
        elif field == "terminal":
            mdp = replace_entry(mdp, "terminal", 0, True)  # the start state
            verdict.update(error=True, names=["terminal"])
        elif field == "terminated":  # the transition form of the same MDP, then one fault
            mdp = dataclasses.replace(mdp, terminated=mdp.terminal[mdp.next_state].clone())
            how = draw(st.sampled_from(["flip", "dtype", "shape"]))
            if how == "flip":  # refused only where a live outcome into a terminal state stops terminating
                live = bool(mdp.action_mask[s, a]) and bool(mdp.probs[s, a, o] > 0)
                into_terminal = bool(mdp.terminal[mdp.next_state[s, a, o]])
                mdp = replace_entry(mdp, "terminated", (s, a, o), not bool(mdp.terminated[s, a, o]))
                verdict.update(error=live and into_terminal, names=["terminated"])
            elif how == "dtype":
                mdp = dataclasses.replace(mdp, terminated=mdp.terminated.to(torch.uint8))
                verdict.update(error=True, names=["terminated"])
            else:
                mdp = dataclasses.replace(mdp, terminated=mdp.terminated[..., :1].repeat(1, 1, K + 1))
                verdict.update(error=True, names=["terminated", str((S, A, K))])
        else:
            f = draw(st.sampled_from(["next_state", "action_mask", "terminal"]))
            mdp = dataclasses.replace(mdp, **{f: getattr(mdp, f).to(torch.int32)})
            verdict.update(error=True, names=[f])
    elif kind == "action_set":
        alg = draw(st.sampled_from(["q", "q-boltzmann"]))
        qmask = mdp.action_mask.clone()
        if draw(st.booleans()):
            qmask[s] = False  # refused where s is reachable and not terminal
            verdict.update(error=False if bool(mdp.terminal[s]) else None, names=[f"state {s}"])
        else:
            qmask = torch.ones_like(qmask)
            verdict.update(error=not bool(mdp.action_mask.all()), names=["QLearning.action_mask"])
    elif kind == "hparams":
        name = draw(st.sampled_from(["eta", "gamma", "k", "phi1", "phi2", "epsilon", "temperature", "start_state"]))
        if name == "start_state":
            value = draw(st.sampled_from([-1, S, 2**40, S - 1]))
        else:
            value = draw(st.sampled_from(NONFINITE + [-1.0, 0.0, 4.0]))
        hp_kw[name] = value
        verdict.update(error=not _valid_hparam(name, value, mdp), names=[name])
    elif kind == "hparams_mutated":
        name = draw(st.sampled_from(["eta", "gamma", "k", "start_state"]))
        value = -1 if name == "start_state" else draw(st.sampled_from(NONFINITE + [-1.0]))
        verdict.update(error=True, names=[name])

        def mutate(lr, name=name, value=value):
            getattr(lr.hp, name)[0] = value
    elif kind == "sizes":
        name = draw(st.sampled_from(["num_episodes", "max_episode_steps", "max_steps", "checkpoint_every"]))
        value = draw(st.sampled_from([0, -1, 2**62 + 1, 2**63, 2**64 + 1, 2.5, True]))
        if name in sizes:
            sizes[name] = value
        else:
            run_kw[name] = value
        verdict.update(error=not (name == "max_steps" and value == 0 and value is not True), names=[name])
    elif kind in ("tables", "state"):
        kinds = ["shape", "dtype", "noncontiguous", "missing", "value"]
        how = draw(st.sampled_from(kinds))
        pick = draw(st.integers(0, 10**6))
        value = draw(st.sampled_from(NONFINITE + BIG + [S, 2.0]))

        def mutate(lr, group=kind, how=how, pick=pick, value=value):
            entries = getattr(lr, group)
            key = sorted(entries)[pick % len(entries)]
            t = entries[key]
            verdict.update(error=True, names=[key])
            if how == "shape":
                entries[key] = torch.zeros((t.shape[0] + 1,) + tuple(t.shape[1:]) if t.ndim else (2,), dtype=t.dtype)
            elif how == "dtype":
                entries[key] = t.to(torch.float64 if t.dtype != torch.float64 else torch.float32)
            elif how == "noncontiguous":
                if t.ndim < 2 or min(t.shape) < 2:
                    verdict.update(error=False)  # nothing to make non-contiguous: a valid run
                    return
                entries[key] = t.transpose(0, 1).contiguous().transpose(0, 1)
            elif how == "missing":
                del entries[key]
            else:
                verdict.update(error=None)  # some values are valid (e.g. large returns)
                if t.dtype == torch.bool or t.numel() == 0:
                    return
                flat = t.view(-1)
                i = pick % flat.numel()
                if t.is_complex():
                    flat[i] = complex(value, 0) if isinstance(value, float) else complex(float(value), 0)
                elif t.dtype.is_floating_point:
                    flat[i] = float(value)
                else:
                    flat[i] = int(value) if not isinstance(value, float) or value == value and abs(value) < 2**62 else -1
    elif kind == "checkpoint":
        group = draw(st.sampled_from(["tables", "state"]))
        pick = draw(st.integers(0, 10**6))
        value = draw(st.sampled_from(NONFINITE + BIG + [S]))

        def mutate(lr, group=group, pick=pick, value=value):
            lr.run(max_steps=3)
            sd = lr.state_dict()
            entries = sd[group]
            key = sorted(entries)[pick % len(entries)]
            t = entries[key].clone()
            entries[key] = t
            if t.dtype != torch.bool and t.numel():
                flat = t.view(-1)
                if t.is_floating_point() or t.is_complex():
                    flat[pick % flat.numel()] = float(value)
                else:
                    flat[pick % flat.numel()] = -1 if isinstance(value, float) else value
            verdict.update(error=None, names=[key])
            lr.load_state_dict(sd)
    elif kind == "checkpoint_file":
        how = draw(st.sampled_from(["truncated", "garbage", "list", "empty"]))
        cut = draw(st.integers(0, 2000))

        def mutate(lr, how=how, cut=cut):
            with tempfile.TemporaryDirectory() as d:
                path = os.path.join(d, "ckpt.pt")
                lr.save_checkpoint(path)
                data = open(path, "rb").read()
                blob = {"truncated": data[:cut % max(1, len(data) - 1)], "garbage": bytes(range(256)) * 3,
                        "empty": b""}.get(how)
                if blob is None:
                    torch.save([1, 2], path)
                else:
                    with open(path, "wb") as fh:
                        fh.write(blob)
                lr.load_checkpoint(path)
        verdict.update(error=True, names=["ckpt.pt"])

    description = (f"kind={kind} alg={alg} S={S} A={A} K={K} B={B} hp={hp_kw} sizes={sizes} run={run_kw} "
                   f"(s, a, o)={(s, a, o)}")

    def build_and_run(backend):
        hp = Hyperparameters.create(B, seed=torch.arange(B), **hp_kw)
        lr = TabularLearner(mdp, algorithm(alg, mdp, qmask), hp, sizes["num_episodes"], sizes["max_episode_steps"],
                            backend=backend)
        if mutate is not None:
            mutate(lr)
        return lr, lr.run(**run_kw)

    return description, build_and_run, verdict


def _valid_hparam(name, value, mdp) -> bool:
    if name == "start_state":
        return 0 <= value < mdp.num_states and not bool(mdp.terminal[value])
    if value != value or abs(value) == float("inf"):
        return False
    lo, hi = {"eta": (1e-300, 1), "gamma": (0, 1), "k": (0, 1e300), "phi1": (0, 3.15), "phi2": (0, 3.15),
              "epsilon": (0, 1), "temperature": (1e-300, 1e300)}[name]
    return lo <= value <= hi


def outcome(build_and_run, backend):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            lr, result = build_and_run(backend)
    except ERRORS as exc:
        return type(exc).__name__, str(exc), None
    return "ok", "", (lr, result)


@seed(SEED)
@settings(max_examples=EXAMPLES, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(case=cases())
def test_boundary(case):
    description, build_and_run, verdict = case
    counts["examples"] += 1
    ends = {}
    for backend in BACKENDS:
        progress(f"{backend}: {description}")
        ends[backend] = outcome(build_and_run, backend)
    classes = {b: e[0] for b, e in ends.items()}
    assert len(set(classes.values())) == 1, f"backends end differently: {classes} {[e[1] for e in ends.values()]} -- {description}"
    cls, message, done = ends[BACKENDS[0]]
    description += f" verdict={verdict}"
    if cls == "ok":
        counts["ok"] += 1
        assert verdict["error"] is not True, f"no error although the case is invalid: {description}"
        for b, (_, _, (lr, result)) in ends.items():
            for key, t in result.tables.items():
                assert torch.isfinite(t).all(), f"{b}: non-finite {key} -- {description}"
            assert int(result.steps.min()) >= 0 and int(result.steps.max()) <= lr.max_episode_steps, description
    else:
        counts["refused"] += 1
        assert verdict["error"] is not False, f"a valid case was refused: {message} -- {description}"
        for b, (_, msg, _) in ends.items():
            for name in verdict["names"]:
                assert name in msg, f"{b}: message {msg!r} does not name {name!r} -- {description}"


if __name__ == "__main__":
    torch.set_num_threads(2)  # the native thread pool in use
    test_boundary()
    print(f"fuzzed backends {', '.join(BACKENDS)}: {counts['examples']} examples, {counts['ok']} ran, "
          f"{counts['refused']} refused with the bad value named")
