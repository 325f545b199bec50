"""examples/neural_cartpole.py's search selection: mean final return, then the curve on exact ties, then grid order."""

import importlib.util
import json
import os

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("neural_cartpole", os.path.join(ROOT, "examples", "neural_cartpole.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def search_rows(study, finals, curves):
    """One search row per (setting, seed) of every method; finals/curves map (method, grid index) to per-seed values."""
    rows = []
    for m in study.METHODS:
        for i, s in enumerate(study.GRID[m]):
            for j, seed in enumerate(study.SEARCH_SEEDS):
                final = finals.get((m, i), (100.0,) * len(study.SEARCH_SEEDS))[j]
                curve = curves.get((m, i), (50.0,) * len(study.SEARCH_SEEDS))[j]
                rows.append({"stage": "search", "method": m, "setting": s, "seed": seed, "final_return": final,
                             "curve": [{"frames": 10240, "eval_return": curve}, {"frames": 20480, "eval_return": final}]})
    return rows


def oracle(study, rows, m):
    """A plain loop over the grid: the best (final, curve mean) pair, the earlier setting kept on equal pairs."""
    best, best_key = None, None
    for s in study.GRID[m]:
        runs = [r for r in rows if r["method"] == m and r["setting"] == s]
        final = sum(r["final_return"] for r in runs) / len(runs)
        points = [c["eval_return"] for r in runs for c in r["curve"]]
        key = (final, sum(points) / len(points))
        if best_key is None or key > best_key:
            best, best_key = s, key
    return best


def test_highest_final_return_wins(study):
    rows = search_rows(study, {("qirl", 2): (400.0, 420.0)}, {("qirl", 0): (499.0, 499.0)})
    assert study.best_settings(rows)["qirl"] == study.GRID["qirl"][2] == oracle(study, rows, "qirl")


def test_exact_tie_at_the_cap_goes_to_the_faster_curve(study):
    capped = (500.0, 500.0)
    rows = search_rows(study, {("ppo", 0): capped, ("ppo", 1): capped, ("ppo", 3): capped},
                       {("ppo", 0): (200.0, 300.0), ("ppo", 1): (260.0, 250.0), ("ppo", 3): (400.0, 410.0)})
    assert study.best_settings(rows)["ppo"] == study.GRID["ppo"][3] == oracle(study, rows, "ppo")


def test_tie_on_both_keeps_the_grid_order(study):
    rows = search_rows(study, {("dqn", 1): (500.0, 500.0), ("dqn", 2): (500.0, 500.0)}, {})
    assert study.best_settings(rows)["dqn"] == study.GRID["dqn"][1] == oracle(study, rows, "dqn")


def test_incomplete_search_chooses_nothing(study):
    rows = [r for r in search_rows(study, {}, {}) if not (r["method"] == "amp-ppo" and r["seed"] == study.SEARCH_SEEDS[-1])]
    assert "amp-ppo" not in study.best_settings(rows) and "qirl" in study.best_settings(rows)


def test_committed_1e5_search_keeps_its_documented_choices(study):
    rows = study.load(os.path.join(ROOT, "docs", "results", "neural_study_cartpole.jsonl"))
    assert study.best_settings(rows) == {"qirl": {"lr": 0.002, "k": 2.0}, "amp-ppo": {"lr": 0.0005, "ent": 0.01},
                                         "ppo": {"lr": 0.0005, "ent": 0.0}, "dqn": {"lr": 0.0005, "tau": 0.05}}


def test_report_names_each_choice_with_its_keys(study):
    capped = (500.0, 500.0)
    rows = search_rows(study, {("qirl", 1): capped, ("qirl", 3): capped}, {("qirl", 3): (450.0, 470.0)})
    lines = study.selection(rows).splitlines()
    assert len(lines) == len(study.METHODS)
    assert lines[0] == ("* qirl: lr 0.002, k 2 (mean final return 500.0, mean greedy curve 480.0; "
                        "1 other setting(s) tied on the final return)")


def test_robust_jobs_run_the_choice_on_the_first_n_final_seeds(study):
    rows = search_rows(study, {("ppo", 2): (480.0, 490.0)}, {})
    got = study.jobs("robust", rows, ["ppo"], robust_seeds=7, lr_scales=(0.3,))
    expected = []
    for seed in study.FINAL_SEEDS[:7]:                    # a plain loop: the choice, x0.3, seeds in order
        expected.append(("ppo", study.GRID["ppo"][2], seed, 0.3))
    assert got == expected
    assert [j[2] for j in study.jobs("robust", rows, ["ppo"])] == list(study.ROBUST_SEEDS) * 2  # defaults: x0.3 and x3


def test_probe_jobs_run_a_grid_setting_the_search_did_not_choose(study):
    setting = study.GRID["amp-ppo"][3]
    got = study.jobs("probe", [], ["amp-ppo"], robust_seeds=5, lr_scales=(0.3,), setting=setting)
    assert got == [("amp-ppo", setting, seed, 0.3) for seed in study.FINAL_SEEDS[:5]]
    with pytest.raises(SystemExit, match=r"'lr': 0.003.*not in the grid of \['ppo'\]"):
        study.jobs("probe", [], ["ppo"], setting={"lr": 0.003, "ent": 0.0})
    with pytest.raises(SystemExit, match="needs --setting"):
        study.jobs("probe", [], ["ppo"])


@pytest.mark.parametrize("argv, message", [
    (["probe", "--setting", "{lr: 1}"], "--setting must be JSON"),
    (["robust", "--robust-seeds", "11"], "--robust-seeds must be in 1..10, got 11"),
    (["robust", "--lr-scales", "0.3,-1"], "--lr-scales must be a comma list of positive numbers"),
    (["robust", "--lr-scales", "0.3,x"], "--lr-scales must be a comma list of positive numbers"),
    (["robust", "--setting", '{"lr": 0.002, "ent": 0.0}'], "--setting is read by the probe stage only"),
    (["search", "--shard", "2/2"], "--shard must be i/n with 0 <= i < n, got '2/2'"),
    (["serch"], "unknown stage 'serch'; valid: search, final, robust, probe, report"),
    (["search", "--methods", "ppo,a2c"], "unknown method 'a2c'"),
])
def test_bad_arguments_are_refused_before_any_run(study, argv, message, capsys, tmp_path):
    with pytest.raises(SystemExit):
        study.main(argv + ["--out", str(tmp_path)])
    assert message in capsys.readouterr().err
    assert not (tmp_path / "runs.jsonl").exists()


def test_probe_after_another_stage_runs_the_setting_it_was_given(study, monkeypatch, tmp_path):
    """The stage loop's own variables must not replace --setting for a later probe stage."""
    def fake_run(method, setting, seed, frames, lr_scale):
        return {"method": method, "setting": setting, "seed": seed, "frames": frames, "lr_scale": lr_scale,
                "solved_at_frames": None, "final_return": 100.0, "train_s": 0.0, "curve": []}
    monkeypatch.setattr(study, "run", fake_run)
    given = study.GRID["ppo"][0]                            # the search's last run is GRID["ppo"][-1]
    study.main(["search", "probe", "--methods", "ppo", "--setting", json.dumps(given), "--robust-seeds", "2",
                "--lr-scales", "0.3", "--out", str(tmp_path)])
    probes = [r for r in study.load(str(tmp_path / "runs.jsonl")) if r["stage"] == "probe"]
    assert [(r["setting"], r["seed"], r["lr_scale"]) for r in probes] == [(given, s, 0.3) for s in study.FINAL_SEEDS[:2]]


def test_a_cut_short_line_in_runs_jsonl_is_refused_by_number_and_left_as_it_is(study, capsys, tmp_path):
    path = tmp_path / "runs.jsonl"
    text = json.dumps(search_rows(study, {}, {})[0]) + '\n{"stage": "search", "meth'
    path.write_text(text)
    with pytest.raises(SystemExit):
        study.main(["search", "--out", str(tmp_path)])
    assert f"{path}:2 is not a JSON row" in capsys.readouterr().err
    assert path.read_text() == text
