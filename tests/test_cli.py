"""The ``qirl`` command on tiny budgets: help texts, train / eval / resume / plot / sweep / reproduce,
run directories, and bad input as ``qirl: error: ...`` with exit code 2.

The console script runs in subprocesses (what a user runs); the remaining calls go through
``qirl_torch.cli.main`` in-process, which is the same code without the interpreter start."""

import glob
import json
import os
import shutil
import subprocess
import sys

import pytest
import torch

from qirl_torch.cli import main
from qirl_torch.run_dir import read_scalars

QIRL = shutil.which("qirl") or os.path.join(os.path.dirname(sys.executable), "qirl")
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "RL_LOGGING_LEVEL": "WARNING"}
TINY = ["markov58", "--config", "judged-action", "--eta", "0.05,0.1", "--seeds", "2", "--episodes", "30",
        "--log-every", "256", "--quiet"]


def qirl(*args, cwd=None):
    done = subprocess.run([QIRL, *args], capture_output=True, text=True, env=ENV, cwd=cwd, timeout=120)
    return done


def only_run(out):
    runs = sorted(glob.glob(os.path.join(out, "*")))
    assert len(runs) == 1, runs
    return runs[0]


def test_help_lists_subcommands_and_valid_values(capsys):
    done = qirl("--help")
    assert done.returncode == 0, done.stderr
    for cmd in ("train", "eval", "reproduce", "sweep", "plot"):
        assert f"qirl {cmd}" in done.stdout
    expected = {"train": ["judged-action", "td0", "q-learning", "markov58", "random-graph:SEED", "FrozenLake-v1",
                          "qirl/GridNav-v0", "--resume", "--eta", "default 0.01", "--backend"],
                "eval": ["RUN_DIR", "--episodes"],
                "reproduce": ["fig3", "fig4", "robustness", "fig6", "fig7", "fig9", "neural", "standard-tasks",
                              "--quick", "python examples/markov58.py --episodes 1500"],
                "sweep": ["--ray", "local", "--configs", "--chunk-size"],
                "plot": ["RUN_DIR", "--metrics", "--labels"]}
    for cmd, words in expected.items():
        with pytest.raises(SystemExit) as exc:
            main([cmd, "--help"])
        assert exc.value.code == 0
        text = " ".join(capsys.readouterr().out.split())
        for w in words:
            assert w in text, (cmd, w)


