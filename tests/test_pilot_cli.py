"""benchmarks/neural_corridor_pilot.py refuses bad arguments before any run, naming the value."""

import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
import neural_corridor_pilot as pilot  # noqa: E402

GOOD = ["--task", "corridor-room3-es", "--seeds", "0", "--frames", "1000"]


@pytest.mark.parametrize("argv, message", [
    (["--methods", "dqn,a2c"], "unknown method 'a2c'"),
    (["--methods", ","], "--methods names no method"),
    (["--seeds", "1,x"], "--seeds must be a comma list of integers, got '1,x'"),
    (["--frames", "0"], "argument --frames: need a number >= 1, got '0'"),
    (["--eval-every", "-5"], "--eval-every must be >= 0, got -5"),
    (["--lr", "-0.001"], "--lr must be a finite number > 0, got -0.001"),
    (["--lr", "nan"], "--lr must be a finite number > 0, got nan"),
    (["--reward-scale", "0"], "--reward-scale must be a finite number > 0, got 0.0"),
    (["--noise", "-1"], "--noise must be a finite number >= 0, got -1.0"),
    (["--entropy", "inf"], "--entropy must be a finite number >= 0, got inf"),
    (["--kappa-max", "1.5"], "--kappa-max must be in [0, 1), got 1.5"),
    (["--kappa-max", "1"], "--kappa-max must be in [0, 1), got 1.0"),   # AmplificationLoss refuses 1 (it raised mid-run)
    (["--methods", "dqn", "--tau", "2"], "must be in (0, 1], got tau 2.0 for method 'dqn'"),
    (["--methods", "dqn", "--tau", "0"], "must be in (0, 1], got tau 0.0 for method 'dqn'"),
    (["--methods", "ppo", "--tau", "0.05"], "tau applies to dqn only and must be in (0, 1], got tau 0.05 for method 'ppo'"),
    (["--methods", "dqn", "--n-step", "9"], "n_step applies to dqn only and must be in 1..8"),
    (["--methods", "dqn,qirl", "--n-step", "4"], "got n_step 4 for method 'qirl'"),  # refused before dqn's runs
])
def test_bad_arguments_are_refused_before_any_run(argv, message, capsys, tmp_path, monkeypatch):
    def no_run(*args, **kwargs):
        raise AssertionError("a run started")
    monkeypatch.setattr(pilot, "run", no_run)
    out = tmp_path / "rows.jsonl"
    with pytest.raises(SystemExit) as exc:
        pilot.main(GOOD + argv + ["--out", str(out)])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_good_arguments_reach_the_runs_in_seed_and_method_order(monkeypatch, tmp_path):
    calls = []
    monkeypatch.setattr(pilot, "run", lambda m, seed, *rest: calls.append((seed, m)) or {"method": m, "seed": seed})
    pilot.main(["--methods", "qirl,dqn", "--seeds", "3,1", "--frames", "10", "--out", str(tmp_path / "r.jsonl")])
    assert calls == [(3, "qirl"), (3, "dqn"), (1, "qirl"), (1, "dqn")]
    assert len((tmp_path / "r.jsonl").read_text().splitlines()) == 4
