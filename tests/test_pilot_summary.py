"""benchmarks/neural_pilot_summary.py: grouping, row filters and the curve statistics against hand-computed values."""

import json
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks"))
import neural_pilot_summary as summary  # noqa: E402


def row(method, seed, success, setting, curve=None, noise=1.0, task="corridor-room3-es"):
    return {"task": task, "method": method, "seed": seed, "frames": 1000, "setting": setting, "reward_scale": 0.01,
            "noise": noise, "train_s": 10.0 + seed, "success": success, "collision": 0.0, "sampled_success": success,
            "curve": curve}


@pytest.fixture
def results(tmp_path):
    rows = [row("qirl", 1, 0.5, {"lr": 0.01}, [[100, 0.2, 0.0], [200, 0.95, 0.0]]),
            row("qirl", 0, 1.0, {"lr": 0.01}, [[100, 0.9, 0.0], [200, 1.0, 0.0]]),
            row("qirl", 0, 0.0, {"lr": 0.01}, [[100, 0.0, 0.0], [200, 0.0, 0.0]], noise=4.0),
            row("ppo-ortho", 0, 0.25, {"lr": 0.001, "entropy": 0.03}, [[100, 0.0, 0.0], [200, 0.5, 0.0]]),
            row("ppo-ortho", 0, 0.75, {"lr": 0.001, "entropy": 0.01}),
            row("ppo-ortho", 0, 0.8, {"lr": 0.001, "entropy": 0.01})]  # the same seed again: the last row is kept
    path = tmp_path / "runs.jsonl"
    path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    return str(path)


def test_groups_sort_seeds_keep_the_last_row_and_split_noise(results):
    groups = summary.load([results])
    assert [(k[2], k[3]) for k in groups] == [("ppo-ortho", "entropy 0.01, lr 0.001, reward x0.01"),
                                              ("ppo-ortho", "entropy 0.03, lr 0.001, reward x0.01"),
                                              ("qirl", "lr 0.01, reward x0.01"),
                                              ("qirl", "lr 0.01, reward x0.01, noise x4")]
    assert [r["seed"] for r in groups[("corridor-room3-es", 1000, "qirl", "lr 0.01, reward x0.01")]] == [0, 1]
    assert groups[("corridor-room3-es", 1000, "ppo-ortho", "entropy 0.01, lr 0.001, reward x0.01")][0]["success"] == 0.8


def test_select_filters_by_task_method_and_setting(results):
    groups = summary.load([results])
    assert len(summary.select(groups)) == 4
    assert {k[2] for k in summary.select(groups, methods="qirl")} == {"qirl"}
    assert len(summary.select(groups, methods="qirl,ppo-ortho")) == 4
    assert [k[3] for k in summary.select(groups, setting="entropy 0.03")] == ["entropy 0.03, lr 0.001, reward x0.01"]
    assert [k[3] for k in summary.select(groups, methods="qirl", setting="noise x4")] == [
        "lr 0.01, reward x0.01, noise x4"]
    assert summary.select(groups, tasks="grid") == {}
    either = summary.select(groups, setting=["entropy 0.03", "noise x4"])  # repeated --setting: any of them
    assert sorted(k[3] for k in either) == ["entropy 0.03, lr 0.001, reward x0.01", "lr 0.01, reward x0.01, noise x4"]
    assert summary.select(groups, setting=[]) == {}


def test_curve_statistics_match_hand_computation(results):
    groups = summary.load([results])
    qirl = groups[("corridor-room3-es", 1000, "qirl", "lr 0.01, reward x0.01")]
    assert summary.first_at(qirl[0]["curve"], 0.9) == 100 and summary.first_at(qirl[1]["curve"], 0.9) == 200
    assert summary.first_at([[100, 0.5, 0.0]], 0.9) is None
    assert summary.curve_area(qirl[1]) == pytest.approx((0.2 + 0.95 + 0.5) / 3)
    line = next(s for s in summary.table({("t", 1000, "qirl", "lr 0.01, reward x0.01"): qirl}, 0.9).splitlines()
                if s.startswith("| t "))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[3:5] == ["0,1", "1.00, 0.50"]
    assert cells[7] == "1/2" and cells[8] == "1.0e+02, 2.0e+02"
    assert cells[9] == "2.0e+02"  # the mean over seeds: 0.55 at 100, 0.975 at 200
    assert cells[10] == f"{((1.0 + 0.9 + 1.0) / 3 + (0.2 + 0.95 + 0.5) / 3) / 2:.2f}"


def test_main_refuses_a_filter_that_matches_nothing(results):
    with pytest.raises(SystemExit, match="no rows"):
        summary.main([results, "--methods", "dqn"])


def test_main_keeps_every_setting_named_by_a_repeated_filter(results, capsys):
    summary.main([results, "--setting", "entropy 0.03", "--setting", "noise x4"])
    rows = [s for s in capsys.readouterr().out.splitlines() if s.startswith("| corridor")]
    assert len(rows) == 2 and "entropy 0.03" in rows[0] and "noise x4" in rows[1]


def test_main_refuses_a_missing_file_and_a_bad_line_by_name(results, tmp_path, capsys):
    with pytest.raises(SystemExit):
        summary.main([str(tmp_path / "none.jsonl")])
    assert "no results file" in capsys.readouterr().err
    bad = tmp_path / "bad.jsonl"
    bad.write_text(open(results).read() + '{"task": "corridor-room3-es", "frames"\n')   # a line cut short
    with pytest.raises(SystemExit):
        summary.main([results, str(bad)])
    assert f"{bad}:7 is not a JSON row" in capsys.readouterr().err
    bad.write_text('{"task": "corridor-room3-es", "frames": 1000, "method": "qirl"}\n')  # no seed
    with pytest.raises(SystemExit):
        summary.main([str(bad)])
    assert "lacks ['seed']" in capsys.readouterr().err