def test_train_eval_plot_and_exact_resume(tmp_path):
    out = str(tmp_path / "runs")
    done = qirl("train", *TINY, "--out", out, "--name", "full", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    full = only_run(out)
    assert os.path.basename(full).startswith("full-")
    cfg = json.load(open(os.path.join(full, "config.json")))
    assert cfg["config"]["learners"] == 4 and cfg["config"]["config"] == "judged-action"
    assert cfg["config"]["hyperparameters"]["eta"] == [0.05, 0.05, 0.1, 0.1]
    assert cfg["config"]["hyperparameters"]["epsilon"] == [0.3] * 4  # the default configuration's own epsilon
    assert "torch" in cfg["versions"] and cfg["command"]
    for f in ("config.json", "checkpoints/learner.pt", "metrics/summary.json", "figures/curves.png"):
        assert os.path.isfile(os.path.join(full, f)), f
        assert os.path.join(full, f) in done.stdout  # announced
    scalars = read_scalars(full)["train"]
    assert {"return", "success", "greedy_value", "greedy_optimal"} <= set(scalars)
    assert os.listdir(tmp_path) == ["runs"]  # nothing in the current folder

    assert main(["eval", full]) == 0
    ev = json.load(open(os.path.join(full, "metrics", "eval.json")))
    assert ev["learners"] == 4 and len(ev["per_learner"]["greedy_value"]) == 4
    assert 0.0 <= ev["greedy_success_probability"][0] <= 1.0

    # interrupted at a lockstep step, resumed: bit-for-bit the uninterrupted run
    part_out = str(tmp_path / "part")
    assert main(["train", *TINY, "--out", part_out, "--max-steps", "320"]) == 0
    part = only_run(part_out)
    assert torch.load(os.path.join(part, "checkpoints", "learner.pt"))["state"]["counter"] == 320
    done = qirl("train", "--resume", part, "--quiet")
    assert done.returncode == 0, done.stderr
    assert "resuming" in done.stdout
    a = torch.load(os.path.join(full, "checkpoints", "learner.pt"))
    b = torch.load(os.path.join(part, "checkpoints", "learner.pt"))
    for group in ("tables", "state"):
        for key in a[group]:
            assert torch.equal(a[group][key], b[group][key]), (group, key)
    sb = read_scalars(part)["train"]
    for name, (steps, values) in scalars.items():
        got = dict(zip(*sb[name]))
        assert all(got[s] == v for s, v in zip(steps, values)), name

    png = str(tmp_path / "plots" / "both.png")
    assert main(["plot", full, part, "--metrics", "return,greedy_optimal", "--labels", "full,resumed", "--out", png]) == 0
    assert os.path.getsize(png) > 0


def test_bad_input_is_a_usage_error(tmp_path, capsys):
    done = qirl("train", "NoSuchEnv-v0")
    assert done.returncode == 2 and "qirl: error: unknown env 'NoSuchEnv-v0'" in done.stderr
    assert "Traceback" not in done.stderr
    cases = [
        (["train", "markov58", "--eta", "0.1,abc"], "--eta: 'abc' is not a number"),
        (["train", "markov58", "--eta", "1.5"], "eta must"),
        (["train", "markov58", "--config", "nope"], "unknown config 'nope'"),
        (["train", "random-graph:x"], "random-graph:SEED"),
        (["train", "Blackjack-v1"], "no tabular transition model"),
        (["train", "qirl/GridNav-v0", "--config", "td0"], "needs the transition model"),
        (["train", "markov58", "--frames", "100"], "--frames is for navigation envs"),
        (["eval", str(tmp_path / "missing")], "does not exist"),
        (["train", "--resume", str(tmp_path)], "not a run directory"),
        (["plot", str(tmp_path / "missing")], "does not exist"),
        (["reproduce", "fig99"], "unknown target 'fig99'"),
        (["sweep", "markov58", "--configs", "judged-action,bogus"], "unknown config 'bogus'"),
    ]
    for argv, message in cases:
        with pytest.raises(SystemExit) as exc:
            main(argv + ["--out", str(tmp_path / "o")] if argv[0] in ("train", "sweep", "reproduce") else argv)
        assert exc.value.code == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("qirl: error: ") and message in err, (argv, err)
    assert not os.path.exists(tmp_path / "o")  # refused before any run directory was made


def test_sweep_batches_configurations(tmp_path, capsys):
    out = str(tmp_path / "runs")
    assert main(["sweep", "markov58", "--configs", "judged-action,q-learning,td0", "--eta", "0.05,0.1", "--seeds", "2",
                 "--episodes", "20", "--out", out, "--quiet"]) == 0
    run = only_run(out)
    text = capsys.readouterr().out
    assert "q-epsilon" in text and "td-epsilon" in text and "eta 0.05" in text
    res = json.load(open(os.path.join(run, "metrics", "sweep.json")))
    assert set(res["per_learner"]) == {"judged-action", "q-epsilon", "td-epsilon"}
    assert len(res["per_learner"]["td-epsilon"]["greedy_value"]) == 4
    assert set(read_scalars(run)) == {"judged-action", "q-epsilon", "td-epsilon"}
    assert os.path.isfile(os.path.join(run, "figures", "curves.png"))


def test_navigation_train_and_eval(tmp_path, capsys):
    out = str(tmp_path / "runs")
    assert main(["train", "qirl/GridWander-v0", "--config", "q-learning", "--seeds", "2", "--frames", "600",
                 "--log-every", "200", "--max-episode-steps", "100", "--out", out, "--quiet"]) == 0
    run = only_run(out)
    assert set(read_scalars(run)["train"]) >= {"return", "collision_rate"}
    assert main(["eval", run, "--episodes", "2", "--trajectories", "2"]) == 0
    ev = json.load(open(os.path.join(run, "metrics", "eval.json")))
    assert ev["learners"] == 2 and ev["frames"] == 600
    assert os.path.isfile(os.path.join(run, "figures", "eval_trajectories.png"))

    # stopped at a lockstep step, resumed: the same runner and metrics as the uninterrupted run
    part_out = str(tmp_path / "part")
    assert main(["train", "qirl/GridWander-v0", "--config", "q-learning", "--seeds", "2", "--frames", "600",
                 "--log-every", "200", "--max-episode-steps", "100", "--out", part_out, "--quiet",
                 "--max-steps", "400"]) == 0
    part = only_run(part_out)
    assert torch.load(os.path.join(part, "checkpoints", "runner.pt"), weights_only=True)["counter"] == 400
    assert main(["train", "--resume", part, "--quiet"]) == 0
    assert "resuming" in capsys.readouterr().out
    a = torch.load(os.path.join(run, "checkpoints", "runner.pt"), weights_only=True)
    b = torch.load(os.path.join(part, "checkpoints", "runner.pt"), weights_only=True)
    assert a["counter"] == b["counter"] == 600
    for group in ("tables", "state", "env_state"):
        for key in a[group]:
            assert torch.equal(a[group][key], b[group][key]), (group, key)
    full_scalars, part_scalars = read_scalars(run)["train"], read_scalars(part)["train"]
    for name, (steps, values) in full_scalars.items():
        got = dict(zip(*part_scalars[name]))
        assert all(got[s] == v for s, v in zip(steps, values)), name


def test_reproduce_writes_a_run_directory(tmp_path, capsys):
    out = str(tmp_path / "runs")
    assert main(["reproduce", "fig4", "--quick", "--out", out, "--", "--seeds", "2", "--episodes", "100",
                 "--methods", "qirl-matched,q"]) == 0
    run = only_run(out)
    assert os.path.basename(run).startswith("fig4-quick-")
    cfg = json.load(open(os.path.join(run, "config.json")))["config"]
    assert cfg["example"] == "examples/markov58.py" and "--quick" in cfg["argv"]
    for f in ("metrics/markov58.json", "figures/markov58.png"):
        assert os.path.isfile(os.path.join(run, f)), f
    text = capsys.readouterr().out
    assert text.count(os.path.join(run, "figures", "markov58.png")) == 1  # announced once


def test_every_reproduce_target_runs_an_example_main():
    import importlib
    import inspect

    from qirl_torch.cli.reproduce import TARGETS, example_argv

    for target, (module, full, quick, page, _) in TARGETS.items():
        mod = importlib.import_module(f"qirl_examples.{module}")  # importing runs nothing
        assert list(inspect.signature(mod.main).parameters) == ["argv"], module
        assert os.path.isfile(os.path.join(os.path.dirname(__file__), "..", page)), page
        _, argv = example_argv(target, True, "RUN")
        assert argv[-4:] == ["--out", os.path.join("RUN", "metrics"), "--figures", os.path.join("RUN", "figures")]
