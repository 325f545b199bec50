"""examples/neural_corridor.py trains the recipe of docs/neural.md's room study: the same run as
benchmarks/neural_corridor_pilot.py's neural QiRL choice (lr 1.8e-2, kappa_max 0.5) for the same seed."""

import json
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))


def test_example_writes_its_files_and_matches_the_studys_run(tmp_path, monkeypatch):
    import torch

    import neural_corridor_pilot as pilot
    import qirl_torch.neural as qn
    from qirl_examples import neural_corridor

    trained = []   # (actor weights, loss weights) after each training run

    def recording(train):
        def train_and_keep(env, actor, loss, *args, **kwargs):
            out = train(env, actor, loss, *args, **kwargs)
            trained.append(({k: v.clone() for k, v in actor.state_dict().items()},
                            {k: v.clone() for k, v in loss.state_dict().items()}))
            return out
        return train_and_keep

    monkeypatch.setattr(neural_corridor, "train_on_policy", recording(qn.train_on_policy))
    monkeypatch.setattr(qn, "train_on_policy", recording(qn.train_on_policy))
    threads = torch.get_num_threads()
    try:
        paths = neural_corridor.main(["--frames", "4096", "--eval-every", "2048", "--seed", "3", "--out", str(tmp_path)])
    finally:
        torch.set_num_threads(threads)  # the example pins one thread, as the study's runs do
    assert sorted(os.path.basename(p) for p in paths) == ["neural_corridor.json", "neural_room3_traj.png"]
    assert all(os.path.getsize(p) > 0 for p in paths)
    with open(tmp_path / "neural_corridor.json") as fh:
        got = json.load(fh)
    assert [row[0] for row in got["curve"]] == [2048, 4096]

    study = pilot.run("qirl", 3, 4096, "corridor-room3-es", reward_scale=0.01, eval_every=2048, kappa_max=0.5, lr=1.8e-2)
    assert got["curve"] == study["curve"]          # the same greedy evaluations along the run
    assert (got["success"], got["collision"]) == (study["success"], study["collision"])
    (actor_ex, loss_ex), (actor_study, loss_study) = trained
    for mine, theirs in ((actor_ex, actor_study), (loss_ex, loss_study)):
        assert mine.keys() == theirs.keys()
        for k in mine:
            assert torch.equal(mine[k], theirs[k]), k   # bit for bit: the same envs, weights and draws
    untrained = qn.amplitude_actor(neural_corridor.CorridorEnv(1), hidden=(64, 64), seed=3).state_dict()
    assert any(not torch.equal(actor_ex[k], untrained[k]) for k in untrained)   # and training moved the weights
